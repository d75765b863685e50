"""Nothing lost, nothing mixed: a run directory's files go only with ``--overwrite``, and a run never resumes a
checkpoint of another run (a leftover ``checkpoint.pt`` or ``checkpoint.prev.pt`` of the directory's earlier run)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from tcmdp.cli import main
from tcmdp.deep.sweep import tasks
from tcmdp.deep.train import Trainer, prepare_run_dir
from tcmdp.deep.train.checkpoint import read_checkpoint
from tcmdp.deep.train.rundir import DONE, mark_done, restart_unfinished, run_id
from tests.reliability.tiny_runs import tiny_config, trained

TRAIN = ["train", "--env", "Pendulum-v1", "--steps", "300", "--learning-starts", "100", "--batch-size", "8"]
TRAIN += ["--hidden", "16", "--checkpoint-every", "150", "--log-every", "100", "--no-progress"]


def tree(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished run (checkpoints at 150 and 300) with an evaluation result and done.json."""
    cfg = tiny_config(steps=300, checkpoint_every=150)
    out = tmp_path_factory.mktemp("consent") / "run"
    trained(out, cfg)
    (out / "eval").mkdir()
    (out / "eval" / "static.json").write_text('{"mine": 1}')
    mark_done(out, cfg)
    return out


def copy(run: Path, tmp_path: Path, name: str = "run") -> Path:
    return shutil.copytree(run, tmp_path / name)


# Every kind of thing a directory can hold before 'tcmdp train --out' sees it.
HOLDINGS = {
    "an evaluation result": lambda d: (d / "eval").mkdir() or (d / "eval" / "r.json").write_text("r"),
    "agent files": lambda d: (d / "agents").mkdir() or (d / "agents" / "agent-000000100.pt").write_text("a"),
    "TensorBoard events": lambda d: (d / "tb").mkdir() or (d / "tb" / "events").write_text("e"),
    "metrics.csv": lambda d: (d / "metrics.csv").write_text("step\n100\n"),
    "metrics.jsonl": lambda d: (d / "metrics.jsonl").write_text('{"step": 100}\n'),
    "a config.json": lambda d: (d / "config.json").write_text('{"env": "Hopper-v5"}'),
    "a file of the user's": lambda d: (d / "notes.txt").write_text("mine"),
    "an empty folder": lambda d: (d / "plots").mkdir(),
}


@pytest.mark.parametrize("holding", list(HOLDINGS))
def test_train_out_refuses_a_directory_that_holds_anything_and_touches_nothing(tmp_path, capsys, holding):
    out = tmp_path / "d"
    out.mkdir()
    HOLDINGS[holding](out)
    before = tree(out)
    with pytest.raises(SystemExit) as exc:
        main([*TRAIN, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"run directory {str(out)!r} is not empty" in err and "--resume" in err and "--overwrite" in err
    assert tree(out) == {**before, ".lock": b""}


def test_a_finished_run_whose_checkpoints_were_removed_is_refused_too(finished, tmp_path, capsys):
    out = copy(finished, tmp_path)
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        (out / name).unlink()
    before = tree(out)
    with pytest.raises(SystemExit):
        main([*TRAIN, "--out", str(out)])
    assert "is not empty" in capsys.readouterr().err
    assert tree(out) == {**before, ".lock": b""}


def test_overwrite_replaces_the_run_and_keeps_the_users_files(finished, tmp_path):
    out = copy(finished, tmp_path)
    (out / "notes.txt").write_text("mine")
    old = run_id(out)
    assert main([*TRAIN, "--out", str(out), "--steps", "120", "--checkpoint-every", "1000", "--overwrite"]) == 0
    assert (out / "notes.txt").read_text() == "mine"
    # The old run's results went with it; the done.json there now is the new run's (trained to 120 steps).
    assert not (out / "eval").exists() and json.loads((out / DONE).read_text())["steps"] == 120
    assert not (out / "checkpoint.prev.pt").exists()  # the old run's previous checkpoint went with it
    assert sorted(p.name for p in (out / "agents").iterdir()) == ["agent-000000120.pt"]
    assert run_id(out) != old and torch.load(out / "checkpoint.pt", weights_only=True)["run_id"] == run_id(out)


def test_overwrite_and_resume_together_are_refused(finished, tmp_path, capsys):
    out = copy(finished, tmp_path)
    before = tree(out)
    with pytest.raises(SystemExit):
        main(["train", "--resume", str(out), "--overwrite"])
    assert "--overwrite replaces a run and --resume continues it" in capsys.readouterr().err
    assert tree(out) == before


def _new_run_beside_an_old_one(finished: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A directory prepared afresh after ``finished``'s run, trained to its first checkpoint; and the old run."""
    old = copy(finished, tmp_path, "old")
    new = copy(finished, tmp_path, "new")
    cfg = tiny_config(steps=300, checkpoint_every=150)
    trainer = Trainer(cfg, prepare_run_dir(new, cfg, overwrite=True), progress=False)
    trainer.run(until=150)
    trainer.writer.close()
    return new, old


def test_a_checkpoint_of_another_run_is_never_resumed(finished, tmp_path):
    new, old = _new_run_beside_an_old_one(finished, tmp_path)
    assert run_id(new) != run_id(old)
    # An old run's previous checkpoint left behind, and a corrupt latest one: the old run must not continue here.
    shutil.copy(old / "checkpoint.prev.pt", new / "checkpoint.prev.pt")
    (new / "checkpoint.pt").write_bytes(b"")
    with pytest.raises(ValueError, match=r"checkpoint.prev.pt: a checkpoint of another run \(run_id "):
        read_checkpoint(new, "cpu", run_id(new))
    # The old run's latest checkpoint copied in: refused as well (no previous one of this run to fall back to).
    (new / "checkpoint.prev.pt").unlink()
    shutil.copy(old / "checkpoint.pt", new / "checkpoint.pt")
    with pytest.raises(ValueError, match=r"checkpoint.pt: a checkpoint of another run"):
        Trainer(tiny_config(steps=300, checkpoint_every=150), new, resume=True, progress=False)


def test_a_foreign_latest_checkpoint_falls_back_to_this_runs_previous_one(finished, tmp_path, capsys):
    new, old = _new_run_beside_an_old_one(finished, tmp_path)
    shutil.copy(new / "checkpoint.pt", new / "checkpoint.prev.pt")
    shutil.copy(old / "checkpoint.pt", new / "checkpoint.pt")
    state, latest = read_checkpoint(new, "cpu", run_id(new))
    assert not latest and state["step"] == 150 and state["run_id"] == run_id(new)
    assert "a checkpoint of another run" in capsys.readouterr().err


def test_a_resume_keeps_the_run_id_and_every_checkpoint_records_it(finished, tmp_path):
    out = copy(finished, tmp_path)
    first = run_id(out)
    assert main(["train", "--resume", str(out), "--steps", "450", "--no-progress"]) == 0
    assert run_id(out) == first
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        assert torch.load(out / name, weights_only=True)["run_id"] == first
    assert json.loads((out / "eval" / "static.json").read_text()) == {"mine": 1}  # the results stay


def _sweep_train(out: Path, steps: int) -> dict:
    cfg = tiny_config(steps=steps, checkpoint_every=150)
    return tasks.train(str(out), "train:run", "run", json.loads(json.dumps(cfg.to_json())))


@pytest.fixture
def swept(finished, tmp_path) -> Path:
    """A sweep output whose run ``run`` is ``finished``."""
    (tmp_path / "sweep" / "runs").mkdir(parents=True)
    copy(finished, tmp_path / "sweep" / "runs")
    return tmp_path / "sweep"


def test_the_sweep_keeps_a_finished_run_and_extends_it_by_resuming(swept):
    run = swept / "runs" / "run"
    assert _sweep_train(swept, 300) == {"steps": 0}
    assert _sweep_train(swept, 450) == {"steps": 150}
    assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 450
    assert (run / "eval" / "static.json").is_file() and (run / "agents" / "agent-000000300.pt").is_file()


def test_the_sweep_keeps_a_finished_run_without_checkpoints_and_refuses_to_retrain_it(swept):
    run = swept / "runs" / "run"
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        (run / name).unlink()
    assert _sweep_train(swept, 300) == {"steps": 0}  # done.json records this config: nothing to do
    before = tree(run)
    with pytest.raises(ValueError, match=r"holds results \(done.json, agents, eval\) but no checkpoint.pt"):
        _sweep_train(swept, 450)
    assert tree(run) == before


@pytest.mark.parametrize("result", ["checkpoint.prev.pt", "done.json", "agents", "eval"])
def test_a_restart_from_step_zero_refuses_every_kind_of_result(tmp_path, result):
    cfg = tiny_config()
    out = prepare_run_dir(tmp_path / "run", cfg)
    (out / "metrics.csv").write_text("step\n100\n")
    if "." in result:
        (out / result).write_text("x")
    else:
        (out / result).mkdir()
        (out / result / "kept.json").write_text("x")
    with pytest.raises(ValueError, match=rf"holds results \({result}\)"):
        restart_unfinished(out, cfg)
    assert (out / result).exists() and (out / "metrics.csv").exists()


def test_a_run_whose_first_checkpoint_failed_on_a_full_disk_restarts(tmp_path):
    # ENOSPC during the first checkpoint leaves agents/ empty but for a temporary: nothing a restart destroys,
    # so the run moved to a roomy disk trains again instead of being refused forever.
    cfg = tiny_config()
    out = prepare_run_dir(tmp_path / "run", cfg)
    (out / "metrics.csv").write_text("step\n100\n")
    (out / "agents").mkdir()
    (out / "agents" / ".agent-000000150.pt.ab12cd34.tmp").write_bytes(b"\0" * 10)
    (out / "eval").mkdir()
    restart_unfinished(out, cfg)
    assert sorted(p.name for p in out.iterdir()) == ["config.json"]


def test_a_run_killed_before_its_first_checkpoint_restarts(tmp_path):
    cfg = tiny_config()
    out = prepare_run_dir(tmp_path / "run", cfg)
    (out / "metrics.csv").write_text("step\n100\n")
    (out / "tb").mkdir()
    old = run_id(out)
    restart_unfinished(out, cfg)
    assert sorted(p.name for p in out.iterdir()) == ["config.json"] and run_id(out) != old
