"""Benchmark scripts: each runs at a tiny size and leaves a complete record; the status table of docs/benchmarks.md
is the one ``benchmarks/status.py`` generates from the records in ``benchmarks/results``.

The smoke runs check that the scripts still run and what they write, never a speed (speed is the benchmarks' job,
on an idle machine)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "benchmarks"


def load(name: str):
    """A module of benchmarks/ (a folder of scripts, not a package) by file name; its own imports of the folder's
    modules (``import records``) find them as when the script runs."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(BENCH))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCH))
    return module


def run(script: str, *args: str, records: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "TCMDP_BENCH_RECORDS": str(records), "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, str(BENCH / script), *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )


def assert_exit_is_the_verdict(proc: subprocess.CompletedProcess, record: dict) -> None:
    """The script ran to its end and its exit status is its verdict: 0 when every target is met, 1 when one is not
    (a smoke run's timing is noise, so either verdict may come; a crash is neither)."""
    met = all(t["met"] for t in record["targets"] if t["op"] is not None)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == (0 if met else 1), proc.stdout + proc.stderr


def read_record(path: Path) -> dict:
    record = json.loads(path.read_text())
    for field in ("benchmark", "commit", "dirty", "date", "machine", "threads", "argv", "args", "rounds", "targets"):
        assert field in record, field
    assert record["machine"]["cores"] == os.cpu_count()
    return record


def test_status_table_is_up_to_date():
    proc = subprocess.run(
        [sys.executable, str(BENCH / "status.py"), "--check"], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_status_table_and_summary_follow_the_records(tmp_path):
    records, status = load("records"), load("status")
    results = tmp_path / "results"
    records.write_record(
        "bench_fake",
        args={"repeats": 3},
        threads={"torch": 1},
        rounds={"base": [1.0, 1.1, 0.9], "ours": [0.5, 0.5, 0.6]},
        targets=[
            records.target("speed-up", measured=2.0, per_round=[2.0, 2.2, 1.5], goal=1.25, op=">="),
            records.target("overhead", measured=0.12, per_round=[0.1, 0.14], goal=0.1, op="<", fmt="percent"),
            records.target("untargeted", measured=3.0, per_round=[3.0]),
        ],
        unit="seconds",
        out=results,
    )
    page, readme = tmp_path / "benchmarks.md", tmp_path / "README.md"
    page.write_text(f"# x\n\n{status.BEGIN}\nold table\n{status.END}\n\ntail\n")
    readme.write_text(f"# r\n\n{status.SUMMARY_BEGIN}\nold summary\n{status.SUMMARY_END}\n")
    paths = ["--results", str(results), "--page", str(page), "--readme", str(readme)]
    assert status.main(["--check", *paths]) == 1
    assert status.main(paths) == 0
    text = page.read_text()
    assert "old table" not in text and text.endswith(f"{status.END}\n\ntail\n")
    row = next(line for line in text.splitlines() if line.startswith("| speed-up"))
    assert row.startswith(
        "| speed-up | >= 1.25x | 2.00x | 1.50x to 2.20x (3 rounds) | met | torch 1 | `bench_fake.json`"
    )
    summary = readme.read_text().split(status.SUMMARY_BEGIN)[1].split(status.SUMMARY_END)[0]
    assert summary == "\n1 of the 2 targets are met; not met:\n\n- overhead: 12.0%, target < 10%\n"
    assert status.main(["--check", *paths]) == 0


def test_a_missed_target_never_reads_as_its_threshold():
    status = load("status")
    target = {"measured": 0.5996, "goal": 0.6, "op": ">=", "fmt": "ratio"}
    assert status.fmt_measured(target) == "0.5996x"
    assert status.fmt_measured({**target, "measured": 1.16}) == "1.16x"
    assert status.fmt_measured({"measured": 0.09999, "goal": 0.1, "op": "<", "fmt": "percent"}) == "9.999%"
    assert status.fmt_measured({**target, "goal": None, "op": None}) == "0.60x"


def test_status_refuses_a_page_without_markers(tmp_path):
    status = load("status")
    with pytest.raises(ValueError, match="markers"):
        status.render("no markers here", [])
    with pytest.raises(ValueError, match="markers"):
        status.render_summary(f"{status.SUMMARY_END} before {status.SUMMARY_BEGIN}", [])


def test_target_rejects_bad_input():
    records = load("records")
    with pytest.raises(ValueError, match="op must be one of"):
        records.target("x", measured=1.0, per_round=[1.0], goal=1.0, op="=>")
    with pytest.raises(ValueError, match="goal and op go together"):
        records.target("x", measured=1.0, per_round=[1.0], goal=1.0)
    with pytest.raises(ValueError, match="at least one round"):
        records.target("x", measured=1.0, per_round=[])
    assert records.target("x", measured=0.12, per_round=[0.1], goal=0.1, op="<", fmt="percent")["met"] is False


def test_bench_envs_smoke(tmp_path):
    proc = run(
        "bench_envs.py", "--steps", "10", "--repeats", "2", "--envs", "Hopper-v5", "Pendulum-v1", records=tmp_path
    )
    record = read_record(tmp_path / "bench_envs.json")
    assert_exit_is_the_verdict(proc, record)
    assert set(record["rounds"]) == {"Hopper-v5", "Pendulum-v1"}
    assert all(len(v) == 2 for v in record["rounds"]["Hopper-v5"].values())
    names = [t["name"] for t in record["targets"]]
    assert names == ["psi-rewrite overhead, Hopper-v5", "full TC game step overhead, Hopper-v5"]
    raw, psi = record["rounds"]["Hopper-v5"]["raw"], record["rounds"]["Hopper-v5"]["psi"]
    assert record["targets"][0]["per_round"] == pytest.approx([p / r - 1 for p, r in zip(psi, raw)])


def test_bench_evaluation_smoke(tmp_path):
    proc = run("bench_evaluation.py", "--grid-size", "2", "--max-steps", "10", "--repeats", "1", records=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr  # 1 would mean the returns differ from one-at-a-time
    record = read_record(tmp_path / "bench_evaluation.json")
    assert record["extra"]["returns_identical"] is True
    assert set(record["rounds"]["wall_seconds"]) == {"one", "gym-sync", "vec-1t", "vec", "vec-plain"}
    assert record["threads"] == {"stepping": 1, "torch": 1}


@pytest.mark.slow
def test_bench_td3_smoke(tmp_path):
    args = ("--chunk", "10", "--repeats", "2", "--learning-starts", "50", "--methods", "TD3", "TC-RARL")
    proc = run("bench_td3.py", *args, "--no-memory", records=tmp_path)
    record = read_record(tmp_path / "bench_td3.json")
    assert_exit_is_the_verdict(proc, record)
    assert set(record["rounds"]) == {"reference", "TD3", "TC-RARL"}
    assert [len(v) for v in record["rounds"].values()] == [2, 2, 2]
    assert [t["goal"] for t in record["targets"]] == [1.25, 0.6]


@pytest.mark.slow
def test_bench_theory_smoke(tmp_path):
    proc = run(
        "bench_theory.py", "--small", "--repeats", "2", "--solver-repeats", "1", "--lp-sample", "2", records=tmp_path
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    record = read_record(tmp_path / "bench_theory.json")
    assert set(record["rounds"]) == {"11x3@0.99", "11x3@0.999", "backups"}
    assert record["rounds"]["11x3@0.999"]["fast_method"] == "policy iteration"
    assert all(gap <= 2e-6 for c in ("11x3@0.99", "11x3@0.999") for gap in record["rounds"][c]["gap"])
    assert record["extra"]["memory"]["11x3@0.99"]["kernel_bytes"] > 0


def test_bench_theory_memory_only_measures_the_childs_own_peak(tmp_path):
    proc = run("bench_theory.py", "--memory-only", "--configs", "11x3@0.99", "21x5@0.99", records=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    record = read_record(tmp_path / "bench_theory_memory.json")
    assert not (tmp_path / "bench_theory.json").exists()
    names = [t["name"] for t in record["targets"]]
    assert names == [f"build peak / kernel bytes, pendulum {c}" for c in ("11x3@0.99", "21x5@0.99")]
    small = record["rounds"]["21x5@0.99"]
    # The child's own high-water mark: a few kernels' worth (5 MiB each), not its parent's (pytest's) size.
    assert 0 < small["build_peak_bytes"] < 10 * small["kernel_bytes"] < 2**26


def test_bench_batched_smoke(tmp_path):
    pytest.importorskip("jax")
    proc = run("bench_batched.py", "--models", "8", "--states", "4", "--rounds", "1", records=tmp_path)
    record = read_record(tmp_path / "bench_batched.json")
    assert_exit_is_the_verdict(proc, record)
    assert record["threads"] == {"jax": 1, "numpy": 1, "cores": 1}
    assert record["extra"]["values_agree"] is True and max(record["rounds"]["gap"]) <= 2e-8
    ratio, compile_s = record["targets"]
    assert ratio["goal"] == 20.0 and ratio["per_round"] == pytest.approx(
        [lo / b for lo, b in zip(record["rounds"]["loop_s"], record["rounds"]["batched_s"])]
    )
    assert compile_s["op"] is None and compile_s["measured"] > 0
    (loop_cpu,), (batched_cpu,) = record["rounds"]["loop_cpu_s"], record["rounds"]["batched_cpu_s"]
    assert record["extra"]["cpu_ratio"] == pytest.approx(loop_cpu / batched_cpu)


def test_bench_natures_smoke(tmp_path):
    proc = run(
        "bench_natures.py",
        "--envs",
        "Pendulum-v1",
        "--rounds",
        "1",
        "--sim-steps",
        "200",
        "--calls",
        "5",
        records=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    record = read_record(tmp_path / "bench_natures.json")
    rates = record["extra"]["rates"]["Pendulum-v1"]
    assert set(rates) == {"sim_step_s", "policy_call_s", "policy_row_s"} and min(rates.values()) > 0
    check = record["rounds"]["Pendulum-v1"]["check"]
    assert check["horizon"]["steps_played"] == 200 and check["search"]["sim_steps"] == 64 * 200


@pytest.mark.slow
def test_tc_natures_replays_the_archives_episodes(tmp_path):
    archive = ROOT / "paper_figures" / "results" / "pendulum"
    args = (str(archive), "--out", str(tmp_path / "out"), "--every", "50", "--limit", "1", "--replan", "", "--no-doc")
    proc = run("tc_natures.py", *args, "--workers", "1", records=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (agent,) = read_record(tmp_path / "tc_natures.json")["extra"]["agents"]
    assert agent["zero_matches_archive"] is True  # the protocol's own episodes, bit for bit
    assert (
        set(agent["harm"]) == {"learned", "planning", "horizon", "search"} and agent["new_worst"] <= agent["old_worst"]
    )


@pytest.mark.slow
def test_exact_yardstick_smoke(tmp_path):
    archive = ROOT / "paper_figures" / "results" / "pendulum"
    args = (str(archive), "--out", str(tmp_path / "out"), "--limit", "1", "--no-doc", "--workers", "1")
    proc = run("exact_yardstick.py", *args, records=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    pairs = read_record(tmp_path / "exact_yardstick.json")["extra"]["pairs"]
    assert [p["dim"] for p in pairs] == ["mass", "length"]
    assert all(set(p["harm"]) == {"exact", "horizon", "search"} for p in pairs)
