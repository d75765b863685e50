"""Ctrl-C ends a command with one line and exit status 130, never a KeyboardInterrupt traceback, at any moment:
while the subcommand's modules import, while it parses, while it works."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tcmdp import cli


@pytest.mark.parametrize(("name", "hint"), [("train", "tcmdp train --resume RUN_DIR"), ("evaluate", "same command")])
def test_an_interrupt_inside_a_subcommand_is_one_line(monkeypatch, capsys, name, hint):
    def interrupted(*_):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_run", interrupted)
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "whatever"])
    err = capsys.readouterr().err
    assert exc.value.code == 130
    assert err.startswith(f"tcmdp {name}: interrupted; what was written is kept: ") and hint in err
    assert err.count("\n") == 1


@pytest.mark.parametrize("after", [0.8, 1.4, 2.0, 2.6])
def test_ctrl_c_in_the_first_seconds_of_train_is_one_line(tmp_path, after):
    # While the subcommand imports torch and MuJoCo, and as training starts. (The first tenths of a second,
    # before the interpreter has run any of tcmdp, are Python's own start-up.)
    argv = [sys.executable, "-m", "tcmdp", "train", "--env", "Pendulum-v1", "--steps", "30000"]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    proc = subprocess.Popen([*argv, "--out", str(tmp_path / "run"), "--no-progress"], **pipes)
    time.sleep(after)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, out + err  # never run on to the end as if not interrupted
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "interrupted" in out + err


def test_the_command_line_imports_nothing_heavy_before_it_takes_ctrl_c():
    # The entry point's imports are all that runs before main() can catch an interrupt: they must stay milliseconds
    # (numpy alone was tenths of a second, whose Ctrl-C was Python's traceback).
    code = "import sys, tcmdp.cli; print(sorted(m for m in ('numpy', 'torch', 'tcmdp.ball') if m in sys.modules))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout == "[]\n"


@pytest.mark.parametrize("after", [0.25, 0.4])
def test_ctrl_c_while_the_command_line_starts_is_one_line(tmp_path, after):
    # Tenths of a second in: the interpreter has started and tcmdp's entry point is importing or parsing.
    argv = [sys.executable, "-m", "tcmdp", "schedules", "--out", str(tmp_path / "s")]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(after)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, out + err
    assert "Traceback" not in err and err.startswith("tcmdp schedules: interrupted; what was written is kept")


def test_the_package_names_import_on_first_use():
    import tcmdp

    assert tcmdp.Ball(0.1).radius == 0.1 and set(tcmdp.__all__) <= set(dir(tcmdp))
    with pytest.raises(AttributeError, match="module 'tcmdp' has no attribute 'Bal'"):
        tcmdp.Bal  # noqa: B018


SWEEP = """
envs = ["Pendulum-v1"]
methods = ["TD3"]
seeds = [0]
steps = 100000
checkpoint_every = 200
log_every = 100
[td3]
learning_starts = 150
batch_size = 32
hidden = 16
[eval]
protocols = ["static"]
grid_size = 2
episodes = 1
n_envs = 2
"""


@pytest.mark.slow
def test_ctrl_c_to_a_sweeps_process_group_is_one_line_and_ends_its_workers(tmp_path):
    """The terminal's Ctrl-C reaches the driver and the Ray processes it started (one process group); the sweep
    ends with one line and 130, no worker's traceback, and leaves nothing of the group running."""
    pytest.importorskip("ray")
    from tcmdp.io import verify_sealed

    (tmp_path / "s.toml").write_text(SWEEP)
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "tcmdp", "sweep", str(tmp_path / "s.toml"), "--out", str(out), "--workers", "1"]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    proc = subprocess.Popen([*argv, "--no-progress"], start_new_session=True, **pipes)
    checkpoint = out / "runs" / "Pendulum-v1" / "TD3" / "seed-0" / "checkpoint.pt"
    deadline = time.monotonic() + 120
    while not checkpoint.is_file() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)  # Ray's start takes seconds; the training's first checkpoint says its worker runs
    os.killpg(proc.pid, signal.SIGINT)
    out_text, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, out_text + err
    assert "Traceback" not in out_text + err and "KeyboardInterrupt" not in out_text + err
    assert err == "tcmdp sweep: interrupted; what was written is kept: run the same command again to go on from it\n"
    verify_sealed(checkpoint)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # Ray's processes end shortly after the driver
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    else:
        pytest.fail("processes of the sweep's group still run 30 s after it ended")


def test_a_ctrl_c_a_library_swallowed_still_ends_the_command():
    # A library's bare except around an import swallows the KeyboardInterrupt; the command returns normally.
    from tcmdp import cli

    before = signal.getsignal(signal.SIGINT)  # an xdist worker ignores SIGINT; a plain pytest raises it
    with pytest.raises(KeyboardInterrupt), cli._remembered_sigint("schedules", defer=False):
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass
    assert signal.getsignal(signal.SIGINT) == before  # the handler is put back
