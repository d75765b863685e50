"""paper_figures/pendulum.py: the TC methods against M2TD3, RARL and DR, with intervals, from a sweep directory."""

from __future__ import annotations

import csv
import json

import pytest
import torch

from paper_figures import pendulum
from tcmdp.deep.agents import TD3Config
from tcmdp.deep.evaluation.api import Evaluation, ProtocolSettings, evaluate_run
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir
from tcmdp.deep.train.rundir import mark_done
from tcmdp.io import atomic_write_json, atomic_write_sealed, file_sha256
from tests.fake_runs import make_run

# A sweep where TC-M2TD3 beats M2TD3 by far under the TC worst case, loses to it in the static worst case, and
# overlaps DR everywhere; RARL is absent (its pairs are then not made).
VALUES = {
    "TD3": [-900.0, -880.0, -910.0],
    "M2TD3": [-500.0, -520.0, -480.0],
    "DR": [-300.0, -700.0, -100.0],
    "TC-M2TD3": [-200.0, -210.0, -190.0],
}


TINY_SIZES = {
    "grid_size": 2,
    "episodes": 1,
    "n_envs": 2,
    "horizon": 20,
    "fixed_episodes": 1,
    "adversary_steps": 60,
    "adversary_score_episodes": 1,
}


def with_agent_file(run) -> None:
    """Give a fake run an agent file the archive can cut (an actor with no weights), named by its results."""
    path = run / "agents" / "agent-000001000.pt"
    atomic_write_sealed(path, lambda f: torch.save({"core": {"actor": {}}}, f))
    digest = file_sha256(path.read_bytes())
    for name in ("static.json", "fixed.json", "tc_worst.json"):
        result = json.loads((run / "eval" / name).read_text())
        result["settings"]["agent"] = f"{path.name}:{digest[:16]}"
        atomic_write_json(run / "eval" / name, result)


@pytest.fixture
def sweep(tmp_path):
    tasks = {}
    for method, values in VALUES.items():
        for seed, value in enumerate(values):
            key = f"Pendulum-v1/{method}/seed-{seed}"
            natures = {"learned": value, "zero": value + 25.0}  # the learned nature takes 25 off every run
            run = make_run(tmp_path / "sweep" / "runs", method, "Pendulum-v1", seed, value, name=key, natures=natures)
            static = json.loads((run / "eval" / "static.json").read_text())
            static["worst"] = value if method != "TC-M2TD3" else -2000.0 - seed
            atomic_write_json(run / "eval" / "static.json", static)
            with_agent_file(run)
            (run / "done.json").write_text("{}")
            tasks[f"train:{key}"] = {"run": key, "kind": "train", "state": "done", "wall_s": 10.0}
    tasks["tc-worst:Pendulum-v1/DR/seed-1"] = {
        "run": "Pendulum-v1/DR/seed-1",
        "kind": "tc-worst",
        "state": "done",
        "wall_s": 7.0,
    }
    tasks["train:Pendulum-v1/RARL/seed-0"] = {"run": "Pendulum-v1/RARL/seed-0", "state": "pending"}  # not started
    tasks["train:Pendulum-v1/TC-M2TD3/radius=0.1/seed-0"] = {
        "run": "Pendulum-v1/TC-M2TD3/radius=0.1/seed-0",
        "state": "pending",
    }
    invocations = [
        {"command": "tcmdp sweep pendulum --out sweep", "commit": "abc1234", "started": "t0", "wall_s": 100.0},
        {
            "command": "tcmdp sweep pendulum --out sweep --workers 2",
            "commit": "def5678",
            "started": "t1",
            "wall_s": 5.5,
        },
    ]
    state = {"tasks": tasks, "counts": {"runs": 13}, "invocations": invocations}
    atomic_write_json(tmp_path / "sweep" / "sweep.json", state)
    (tmp_path / "sweep" / "report").mkdir()
    (tmp_path / "sweep" / "report" / "tables.md").write_text("# tcmdp report\n")
    return tmp_path / "sweep"


def test_answer_from_a_sweep(sweep, tmp_path):
    out = tmp_path / "out"
    assert pendulum.main([str(sweep), "--out", str(out), "--wall-seconds", "12.5"]) == 0
    result = json.loads((out / "answer.json").read_text())["answer"]
    pairs = {p: {(c["tc"], c["baseline"]): c for c in result[p]["comparisons"]} for p in result}
    assert pairs["tc_worst"][("TC-M2TD3", "M2TD3")]["verdict"] == "better"
    assert pairs["tc_worst"][("TC-M2TD3", "M2TD3")]["diff"] == pytest.approx(300.0)
    assert pairs["tc_worst"][("TC-M2TD3", "DR")]["verdict"] == "not resolved"
    assert pairs["static_worst"][("TC-M2TD3", "M2TD3")]["verdict"] == "worse"
    assert pairs["tc_worst"][("TC-M2TD3", "TD3")]["verdict"] == "better"
    assert set(pairs["tc_worst"]) == {("TC-M2TD3", "M2TD3"), ("TC-M2TD3", "DR"), ("TC-M2TD3", "TD3")}  # no RARL
    assert result["tc_worst"]["counts"] == {"better": 2, "worse": 0, "not resolved": 1, "too few seeds": 0}
    # The fake runs' static average lies below their TC worst case (their grid's returns fall from it).
    above = {"runs": 12, "above": 12, "per_method": dict.fromkeys(VALUES, 3)}
    assert result["tc_worst"]["above_static_average"] == above
    assert "In 12 of 12 runs the TC worst case is above the run's own static average" in (out / "answer.md").read_text()
    harm = result["tc_worst"]["harm"]
    assert (harm["runs"], harm["unharmed"]) == (12, 0) and harm["methods"]["DR"]["harm"] == pytest.approx(25.0)
    assert "| DR | 3 | -341.7 | -366.7 | 25.0 | [25.0, 25.0] | 0 |" in (out / "answer.md").read_text()
    # Holm over the protocol's 3 pairs: the smallest p is multiplied by 3.
    ps = sorted(c["p"] for c in result["tc_worst"]["comparisons"])
    assert min(c["p_holm"] for c in result["tc_worst"]["comparisons"]) == pytest.approx(3 * ps[0])
    assert pairs["tc_worst"][("TC-M2TD3", "M2TD3")]["p_improvement"] == 1.0
    m2td3 = result["tc_worst"]["methods"]["M2TD3"]
    assert m2td3["n"] == 3 and m2td3["mean"] == pytest.approx(-500.0) and m2td3["low"] < -500 < m2td3["high"]
    md = (out / "answer.md").read_text()
    assert "| TC-M2TD3 | M2TD3 | +300.0 |" in md and "2 better, 0 worse, 1 not resolved of 3 pairs" in md
    assert "Holm's adjustment over this protocol's 3 pairs" in md
    record = json.loads((out / "run.json").read_text())
    assert record["wall_seconds"] == 12.5 and record["worker_seconds"] == 127.0  # --wall-seconds wins
    # The cost: training from each run's metrics (1000 steps at 1000 steps/s), evaluation from sweep.json.
    assert record["cost"]["per_method"]["DR"] == {"runs": 3, "train_s": pytest.approx(3.0), "eval_s": 7.0}
    assert record["cost"]["total"]["runs"] == 12 and record["cost"]["total"]["eval_s"] == 7.0
    assert record["command"] == "tcmdp sweep pendulum --out sweep --workers 2" and record["commit"] == "def5678"
    again = tmp_path / "again"
    assert pendulum.main([str(sweep), "--out", str(again)]) == 0
    assert json.loads((again / "run.json").read_text())["wall_seconds"] == 105.5  # the invocations' sum
    assert all("=" not in r for r in record["runs"]) and len(record["runs"]) == 12  # the ablation run is not main
    assert record["warnings"] == ["not trained, left out: Pendulum-v1/RARL/seed-0"]
    # The archive keeps the archived runs' task records (a sweep into it takes them over) and the invocations.
    kept = json.loads((out / "sweep.json").read_text())
    assert {t["run"] for t in kept["tasks"].values()} == set(record["runs"])
    assert kept["invocations"] == record["invocations"] and "out" not in kept
    assert record["tasks"]["runs"] == record["tasks"]["trained"] == 12  # counted over sweep.json's tasks
    assert (out / "report" / "tables.md").is_file() and (out / "answer.png").stat().st_size > 1000
    # The report is built from the archive the answer wrote beside it: the runs' small files, agents cut.
    assert json.loads((out / "report" / "summary.json").read_text())["runs"][0].startswith("../runs/Pendulum-v1/")
    assert (out / "runs" / "Pendulum-v1" / "TD3" / "seed-0" / "agents" / "agent-000001000.pt").is_file()
    assert not list((out / "runs").rglob("checkpoint.pt"))
    assert record["reports"]["report"] == record["runs"] and record["bridge"] is None
    assert (out / "profiles.png").stat().st_size > 1000
    assert m2td3["iqm_low"] <= m2td3["iqm"] <= m2td3["iqm_high"] and "50,000 resamples" in md


def test_not_a_sweep_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        pendulum.main([str(tmp_path), "--out", str(tmp_path / "out")])
    assert exc.value.code == 2 and "has no sweep.json" in capsys.readouterr().err


def test_the_answer_rebuilds_from_its_own_scores(sweep, tmp_path):
    first, again = tmp_path / "first", tmp_path / "again"
    assert pendulum.main([str(sweep), "--out", str(first)]) == 0
    assert pendulum.main(["--scores", str(first / "answer.json"), "--out", str(again)]) == 0
    assert (again / "answer.md").read_text() == (first / "answer.md").read_text()
    assert json.loads((again / "answer.json").read_text()) == json.loads((first / "answer.json").read_text())
    with pytest.raises(SystemExit) as exc:
        pendulum.main([str(sweep), "--scores", str(first / "answer.json"), "--out", str(again)])
    assert exc.value.code == 2


def test_the_answer_rebuilds_from_its_archive_byte_for_byte(sweep, tmp_path, capsys):
    first, again = tmp_path / "first", tmp_path / "again"
    assert pendulum.main([str(sweep), "--out", str(first), "--no-progress"]) == 0
    capsys.readouterr()
    assert pendulum.main(["--rebuild", str(first), "--out", str(again), "--check", "--no-progress"]) == 0
    out = capsys.readouterr().out
    made = int(out.split(" of ")[1].split()[0])
    assert f"{made} of {made} rebuilt files are byte for byte the archive's" in out and made >= 10
    assert (again / "answer.pdf").read_bytes() == (first / "answer.pdf").read_bytes()
    # A result changed in the archive changes what the rebuild gives, and the check says where.
    tc = first / "runs" / "Pendulum-v1" / "TC-M2TD3" / "seed-0" / "eval" / "tc_worst.json"
    result = json.loads(tc.read_text())
    result["mean"] -= 1000.0
    atomic_write_json(tc, result)
    assert pendulum.main(["--rebuild", str(first), "--out", str(tmp_path / "third"), "--check"]) == 1
    out = capsys.readouterr().out
    assert "differs: answer.json" in out and "differs: answer.md" in out
    with pytest.raises(SystemExit) as exc:
        pendulum.main(["--check", "--scores", str(first / "answer.json"), "--out", str(again)])
    assert exc.value.code == 2


@pytest.mark.slow
def test_a_slice_of_real_runs_rebuilds_with_its_bridge_byte_for_byte(tmp_path, capsys):
    # Three tiny trained and evaluated runs as a sweep leaves them (one of a radius ablation), the answer with the
    # exact bridge on a small grid, then the rebuild from the archive alone into another folder: every file the
    # same bytes.
    sweep, sizes = tmp_path / "sweep", ProtocolSettings.from_flat(TINY_SIZES)
    tasks = {}
    torch.set_num_threads(1)
    ablation = "Pendulum-v1/TC-RARL/radius=0.5/seed-0"
    for key in ("Pendulum-v1/TD3/seed-0", "Pendulum-v1/TC-RARL/seed-0", ablation):
        method, radius = key.split("/")[1], {"radius": 0.5} if key == ablation else {}
        td3 = TD3Config(learning_starts=100, batch_size=16, hidden=16)
        cfg = TrainConfig(
            env="Pendulum-v1", method=method, steps=200, checkpoint_every=200, log_every=100, td3=td3, **radius
        )
        run = prepare_run_dir(sweep / "runs" / key, cfg)
        assert Trainer(cfg, run, progress=False).run() == "done"
        mark_done(run, cfg)
        evaluate_run(Evaluation(run_dir=run), sizes, progress=False)
        tasks[f"train:{key}"] = {"run": key, "kind": "train", "state": "done", "wall_s": 1.0}
    atomic_write_json(sweep / "sweep.json", {"tasks": tasks, "counts": {"runs": 3}, "invocations": []})
    first, again = tmp_path / "answer", tmp_path / "again"
    bridge = json.dumps({"n_theta": 5, "n_thdot": 5, "n_torque": 3, "n_psi": 3, "tol": 1e-4})
    assert pendulum.main([str(sweep), "--out", str(first), "--bridge", bridge, "--no-progress"]) == 0
    rows = json.loads((first / "bridge" / "bridge.json").read_text())["rows"]
    # Every agent at every radius, the ablation's beside the main ones (after them), named inside the archive.
    agents = ["runs/Pendulum-v1/TC-RARL/seed-0", "runs/Pendulum-v1/TD3/seed-0", f"runs/{ablation}"]
    assert [(r["agent"], r["L"]) for r in rows] == [(a, L) for a in agents for L in (0.0, 0.5, 1.0)]
    assert {r["method"] for r in rows} == {"TD3", "TC-RARL"} and rows[-1]["trained_L"] == 0.5
    labels = {r["method"] for r in csv.DictReader((first / "bridge" / "summary.csv").open())}
    assert len(labels) == 3 and "TC-RARL (trained L=0.5)" in labels  # the ablation's agent is a row of its own
    capsys.readouterr()
    assert pendulum.main(["--rebuild", str(first), "--out", str(again), "--check", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert (
        "differs" not in out
        and (again / "bridge" / "bridge.csv").read_bytes() == (first / "bridge" / "bridge.csv").read_bytes()
    )
    assert len(list((again / "bridge" / "agents").iterdir())) == 3  # solved again, not read from the archive
    # Archived again with the rows the first archive kept: none solved, the same bridge.
    from tcmdp.bridge import tables as exact_bridge

    def solved(*args):
        raise AssertionError("solved again")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(exact_bridge, "_run_rows", solved)
        third = tmp_path / "third"
        args = [str(sweep), "--out", str(third), "--bridge", bridge, "--reuse-bridge", str(first), "--no-progress"]
        assert pendulum.main(args) == 0
    assert (third / "bridge" / "bridge.csv").read_bytes() == (first / "bridge" / "bridge.csv").read_bytes()


def test_reusing_a_bridge_needs_an_archive_that_kept_one(sweep, tmp_path, capsys):
    bridge = ["--bridge", '{"n_psi": 3}']
    with pytest.raises(SystemExit) as exc:
        pendulum.main([str(sweep), "--out", str(tmp_path / "out"), *bridge, "--reuse-bridge", str(tmp_path)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and f"{str(tmp_path)!r} has no bridge/agents/*.json" in err
    for args in (
        ["--rebuild", str(sweep), "--out", str(tmp_path / "x"), *bridge, "--reuse-bridge", str(sweep)],
        [str(sweep), "--out", str(tmp_path / "y"), "--reuse-bridge", str(sweep)],  # no bridge to reuse it for
    ):
        with pytest.raises(SystemExit) as exc:
            pendulum.main(args)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and "--reuse-bridge goes with a sweep directory and --bridge" in err


def test_an_unknown_bridge_setting_is_named(sweep, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        pendulum.main([str(sweep), "--out", str(tmp_path / "out"), "--bridge", '{"n_phi": 3}', "--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "bridge settings must be among" in err and "got ['n_phi']" in err
