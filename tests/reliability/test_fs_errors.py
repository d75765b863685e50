"""File-system failures give one line, ``tcmdp CMD: error: PATH: REASON``, exit 1, for every subcommand."""

import errno
import os
import resource
import socket
import subprocess
import sys
import tempfile

import pytest

from tcmdp.cli import main

SCHEDULES = ["schedules", "--schedules", "linear", "--horizon", "200"]
FULL = (
    "the disk is full or the file reached the largest size allowed (File too large); free space there, then run the"
    " same command again"
)
THEORY = ["theory", "solve", "--model", "river_swim", "--n-psi", "3", "--radii", "0.1"]


def one_line_error(capsys, argv, code=1):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == code, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "results"
    path.write_text("not a directory")
    return path


@pytest.mark.parametrize("argv", [SCHEDULES, THEORY], ids=["schedules", "theory"])
def test_output_path_that_is_a_file(capsys, a_file, argv):
    err = one_line_error(capsys, [*argv, "--out", str(a_file)])
    assert err == f"tcmdp {argv[0]}: error: {a_file}: is a file, not a directory"
    err = one_line_error(capsys, [*argv, "--out", str(a_file / "sub")])
    assert err == f"tcmdp {argv[0]}: error: {a_file}: is a file, not a directory"


@pytest.mark.parametrize(
    ("out", "reason"),
    [
        ("/proc/nope/runs", "/proc/nope/runs: cannot create a directory here (No such file or directory)"),
        ("/proc/version/runs", "/proc/version: is a file, not a directory"),
    ],
)
def test_proc_paths(capsys, out, reason):
    assert one_line_error(capsys, [*SCHEDULES, "--out", out]) == f"tcmdp schedules: error: {reason}"


def test_read_only_directory(capsys, tmp_path, monkeypatch):
    # The suite may run as root, which no chmod stops: the read-only file system is simulated where the
    # write starts, with the error the kernel gives.
    def read_only(dir, prefix, suffix):
        raise OSError(errno.EROFS, "Read-only file system", os.path.join(dir, prefix + "x" + suffix))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    err = one_line_error(capsys, [*SCHEDULES, "--out", str(tmp_path)])
    assert err == f"tcmdp schedules: error: {tmp_path / 'schedules.csv'}: Read-only file system"


def test_full_disk_is_one_line_and_leaves_nothing_behind(tmp_path):
    """A real write failure from the kernel: the file-size limit makes every write past 1000 bytes fail (EFBIG),
    exactly where a full disk fails (ENOSPC)."""
    limit = f"""
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (1000, {resource.getrlimit(resource.RLIMIT_FSIZE)[1]}))
from tcmdp.cli import main
sys.exit(main(sys.argv[1:]))
"""
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", limit, *SCHEDULES, "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr == f"tcmdp schedules: error: {out / 'schedules.csv'}: {FULL}\n"
    assert list(out.iterdir()) == []  # neither a truncated schedules.csv nor a temporary file


def test_train_output_path_that_is_a_file(capsys, a_file):
    argv = ["train", "--env", "Pendulum-v1", "--steps", "10", "--learning-starts", "5", "--no-progress"]
    err = one_line_error(capsys, [*argv, "--out", str(a_file)])
    assert err.startswith(f"tcmdp train: error: {a_file}: ")


@pytest.fixture(scope="module")
def evaluated_run(tmp_path_factory):
    """A tiny trained run with a static evaluation (what ``tcmdp report`` reads)."""
    run = tmp_path_factory.mktemp("fs") / "run"
    train = ["train", "--env", "Pendulum-v1", "--steps", "40", "--learning-starts", "20", "--batch-size", "8"]
    assert main([*train, "--checkpoint-every", "20", "--log-every", "20", "--no-progress", "--out", str(run)]) == 0
    assert main(["evaluate", str(run), "--protocol", "static", "--grid-size", "2", "--episodes", "1"]) == 0
    return run


def test_evaluate_output_path_that_is_a_file(capsys, evaluated_run, tmp_path):
    import shutil

    run = shutil.copytree(evaluated_run, tmp_path / "run")
    shutil.rmtree(run / "eval")
    (run / "eval").write_text("a file where eval/ should be")
    err = one_line_error(capsys, ["evaluate", str(run), "--protocol", "static", "--grid-size", "2", "--episodes", "1"])
    assert err == f"tcmdp evaluate: error: {run / 'eval'}: is a file, not a directory"


def test_report_output_path_that_is_a_file(capsys, evaluated_run, a_file):
    err = one_line_error(capsys, ["report", str(evaluated_run), "--bootstrap", "20", "--out", str(a_file)])
    assert err == f"tcmdp report: error: {a_file}: is a file, not a directory"


def _at_size_limit(limit: int, argv: list[str]) -> subprocess.CompletedProcess:
    """``tcmdp ARGV`` in a subprocess where no file may grow past ``limit`` bytes (0: a disk with no room left)."""
    code = f"""
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {resource.getrlimit(resource.RLIMIT_FSIZE)[1]}))
from tcmdp.cli import main
sys.exit(main(sys.argv[1:]))
"""
    return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    sys.path.insert(0, os.path.dirname(__file__))
    from tiny_runs import tiny_config, trained

    out = tmp_path_factory.mktemp("full") / "run"
    trained(out, tiny_config(), until=150)
    return out


def test_a_disk_with_no_room_at_all_names_the_file_and_says_it_is_full(run):
    before = sorted((p.name, p.stat().st_size) for p in run.iterdir() if p.name != ".lock")
    proc = _at_size_limit(0, ["train", "--resume", str(run), "--no-progress"])
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr == f"tcmdp train: error: {run / '.lock'}: {FULL}\n"
    assert sorted((p.name, p.stat().st_size) for p in run.iterdir() if p.name != ".lock") == before


def test_a_lock_that_cannot_record_its_holder_names_its_file(tmp_path, monkeypatch):
    """The lock's record of its holder is the first write of every command (evaluate's included): on a full disk
    it named no file."""
    from tcmdp.io import RunLock

    def full(fd, data, offset):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "pwrite", full)
    with pytest.raises(OSError) as exc:
        RunLock(tmp_path / "eval", "tcmdp evaluate").acquire()
    assert exc.value.filename == str(tmp_path / "eval" / ".lock") and exc.value.errno == errno.ENOSPC


def test_a_disk_full_without_a_file_name_still_says_it_is_full():
    from tcmdp.cli import describe_os_error

    assert describe_os_error(OSError(errno.ENOSPC, "No space left on device")) == (
        "the disk is full (No space left on device); free space there, then run the same command again"
    )


def test_a_sweep_task_on_a_full_disk_says_so_not_that_out_is_unshared(tmp_path, monkeypatch):
    """Once the disk fills during a sweep, every task fails to write its record: the hint that --out is not shared
    would send the user after the wrong problem."""
    from tcmdp.deep.sweep import tasks

    def full(path, obj):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(tasks, "atomic_write_json", full)
    with pytest.raises(OSError) as exc:
        tasks.begin(tmp_path, "static:Pendulum-v1/TD3/seed-0")
    message = str(exc.value)
    assert "every worker sees" not in message and "shared" not in message
    assert f"worker on host {socket.gethostname()}: the disk is full (No space left on device)" in message
    assert exc.value.filename == str(tasks.record_path(tmp_path, "static:Pendulum-v1/TD3/seed-0"))
