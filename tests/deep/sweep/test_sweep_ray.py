"""``tcmdp sweep`` on a local Ray instance with 2 workers, at tiny sizes: the same numbers as the runs done one by
one, a killed worker's run resumed exactly, a training stopped by SIGTERM submitted again and resumed exactly, a
finished sweep left alone, a bad spec refused before Ray, a failed training reported beside the others, and a
cluster started with ``ray start --head``."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

from tcmdp.cli import main as cli_main
from tcmdp.deep.evaluation.api import Evaluation, ProtocolSettings, evaluate_run
from tcmdp.deep.sweep.archive import archive_runs, archive_state
from tcmdp.deep.sweep.spec import spec_from_toml
from tcmdp.deep.sweep.tasks import read_record
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow

TINY = """
envs = ["Pendulum-v1"]
methods = {methods}
seeds = {seeds}
steps = {steps}
checkpoint_every = 200
log_every = 100
metrics = "jsonl"
[td3]
learning_starts = {starts}
batch_size = 32
hidden = 32
[eval]
protocols = {protocols}
grid_size = 2
episodes = 1
n_envs = 2
horizon = 20
fixed_episodes = 1
adversary_steps = 60
adversary_episodes = 1
"""


def tiny_spec(tmp_path: Path, name: str = "tiny", extra: str = "", **fields) -> Path:
    values = {"methods": '["TD3", "TC-RARL"]', "seeds": "[0, 1]", "steps": 200, "starts": 150}
    values["protocols"] = '["static", "fixed", "tc-worst"]'
    values.update(fields)
    path = tmp_path / f"{name}.toml"
    path.write_text(TINY.format(**values) + extra)
    return path


@pytest.fixture(scope="module")
def local_ray():
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _rows(run_dir: Path) -> list[dict]:
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k != "sps"} for line in lines]


def _numbers(run_dir: Path) -> dict:
    static = json.loads((run_dir / "eval" / "static.json").read_text())
    fixed = json.loads((run_dir / "eval" / "fixed.json").read_text())
    worst = json.loads((run_dir / "eval" / "tc_worst.json").read_text())
    return {"static": static["returns"], "fixed": fixed["schedules"], "tc": (worst["returns"], worst["curve"])}


def one_by_one(spec_path: Path, out: Path) -> None:
    """The sweep's runs done by hand: train, then 'tcmdp evaluate' with the spec's options, in this process."""
    torch.set_num_threads(1)
    spec = spec_from_toml(spec_path)
    for run in spec.unique_runs():
        run_dir = out / run.key
        cfg = TrainConfig(**run.config)
        Trainer(cfg, prepare_run_dir(run_dir, cfg), progress=False).run()
        evaluate_run(Evaluation(run_dir=run_dir), ProtocolSettings.from_flat(spec.evaluation()), progress=False)


def test_sweep_matches_runs_done_one_by_one_then_restarts_idle_and_reports_a_bad_config(tmp_path, local_ray, capsys):
    spec = tiny_spec(tmp_path)
    out = tmp_path / "sweep"
    assert cli_main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 0
    one_by_one(spec, tmp_path / "by-hand")
    for method in ("TD3", "TC-RARL"):
        for seed in (0, 1):
            key = f"Pendulum-v1/{method}/seed-{seed}"
            assert _rows(out / "runs" / key) == _rows(tmp_path / "by-hand" / key)
            assert _numbers(out / "runs" / key) == _numbers(tmp_path / "by-hand" / key)
    state = json.loads((out / "sweep.json").read_text())
    assert len(state["tasks"]) == 4 * 6  # per run: train, 2 static shards, their merge, fixed, tc-worst
    assert {t["state"] for t in state["tasks"].values()} == {"done"}
    assert all(t["attempts"] == 1 and t["host"] == socket.gethostname() for t in state["tasks"].values())
    # The invocation that ran them: its exact command line, the commit, its wall time.
    (invocation,) = state["invocations"]
    assert invocation["command"] == f"tcmdp sweep {spec} --out {out} --no-progress"
    assert "commit" in invocation and invocation["wall_s"] > 0
    assert (out / "report" / "tables.md").is_file()
    assert not list(out.glob("runs/*/*/*/eval/static.chunk-*.json"))  # merged into static.json

    # Started again: nothing is redone.
    capsys.readouterr()

    def stamps_now():  # of every file but the sweep's lock, which records its latest holder
        return {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p != out / ".lock"}

    stamps = stamps_now()
    assert cli_main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 0
    assert "nothing to do, all 24 tasks of 'tiny' finished" in capsys.readouterr().out
    assert stamps == stamps_now()

    # A config the spec check refuses never reaches Ray: nothing runs, nothing changes.
    refused = tiny_spec(tmp_path, "refused", extra='[[grid]]\nname = "bad"\nmethods = ["DR"]\n[grid.td3]\ntau = -1.0\n')
    with pytest.raises(SystemExit) as exit_:
        cli_main(["sweep", str(refused), "--out", str(out), "--no-progress"])
    assert exit_.value.code == 2 and "grid 'bad': tau must be > 0, got -1.0" in capsys.readouterr().err
    assert stamps == stamps_now()

    # One more grid whose training fails in its task (a file where its run directory goes): reported, not
    # retried; the rest stays done.
    bad = tiny_spec(tmp_path, extra='[[grid]]\nname = "bad"\nmethods = ["DR"]\nseeds = [0]\n')
    (out / "runs" / "Pendulum-v1" / "DR").mkdir(parents=True)
    (out / "runs" / "Pendulum-v1" / "DR" / "seed-0").write_text("in the way")
    assert cli_main(["sweep", str(bad), "--out", str(out), "--no-progress"]) == 1
    printed = capsys.readouterr().out
    assert "failed: train:Pendulum-v1/DR/seed-0: NotADirectoryError" in printed
    state = json.loads((out / "sweep.json").read_text())["tasks"]
    assert state["train:Pendulum-v1/DR/seed-0"]["state"] == "failed"
    assert state["train:Pendulum-v1/DR/seed-0"]["attempts"] == 1
    assert state["fixed:Pendulum-v1/DR/seed-0"]["state"] == "blocked"
    assert sum(t["state"] == "done" for t in state.values()) == 24

    # The report alone, from what has finished (no Ray).
    (out / "report" / "tables.md").unlink()
    assert cli_main(["sweep", str(bad), "--out", str(out), "--report-only"]) == 0
    assert f"report: {out / 'report' / 'tables.md'}" in capsys.readouterr().out
    assert (out / "report" / "tables.md").is_file()


def _sweep_signalling_the_training(spec: Path, out: Path, task: str, signum: int, *options: str) -> tuple[int, int]:
    """Run the sweep of ``spec`` and send ``signum`` to the worker of ``task`` once it has passed its first
    checkpoint (at step 200, mid-episode at 300); returns the sweep's exit code and the signalled PID."""
    signalled: list[int] = []

    def signal_after_first_checkpoint():
        deadline = time.time() + 300
        while time.time() < deadline:
            record = read_record(out, task)
            if record.get("step", 0) >= 300:
                assert record["pid"] != os.getpid()
                os.kill(record["pid"], signum)
                signalled.append(record["pid"])
                return
            time.sleep(0.02)

    watcher = threading.Thread(target=signal_after_first_checkpoint)
    watcher.start()
    status = cli_main(["sweep", str(spec), "--out", str(out), "--no-progress", *options])
    watcher.join()
    assert signalled
    return status, signalled[0]


def test_a_killed_worker_is_retried_and_its_run_resumes_exactly(tmp_path, local_ray):
    spec = tiny_spec(tmp_path, methods='["TD3"]', seeds="[3]", steps=800, starts=100, protocols='["fixed"]')
    out = tmp_path / "sweep"
    task = "train:Pendulum-v1/TD3/seed-3"
    status, killed = _sweep_signalling_the_training(spec, out, task, signal.SIGKILL)
    assert status == 0
    state = json.loads((out / "sweep.json").read_text())["tasks"][task]
    assert state["state"] == "done" and state["attempts"] == 2 and state["pid"] != killed
    one_by_one(spec, tmp_path / "by-hand")
    rows = _rows(out / "runs" / "Pendulum-v1/TD3/seed-3")
    assert [r["step"] for r in rows] == list(range(100, 801, 100))  # every row once
    assert rows == _rows(tmp_path / "by-hand" / "Pendulum-v1/TD3/seed-3")


def test_a_training_stopped_by_sigterm_is_submitted_again_and_resumes(tmp_path, local_ray):
    # As ray stop, Slurm or a spot preemption stop a worker; one worker, so the retry waits for no other task.
    spec = tiny_spec(tmp_path, methods='["TD3"]', seeds="[4]", steps=800, starts=100, protocols='["fixed"]')
    out = tmp_path / "sweep"
    task = "train:Pendulum-v1/TD3/seed-4"
    status, _ = _sweep_signalling_the_training(spec, out, task, signal.SIGTERM, "--workers", "1")
    assert status == 0
    state = json.loads((out / "sweep.json").read_text())["tasks"][task]
    assert (state["state"], state["attempts"], state["preempted"]) == ("done", 2, 1)
    # The checkpoint the signal wrote falls mid-episode; the resume replays that episode into the uninterrupted run,
    # every metrics row once.
    one_by_one(spec, tmp_path / "by-hand")
    rows = _rows(out / "runs" / "Pendulum-v1/TD3/seed-4")
    assert [r["step"] for r in rows] == list(range(100, 801, 100))
    assert rows == _rows(tmp_path / "by-hand" / "Pendulum-v1/TD3/seed-4")
    assert (out / "runs" / "Pendulum-v1/TD3/seed-4" / "eval" / "fixed.json").is_file()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_address_joins_a_cluster_started_with_ray_start(tmp_path):
    # The venv's python runs 'ray start', so the cluster's workers import this checkout's tcmdp.
    ray_cli = [sys.executable, "-c", "from ray.scripts.scripts import main; main()"]
    port = _free_port()
    head = subprocess.Popen(
        [*ray_cli, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2"]
        + ["--include-dashboard=false", "--disable-usage-stats", "--block"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        spec = tiny_spec(tmp_path, methods='["TD3"]', seeds="[0]", protocols='["fixed"]')
        out = tmp_path / "sweep"
        cmd = [sys.executable, "-m", "tcmdp", "sweep", str(spec), "--out", str(out), "--no-progress"]
        deadline = time.time() + 180  # the head takes a while to come up on a loaded machine
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.5)
        done = subprocess.run([*cmd, "--address", f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stdout + done.stderr
        state = json.loads((out / "sweep.json").read_text())
        assert {t["state"] for t in state["tasks"].values()} == {"done"}
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        head.wait(timeout=60)


def test_a_study_swept_wave_by_wave_keeps_every_waves_record(tmp_path, local_ray, capsys):
    # --seeds 0, then --seeds 1: sweep.json keeps the first wave's tasks as they were (their wall times are the
    # study's cost), and the whole spec afterwards finds every task finished.
    spec = tiny_spec(
        tmp_path,
        methods='["TD3"]',
        protocols='["fixed"]',
        extra='[[grid]]\nname = "more"\nmethods = ["DR"]\nseeds = [0]\n',
    )
    out = tmp_path / "sweep"

    def tasks_of():
        return json.loads((out / "sweep.json").read_text())["tasks"]

    assert cli_main(["sweep", str(spec), "--out", str(out), "--no-progress", "--seeds", "0"]) == 0
    first = tasks_of()
    runs = ["Pendulum-v1/DR/seed-0", "Pendulum-v1/TD3/seed-0"]
    assert sorted(first) == [f"{kind}:{run}" for kind in ("fixed", "train") for run in runs]
    assert cli_main(["sweep", str(spec), "--out", str(out), "--no-progress", "--seeds", "1"]) == 0
    both = tasks_of()
    assert sorted(both) == sorted([*first, "fixed:Pendulum-v1/TD3/seed-1", "train:Pendulum-v1/TD3/seed-1"])
    assert {k: both[k] for k in first} == first
    capsys.readouterr()
    assert cli_main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 0
    assert "nothing to do, all 6 tasks" in capsys.readouterr().out and tasks_of() == both
    # Every task done but one grid's report missing: the reports are written again, not "nothing to do", and
    # without an invocation of their own (no task ran).
    invocations = json.loads((out / "sweep.json").read_text())["invocations"]
    shutil.rmtree(out / "report-more")
    assert cli_main(["sweep", str(spec), "--out", str(out), "--no-progress", "--grids", "more"]) == 0
    assert "writing the missing reports" in capsys.readouterr().out
    assert (out / "report-more" / "summary.json").is_file()
    assert json.loads((out / "sweep.json").read_text())["invocations"] == invocations


def test_an_archived_study_is_extended_not_restarted(tmp_path, local_ray, capsys):
    # A finished sweep kept as an archive (archive_runs: its runs' small files, the agents cut to their actors; no
    # checkpoints, adversary state, TensorBoard logs or sweep.json). Sweeping a spec with one more seed into it
    # trains and evaluates only the new seed; every archived file is left as it is.
    first = tiny_spec(tmp_path, "first", seeds="[0]", methods='["TD3"]')
    sweep_dir, out = tmp_path / "sweep", tmp_path / "study"
    assert cli_main(["sweep", str(first), "--out", str(sweep_dir), "--no-progress"]) == 0
    key = "Pendulum-v1/TD3/seed-0"
    written = archive_runs([key], sweep_dir, out)
    archived = out / "runs" / key
    assert sorted(p.relative_to(archived).as_posix() for p in written) == [
        "agents/agent-000000200.pt",
        "config.json",
        "done.json",
        "eval/fixed.json",
        "eval/static.json",
        "eval/tc_worst.json",
        "metrics.jsonl",
    ]
    full, actor = sweep_dir / "runs" / key / "agents" / "agent-000000200.pt", archived / "agents" / "agent-000000200.pt"
    assert actor.stat().st_size < full.stat().st_size / 5
    assert archive_runs([key], sweep_dir, out) == []  # archiving again writes nothing

    def stamps_now():  # of every file but the locks, which record their latest holder
        return {p: p.stat().st_mtime_ns for p in archived.rglob("*") if p.is_file() and p.name != ".lock"}

    stamps = stamps_now()
    numbers = _numbers(archived)

    more = tiny_spec(tmp_path, "more", seeds="[0, 1]", methods='["TD3"]')
    capsys.readouterr()
    assert cli_main(["sweep", str(more), "--out", str(out), "--no-progress"]) == 0
    assert stamps_now() == stamps
    assert _numbers(archived) == numbers
    state = json.loads((out / "sweep.json").read_text())["tasks"]
    assert {t["state"] for t in state.values()} == {"done"}
    assert (out / "runs" / "Pendulum-v1" / "TD3" / "seed-1" / "eval" / "tc_worst.json").is_file()
    invocations = json.loads((out / "sweep.json").read_text())["invocations"]
    assert [i["command"].split()[2] for i in invocations] == [str(more)]  # the archive kept no sweep.json


def test_an_archive_with_its_sweep_state_is_extended_without_rerunning_its_tasks(tmp_path, local_ray, capsys):
    # archive_state keeps the archived runs' task records: a sweep into the archive takes them over as finished
    # (their wall times, the study's cost, included) instead of running them again as no-ops.
    first = tiny_spec(tmp_path, "first", seeds="[0]", methods='["TD3"]', protocols='["static", "fixed"]')
    sweep_dir, out = tmp_path / "sweep", tmp_path / "study"
    assert cli_main(["sweep", str(first), "--out", str(sweep_dir), "--no-progress"]) == 0
    key = "Pendulum-v1/TD3/seed-0"
    archive_runs([key], sweep_dir, out)
    state = json.loads((sweep_dir / "sweep.json").read_text())
    path = archive_state(state, [key], out)
    kept = json.loads(path.read_text())
    assert set(kept) == {"spec", "invocations", "tasks"} and kept["invocations"] == state["invocations"]
    assert kept["tasks"] == state["tasks"] and len(kept["tasks"]) == 5  # train, 2 shards, merge, fixed
    more = tiny_spec(tmp_path, "more", seeds="[0, 1]", methods='["TD3"]', protocols='["static", "fixed"]')
    capsys.readouterr()
    assert cli_main(["sweep", str(more), "--out", str(out), "--no-progress"]) == 0
    assert "5 tasks to run (5 finished before)" in capsys.readouterr().out
    after = json.loads((out / "sweep.json").read_text())
    assert {k: after["tasks"][k] for k in kept["tasks"]} == kept["tasks"]
    assert len(after["invocations"]) == 2
