"""The lock follows no links and writes no other file; temporary files a killed writer left are removed by the next
holder of the directory's lock, and only those."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tcmdp.cli import main
from tcmdp.deep.train.metrics import append_row
from tcmdp.io import RunLock, RunLocked, atomic_write_text, remove_stale_temporaries
from tests.reliability.tiny_runs import tiny_config, trained

VICTIM = "precious data\n"


def _symlink(run: Path, victim: Path) -> None:
    (run / ".lock").symlink_to(victim)


def _dangling(run: Path, victim: Path) -> None:
    (run / ".lock").symlink_to(victim.parent / "not-yet")


def _hard_link(run: Path, victim: Path) -> None:
    os.link(victim, run / ".lock")


def _directory(run: Path, victim: Path) -> None:
    (run / ".lock").mkdir()


def _fifo(run: Path, victim: Path) -> None:
    os.mkfifo(run / ".lock")


PLANTED = {
    "symbolic link to a file": (_symlink, "is a symbolic link"),
    "dangling symbolic link": (_dangling, "is a symbolic link"),
    "hard link to a file": (_hard_link, "is a file with 2 hard links"),
    "directory": (_directory, "is a directory"),
    "named pipe": (_fifo, "is not a regular file"),
}


@pytest.mark.parametrize("planted", list(PLANTED))
def test_a_lock_that_is_not_a_plain_file_is_refused_and_nothing_else_is_written(tmp_path, planted):
    run, victim = tmp_path / "run", tmp_path / "victim.txt"
    run.mkdir()
    victim.write_text(VICTIM)
    make, reason = PLANTED[planted]
    make(run, victim)
    with pytest.raises(OSError, match=f"{reason}; it is not a lock tcmdp made; remove it") as exc:
        RunLock(run, "test").acquire()
    assert exc.value.filename == str(run / ".lock")
    assert victim.read_text() == VICTIM and not (tmp_path / "not-yet").exists()


def test_train_resume_through_a_planted_lock_link_is_one_line_and_truncates_nothing(tmp_path, capsys):
    run, victim = tmp_path / "run", tmp_path / "victim.txt"
    run.mkdir()
    (run / "config.json").write_text('{"env": "Pendulum-v1", "method": "TD3", "steps": 300, "seed": 0}')
    victim.write_text(VICTIM)
    _symlink(run, victim)
    with pytest.raises(SystemExit) as exc:
        main(["train", "--resume", str(run), "--no-progress"])
    assert exc.value.code == 1
    assert capsys.readouterr().err == (
        f"tcmdp train: error: {run / '.lock'}: is a symbolic link; it is not a lock tcmdp made; remove it\n"
    )
    assert victim.read_text() == VICTIM


def test_a_metrics_file_that_is_a_link_is_not_appended_through(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text(VICTIM)
    (tmp_path / "metrics.csv").symlink_to(victim)
    with pytest.raises(OSError):
        append_row(tmp_path / "metrics.csv", {"step": 1})
    assert victim.read_text() == VICTIM


def _leftovers(run: Path) -> dict[str, Path]:
    """Temporary files as a writer killed between fsync and rename leaves them, and files that only look alike."""
    (run / "agents").mkdir(parents=True)
    (run / "eval").mkdir()
    made = {
        "checkpoint": run / ".checkpoint.pt.k3x_9abc.tmp",
        "config": run / ".config.json.0a1b2c3d.tmp",
        "agent file": run / "agents" / ".agent-000000100.pt.zzzzzzzz.tmp",
        "evaluation's (its own lock)": run / "eval" / ".static.json.abcdefgh.tmp",
        "user's notes.tmp": run / "notes.tmp",
        "user's hidden .tmp": run / ".draft.tmp",
    }
    for path in made.values():
        path.write_bytes(b"x" * 4096)
    return made


def test_the_next_lock_holder_removes_stale_temporaries_of_its_directory_only(tmp_path):
    run = tmp_path / "run"
    made = _leftovers(run)
    with RunLock(run, "test", scratch=("agents",)):
        pass
    gone = {name for name, path in made.items() if not path.exists()}
    assert gone == {"checkpoint", "config", "agent file"}
    with RunLock(run / "eval", "test"):
        pass
    assert not made["evaluation's (its own lock)"].exists()
    assert made["user's notes.tmp"].exists() and made["user's hidden .tmp"].exists()


def test_a_held_directory_keeps_its_temporaries(tmp_path):
    run = tmp_path / "run"
    made = _leftovers(run)
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import time; from tcmdp.io import RunLock; RunLock({str(run)!r}).acquire(); "
            "print('held', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline() == "held\n"
        # The holder has cleaned at its start; what a live writer makes after that stays while it holds the lock.
        live = run / ".metrics.csv.livewrit.tmp"
        live.write_text("being written")
        with pytest.raises(RunLocked):
            RunLock(run, "second").acquire()
        assert live.exists() and made["agent file"].exists()
    finally:
        holder.kill()
        holder.wait()


def test_atomic_writes_leave_nothing_a_cleaner_would_miss(tmp_path):
    atomic_write_text(tmp_path / "a.json", "{}")
    assert remove_stale_temporaries(tmp_path) == [] and sorted(os.listdir(tmp_path)) == ["a.json"]
    assert remove_stale_temporaries(tmp_path / "missing") == []


def test_a_lock_spares_the_temporaries_of_files_others_write_without_it(tmp_path):
    shard, stale = tmp_path / ".static.chunk-20.json.abcd1234.tmp", tmp_path / ".fixed.json.abcd1234.tmp"
    shard.write_text("a shard being written")
    stale.write_text("left by a killed write")
    with RunLock(tmp_path, "tcmdp evaluate", spare=("static.chunk-*.json",)):
        assert shard.exists() and not stale.exists()
    assert remove_stale_temporaries(tmp_path) == [shard]  # without spare, every temporary is stale


def test_train_resume_removes_what_a_killed_write_left(tmp_path):
    run = tmp_path / "run"
    trained(run, tiny_config(steps=200, checkpoint_every=100))
    stale = [run / ".checkpoint.pt.abcdefgh.tmp", run / "agents" / ".agent-000000300.pt.abcdefgh.tmp"]
    for path in stale:
        path.write_bytes(os.urandom(1000))
    time.sleep(0.01)
    assert main(["train", "--resume", str(run), "--steps", "300", "--no-progress"]) == 0
    assert not any(path.exists() for path in stale)
