"""Atomic writes (mode, failures) and the run-directory lock of ``tcmdp.io``."""

import errno
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tcmdp.io import RunLock, RunLocked, atomic_write, atomic_write_text, git_commit, make_dir

HOLD = """
import sys, time
from tcmdp.io import RunLock
lock = RunLock(sys.argv[1], "tcmdp train").acquire()
print("held", flush=True)
time.sleep(60)
"""


def mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_atomic_writes_respect_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        atomic_write_text(tmp_path / "a.json", "{}")
        open(tmp_path / "plain", "w").close()
    finally:
        os.umask(old)
    assert mode(tmp_path / "a.json") == 0o666 & ~umask == mode(tmp_path / "plain")


def test_a_failed_write_names_the_target_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "checkpoint.pt"
    atomic_write_text(target, "good")

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError, match="No space left on device") as exc:
        atomic_write_text(target, "half")
    assert exc.value.filename == str(target) and exc.value.errno == errno.ENOSPC
    assert target.read_text() == "good"
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]


def test_a_write_that_raises_inside_keeps_the_old_file(tmp_path):
    target = tmp_path / "x"
    atomic_write_text(target, "good")

    def boom(f):
        f.write(b"partial")
        raise RuntimeError("writer failed")

    with pytest.raises(RuntimeError, match="writer failed"):
        atomic_write(target, boom)
    assert target.read_text() == "good" and len(list(tmp_path.iterdir())) == 1


def test_make_dir_names_what_is_in_the_way(tmp_path):
    (tmp_path / "file").write_text("x")
    for path in (tmp_path / "file", tmp_path / "file" / "sub" / "deeper"):
        with pytest.raises(NotADirectoryError, match="is a file, not a directory") as exc:
            make_dir(path)
        assert exc.value.filename == str(tmp_path / "file")
    with pytest.raises(FileNotFoundError, match="cannot create a directory here") as exc:
        make_dir("/proc/no-such-pid/run")
    assert exc.value.filename == "/proc/no-such-pid/run"


def test_run_lock_excludes_a_second_writer_in_the_same_process(tmp_path):
    with RunLock(tmp_path / "run", "tcmdp train") as first:
        assert first.held
        with pytest.raises(RunLocked, match=rf"locked by PID {os.getpid()} \(tcmdp train\)") as exc:
            RunLock(tmp_path / "run", "tcmdp train").acquire()
        assert exc.value.filename == str(tmp_path / "run")
    assert not first.held
    with RunLock(tmp_path / "run"):  # released: free again
        pass


def test_run_lock_names_the_holders_pid_and_dies_with_a_killed_holder(tmp_path):
    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunLocked, match=rf"locked by PID {holder.pid} \(tcmdp train\)"):
            RunLock(run).acquire()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    deadline = time.monotonic() + 10
    while True:  # the kernel drops a dead process's flock: no stale lock, whatever the .lock file says
        try:
            with RunLock(run):
                break
        except RunLocked:
            assert time.monotonic() < deadline, "the lock outlived its killed holder"
            time.sleep(0.05)
    assert (run / ".lock").exists()


def test_git_commit_names_the_checkout_and_says_unknown_outside_one(tmp_path):
    here = git_commit(Path(__file__).parent)
    assert len(here["commit"]) == 40 and int(here["commit"], 16) >= 0 and isinstance(here["dirty"], bool)
    assert git_commit(tmp_path) == {"commit": "unknown", "dirty": None}
