"""tcmdp.deep.train.train_run: one sequence (lock, prepare or resume, train, done.json) for every caller."""

from __future__ import annotations

import json

import pytest
import torch

from tcmdp.cli import main as cli_main
from tcmdp.deep.train import train_run
from tcmdp.deep.train.rundir import is_done
from tcmdp.io import RunLock, RunLocked
from tests.agents_helpers import tiny_config


def stop_at(step: int):
    def callback(trainer, row):
        if trainer.step >= step:
            trainer.stop()

    return callback


def test_auto_trains_resumes_after_a_stop_and_then_does_nothing(tmp_path):
    cfg, out = tiny_config(steps=300), tmp_path / "run"
    first = train_run(cfg, out, progress=False, callback=stop_at(200))
    assert (first.status, first.started_at) == ("interrupted", 0) and first.signal is not None
    assert not (out / "done.json").exists()
    second = train_run(cfg, out, progress=False)
    assert (second.status, second.step) == ("done", 300) and 150 <= second.started_at < 300
    assert is_done(out, cfg)
    stamp = (out / "metrics.csv").stat().st_mtime_ns
    third = train_run(cfg, out, progress=False)
    assert (third.status, third.step, third.started_at) == ("already done", 300, 300)
    assert (out / "metrics.csv").stat().st_mtime_ns == stamp


def test_auto_extends_a_finished_run_and_refuses_one_of_another_config(tmp_path):
    out = tmp_path / "run"
    train_run(tiny_config(steps=300), out, progress=False)
    longer = train_run(tiny_config(steps=450), out, progress=False)
    assert (longer.status, longer.started_at, longer.step) == ("done", 300, 450)
    other = tiny_config(steps=450, seed=3)
    with pytest.raises(ValueError, match=r"holds a run of another config \(\['seed'\]\)"):
        train_run(other, out, progress=False)
    assert json.loads((out / "config.json").read_text())["seed"] == 0  # nothing replaced
    replaced = train_run(other, out, overwrite=True, progress=False)
    assert (replaced.status, replaced.started_at) == ("done", 0) and is_done(out, other)


def test_fresh_refuses_a_used_directory_and_resume_needs_a_checkpoint(tmp_path):
    out = tmp_path / "run"
    train_run(tiny_config(), out, "fresh", progress=False)
    with pytest.raises(ValueError, match="is not empty"):
        train_run(tiny_config(), out, "fresh", progress=False)
    with pytest.raises(ValueError, match="resume directory .*empty has no config.json"):
        train_run(tiny_config(), tmp_path / "empty", "resume", progress=False)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "config.json").write_text(json.dumps(tiny_config().to_json()))
    with pytest.raises(ValueError, match="has no checkpoint.pt"):
        train_run(tiny_config(), tmp_path / "empty", "resume", progress=False)
    with pytest.raises(ValueError, match=r"mode must be one of \['fresh', 'resume', 'auto'\], got 'again'"):
        train_run(tiny_config(), out, "again")


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    out = tmp_path / "run"
    with RunLock(out, "a test holding the run"), pytest.raises(RunLocked, match="a test holding the run"):
        train_run(tiny_config(), out, progress=False)


def test_tcmdp_train_marks_its_run_done(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "--env", "Pendulum-v1", "--steps", "300", "--learning-starts", "100", "--batch-size", "32"]
    assert cli_main([*argv, "--hidden", "32", "--log-every", "100", "--out", str(out), "--no-progress"]) == 0
    saved = json.loads((out / "config.json").read_text())
    assert json.loads((out / "done.json").read_text())["steps"] == saved["steps"] == 300
    assert torch.load(out / "checkpoint.pt", weights_only=True)["step"] == 300
