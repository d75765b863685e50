"""Run directories: determinism, resume (in-process and after a real SIGINT), NaN stop, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings

import pytest
import torch

from tcmdp.cli import main as cli_main
from tcmdp.deep.train import NonFiniteLoss, Trainer, prepare_run_dir
from tcmdp.deep.train.checkpoint import write_checkpoint
from tests.agents_helpers import tiny_config, train


def _params(trainer) -> list[torch.Tensor]:
    agent = getattr(trainer, "agent", trainer)
    return [p.detach().clone() for p in agent.core.actor.parameters()]


@pytest.mark.floatpath
def test_same_seed_same_run_on_cpu(tmp_path):
    runs = [train(tiny_config(method="TC-RARL", steps=300, seed=s), tmp_path / str(i)) for i, s in enumerate([4, 4, 5])]
    a, b, c = runs
    assert torch.equal(a.buffer.storage, b.buffer.storage)
    assert all(torch.equal(x, y) for x, y in zip(_params(a), _params(b)))
    assert not torch.equal(a.buffer.storage, c.buffer.storage)
    metrics = [(r.out / "metrics.csv").read_text().splitlines() for r in runs]
    strip = [[",".join(v for k, v in enumerate(line.split(",")) if k != 2) for line in m] for m in metrics]  # sps
    assert strip[0] == strip[1] != strip[2]


def _rows(path) -> list[dict]:
    """A run's metric rows without ``sps`` (a rate of wall time)."""
    return [{k: v for k, v in json.loads(line).items() if k != "sps"} for line in path.read_text().splitlines()]


def _same_run(ours: Trainer, theirs: Trainer) -> None:
    """Every transition, every network, target and optimiser moment, and every metric row but ``sps``."""
    assert (ours.step, ours.buffer.size, ours.updates) == (theirs.step, theirs.buffer.size, theirs.updates)
    assert ours.episodes == theirs.episodes
    assert torch.equal(ours.buffer.storage, theirs.buffer.storage)
    a, b = _tensors(ours.agent.state_dict()), _tensors(theirs.agent.state_dict())
    assert len(a) == len(b) > 10 and all(torch.equal(x, y) for x, y in zip(a, b))
    assert _rows(ours.out / "metrics.jsonl") == _rows(theirs.out / "metrics.jsonl")


@pytest.mark.floatpath
def test_a_run_stopped_mid_episode_resumes_into_the_uninterrupted_run(tmp_path):
    # Pendulum-v1 episodes last 200 steps: the checkpoint the signal writes at step 250 falls mid-episode, and
    # the resume replays that episode's first 50 steps.
    cfg = tiny_config(method="Stacked-TC-M2TD3", steps=400, checkpoint_every=100, log_every=50, metrics="jsonl")
    whole = train(cfg, tmp_path / "whole")

    def stop_at_250(trainer, row):
        if trainer.step == 250:
            trainer.stop(signal.SIGTERM)

    cut = Trainer(cfg, prepare_run_dir(tmp_path / "cut", cfg), progress=False)
    assert cut.run(callback=stop_at_250) == "interrupted"
    state = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=True)
    assert state["step"] == 250 and state["episode"]["a"].shape == (50, 1)
    resumed = Trainer(cfg, tmp_path / "cut", resume=True, progress=False)
    assert resumed.step == 250 and resumed.buffer.size == 250
    assert resumed.run() == "done"
    _same_run(resumed, whole)
    steps = [row["step"] for row in _rows(tmp_path / "cut" / "metrics.jsonl")]
    assert steps == list(range(50, 401, 50))  # no duplicated rows around the interruption


class _StopAt:
    """Stops a trainer after env step ``step``, between two metric rows (as a signal may)."""

    def __init__(self, trainer: Trainer, step: int) -> None:
        self.trainer, self.step, self.add = trainer, step, trainer.buffer.add
        trainer.buffer.add = self

    def __call__(self, *args) -> None:
        self.add(*args)
        if self.trainer.step + 1 == self.step:  # add comes before the step counter moves
            self.trainer.stop(signal.SIGTERM)


@pytest.mark.floatpath
@pytest.mark.parametrize("method", ["TC-RARL", "M2TD3"])
def test_a_mujoco_run_stopped_between_rows_and_mid_episode_resumes_exactly(tmp_path, method):
    # Hopper-v5 falls after tens of steps: its episodes have every length, and a stop at step 173 is inside
    # one of them and inside the logging window of steps 101-200.
    cfg = tiny_config("Hopper-v5", method, steps=300, checkpoint_every=150, log_every=100, metrics="jsonl")
    whole = train(cfg, tmp_path / "whole")
    cut = Trainer(cfg, prepare_run_dir(tmp_path / "cut", cfg), progress=False)
    _StopAt(cut, 173)
    assert cut.run() == "interrupted"
    state = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=True)
    assert state["step"] == 173 and state["episode"] is not None and state["window"]["n"] == 73
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the replay ends in the checkpoint's observation
        resumed = Trainer(cfg, tmp_path / "cut", resume=True, progress=False)
        assert resumed.run() == "done"
    _same_run(resumed, whole)


def test_a_replay_that_ends_elsewhere_warns_and_goes_on(tmp_path):
    cfg = tiny_config(steps=300, checkpoint_every=150, log_every=100, metrics="jsonl")
    cut = Trainer(cfg, prepare_run_dir(tmp_path / "cut", cfg), progress=False)
    _StopAt(cut, 120)
    assert cut.run() == "interrupted"
    path = tmp_path / "cut" / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    state["episode"]["obs"] += 1.0  # as if the checkpoint's env had stepped along another float path
    write_checkpoint(tmp_path / "cut", state, keep_previous=False)
    with pytest.warns(RuntimeWarning, match="episode in flight at step 120 replayed to another observation"):
        resumed = Trainer(cfg, tmp_path / "cut", resume=True, progress=False)
    assert resumed.run() == "done" and resumed.step == 300
    # An episode that ends before its recorded actions do (Pendulum-v1's 200-step limit, 250 actions here).
    state["episode"]["a"] = state["episode"]["a"][:1].repeat(250, 1)
    write_checkpoint(tmp_path / "cut", state, keep_previous=False)
    with pytest.warns(RuntimeWarning, match="step 120 ended after 200 of its 250 steps; a new episode starts"):
        resumed = Trainer(cfg, tmp_path / "cut", resume=True, progress=False)
    assert resumed.run() == "done" and resumed.step == 300


def _tensors(state) -> list[torch.Tensor]:
    if isinstance(state, torch.Tensor):
        return [state]
    if isinstance(state, dict):
        return [t for key in sorted(state, key=str) for t in _tensors(state[key])]
    if isinstance(state, (list, tuple)):
        return [t for item in state for t in _tensors(item)]
    return []


@pytest.mark.floatpath
def test_a_run_resumed_between_episodes_is_the_uninterrupted_run(tmp_path):
    # Pendulum-v1 episodes last 200 steps: a checkpoint at step 200 falls between two episodes.
    cfg = tiny_config(method="TC-RARL", steps=400, checkpoint_every=200, log_every=100)
    whole = train(cfg, tmp_path / "whole")

    def stop_at_200(trainer, row):
        if trainer.step == 200:
            trainer.stop(signal.SIGTERM)

    cut = Trainer(cfg, prepare_run_dir(tmp_path / "cut", cfg), progress=False)
    assert cut.run(callback=stop_at_200) == "interrupted"
    resumed = Trainer(cfg, tmp_path / "cut", resume=True, progress=False)
    assert resumed.run() == "done"
    assert torch.equal(resumed.buffer.storage, whole.buffer.storage)
    ours, theirs = _tensors(resumed.agent.state_dict()), _tensors(whole.agent.state_dict())
    assert len(ours) == len(theirs) > 20  # networks, targets, optimiser moments of agent and adversary
    assert all(torch.equal(a, b) for a, b in zip(ours, theirs))
    assert (tmp_path / "cut" / "metrics.csv").read_text().count("\n") == 5  # header + rows at 100..400


def test_sigint_saves_a_checkpoint_and_resume_finishes(tmp_path):
    out = tmp_path / "run"
    args = (
        "--env Pendulum-v1 --method TD3 --steps 3000 --learning-starts 2800 --log-every 100 --threads 1 --no-progress"
    )
    cmd = [sys.executable, "-m", "tcmdp", "train", *args.split(), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 120
    while not (out / "metrics.csv").exists() or len((out / "metrics.csv").read_text().splitlines()) < 3:
        assert time.time() < deadline and proc.poll() is None, proc.stdout.read() if proc.poll() else "timeout"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, output
    assert "checkpoint saved; continue with: tcmdp train --resume" in output
    step = torch.load(out / "checkpoint.pt", weights_only=True)["step"]
    assert 200 <= step < 3000
    with pytest.raises(SystemExit) as exc:  # a resume that contradicts the saved config is refused
        cli_main(["train", "--resume", str(out), "--method", "DR"])
    assert exc.value.code == 2
    assert cli_main(["train", "--resume", str(out), "--no-progress", "--threads", "1"]) == 0
    state = torch.load(out / "checkpoint.pt", weights_only=True)
    assert state["step"] == 3000 and state["buffer"]["size"] == 3000 and state["updates"] == 200


def test_resume_mismatch_message(tmp_path, capsys):
    train(tiny_config(steps=120), tmp_path)
    with pytest.raises(SystemExit):
        cli_main(["train", "--resume", str(tmp_path), "--seed", "9"])
    assert "its config.json has seed=0, but 9 was given" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli_main(["train", "--resume", str(tmp_path / "nowhere")])
    assert "has no config.json" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli_main(
            ["train", "--out", str(tmp_path), "--env", "Pendulum-v1", "--steps", "300", "--learning-starts", "100"]
        )
    err = capsys.readouterr().err
    assert "is not empty (holds agents, checkpoint.pt, config.json, metrics.csv, tb): continue its run" in err
    assert "with --resume (resume=True), replace it with --overwrite" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--method", "SAC"], "method must be one of ['TD3', 'DR', 'M2TD3'"),
        (["--env", "Cartpole-v1"], "env must be one of ['Ant-v5', 'HalfCheetah-v5', 'Hopper-v5'"),
        (["--method", "TD3", "--variant", "stacked"], "method 'TD3' has variant 'vanilla', got variant='stacked'"),
        (["--steps", "0"], "steps must be a positive integer, got 0"),
        (["--steps", "-5"], "steps must be a positive integer, got -5"),
        (["--radius", "-1"], "radius must be finite and >= 0"),
        (["--device", "tpu"], "device must be 'cpu' or 'cuda[:N]', got 'tpu'"),
        (["--device", "cudax"], "device must be 'cpu' or 'cuda[:N]', got 'cudax'"),
        (["--seed", "-1"], "seed must be an integer in [0, 2**63), got -1"),
        (["--threads", "0"], "(this machine's cores), got 0"),
    ],
)
def test_bad_input_is_a_clean_cli_error(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        cli_main(["train", "--out", str(tmp_path / "x"), *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_unknown_variant_lists_the_valid_ones(capsys):
    with pytest.raises(SystemExit):
        cli_main(["train", "--method", "TC-RARL", "--variant", "blind"])
    assert "choose from 'vanilla', 'stacked', 'oracle'" in capsys.readouterr().err


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    cfg = tiny_config(steps=400, checkpoint_every=100, log_every=50)

    def poison(trainer, row):
        if trainer.step == 250:
            with torch.no_grad():
                trainer.agent.core.critic.w3.fill_(float("nan"))

    trainer = Trainer(cfg, prepare_run_dir(tmp_path, cfg), progress=False)
    # The NaN critic makes the actor's next action NaN: the run stops there, before the step-300 metrics row.
    stop = r"non-finite action at step 25\d: .*last good checkpoint is .*checkpoint\.pt"
    with pytest.raises(NonFiniteLoss, match=stop):
        trainer.run(callback=poison)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["step"] == 200
    assert sorted(os.listdir(tmp_path / "agents")) == ["agent-000000100.pt", "agent-000000200.pt"]


def _tree(path):
    return sorted((str(p.relative_to(path)), p.stat().st_mtime_ns) for p in path.rglob("*"))


def test_a_fresh_run_needs_a_prepared_directory_and_the_trainer_writes_nothing_on_construction(tmp_path):
    cfg = tiny_config(steps=150)
    with pytest.raises(ValueError, match="is not prepared for this config: call prepare_run_dir"):
        Trainer(cfg, tmp_path / "new", progress=False)
    assert not (tmp_path / "new").exists()
    run = train(cfg, tmp_path / "run")
    before = _tree(run.out)
    with pytest.raises(ValueError, match=r"already holds a run \(checkpoint.pt, metrics.csv, agents, tb\)"):
        Trainer(cfg, run.out, progress=False)
    Trainer(cfg, run.out, resume=True, progress=False)  # reads the checkpoint, writes nothing
    assert _tree(run.out) == before
    with pytest.raises(ValueError, match=r"is not empty .*--resume \(resume=True\), replace it with --overwrite"):
        prepare_run_dir(run.out, cfg)
    assert _tree(run.out) == before
    (run.out / "notes.txt").write_text("mine")
    prepare_run_dir(run.out, cfg, overwrite=True)
    assert sorted(os.listdir(run.out)) == ["config.json", "notes.txt"]  # the run's files only
    with pytest.raises(ValueError, match="is a file, not a directory"):
        prepare_run_dir(run.out / "notes.txt", cfg)


def test_load_agent_reads_the_agent_file_without_the_checkpoint(tmp_path):
    from tcmdp.deep.train import agent_file, load_agent

    run = train(tiny_config(steps=300, checkpoint_every=100), tmp_path)
    assert agent_file(tmp_path) == tmp_path / "agents" / "agent-000000300.pt"
    (tmp_path / "checkpoint.pt").unlink()  # the replay buffer is not needed to act
    agent, env = load_agent(tmp_path)
    assert all(torch.equal(x, y) for x, y in zip(_params(agent), _params(run)))
    early, _ = load_agent(tmp_path, step=100)
    assert not all(torch.equal(x, y) for x, y in zip(_params(early), _params(run)))
    with pytest.raises(ValueError, match="has no agent file 'agent-000000050.pt'"):
        load_agent(tmp_path, step=50)


def test_reading_metrics_needs_no_torch_and_loading_an_agent_does_not_import_the_trainer():
    code = (
        "import sys\n"
        "from tcmdp.deep.train.metrics import read_metrics\n"
        "assert 'torch' not in sys.modules\n"
        "import tcmdp.deep.evaluation.cli, tcmdp.deep.train\n"
        "from tcmdp.deep.train.checkpoint import load_agent\n"
        "assert 'tcmdp.deep.train.loop' not in sys.modules and 'tcmdp.deep.train.cli' not in sys.modules\n"
        "from tcmdp.deep.train import Trainer\n"
        "assert Trainer.__module__ == 'tcmdp.deep.train.loop'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_train_takes_a_lowercase_method_and_prints_the_next_commands(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--env", "Pendulum-v1", "--method", "tc-rarl", "--variant", "Stacked", "--steps", "30"]
    argv += ["--learning-starts", "20", "--out", str(out), "--no-progress", "--threads", "1"]
    assert cli_main(argv) == 0
    assert json.loads((out / "config.json").read_text())["method"] == "Stacked-TC-RARL"
    printed = capsys.readouterr().out
    assert f"run directory: {out}" in printed
    lines = printed[printed.index("next:") :].splitlines()
    assert lines[1].split("#")[0].split() == ["tcmdp", "evaluate", str(out)]
    assert lines[2].split("#")[0].split() == ["tcmdp", "report", str(out), "--out", str(out / "report")]
    assert lines[3].split() == ["tensorboard", "--logdir", str(out / "tb")]
    assert (out / "tb").is_dir()
