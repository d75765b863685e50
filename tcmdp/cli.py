"""The ``tcmdp`` command line.

Subcommands are imported only when invoked, so ``tcmdp --help`` (and ``import tcmdp``) never
pull in torch, jax or MuJoCo. Each subcommand module defines ``add_arguments(parser)`` and
``main(args) -> int``.

Errors are one line: a subcommand whose optional extra is not installed names the extra and exits 1; bad input
(``ValueError``) exits 2 like argparse's usage errors; a file-system failure (``OSError``: a path through a file,
a read-only or full file system, a run directory locked by another process) exits 1 as
``tcmdp: error: PATH: REASON``.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import shlex
import signal
import sys
import threading
from collections.abc import Iterator, Sequence

from tcmdp import __version__
from tcmdp.extras import MissingExtraError

# name -> (module, one-line help). The module is imported only when its subcommand runs.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "schedules": ("tcmdp.schedules_cli", "sample the parameter schedules and write their psi trajectories (CSV, PNG)"),
    "theory": ("tcmdp.theory.cli", "exact robust values on finite parametric MDPs ('tcmdp theory solve')"),
    "train": (
        "tcmdp.deep.train.cli",
        "train a TD3-family method (TD3, DR, M2TD3, RARL, TC-RARL, TC-M2TD3, ...) into a run dir",
    ),
    "evaluate": (
        "tcmdp.deep.evaluation.cli",
        "run the evaluation protocols (static grid, fixed adversaries, TC worst case)",
    ),
    "report": (
        "tcmdp.deep.report.cli",
        "the paper's tables (Markdown, LaTeX) and figures from evaluated run directories",
    ),
    "sweep": ("tcmdp.deep.sweep.cli", "train, evaluate and report a grid of runs on Ray (this machine or a cluster)"),
}


def _top_parser() -> argparse.ArgumentParser:
    lines = "\n".join(f"  {name:<12} {help_}" for name, (_, help_) in SUBCOMMANDS.items())
    parser = argparse.ArgumentParser(
        prog="tcmdp",
        description="Time-constrained robust MDPs: exact theory and deep TC agents.",
        epilog=f"subcommands:\n{lines}\n\nRun 'tcmdp SUBCOMMAND --help' for a subcommand's options.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"tcmdp {__version__}")
    parser.add_argument(
        "subcommand", choices=sorted(SUBCOMMANDS), metavar="SUBCOMMAND", help="one of: " + ", ".join(SUBCOMMANDS)
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    name = argv[0] if argv and not argv[0].startswith("-") else ""
    # From the first line: importing this module takes milliseconds (``import tcmdp`` imports nothing more), so
    # a Ctrl-C from here on is one line, however early.
    _SAID.clear()
    try:
        top = _top_parser()
        if not name:
            top.parse_args(argv or ["--help"])
            return 0
        top.parse_args(argv[:1])
        return _run(top, name, argv)
    except KeyboardInterrupt:
        _say_interrupted(name)
        raise SystemExit(130) from None


_SAID = threading.Event()  # the interrupt's line is written once, by whichever path gets there first
GRACE_S = 20.0  # after a Ctrl-C, how long the command may take to end before it is ended


def _say_interrupted(name: str) -> None:
    # Every file tcmdp writes is written atomically, so an interrupt loses at most the work in flight.
    if not _SAID.is_set():
        _SAID.set()
        command = f"tcmdp {name}" if name else "tcmdp"
        sys.stderr.write(f"{command}: interrupted; what was written is kept: {RESUME.get(name, RESUME[''])}\n")
        sys.stderr.flush()


# How to go on after an interrupt, by subcommand.
RESUME = {
    "train": "go on with 'tcmdp train --resume RUN_DIR'",
    "": "run the same command again to go on from it",
}


def _run(top: argparse.ArgumentParser, name: str, argv: list[str]) -> int:
    """The subcommand ``name`` on ``argv``: its module imported, its options parsed, its errors one line (a missing
    extra through ``top``, the ``tcmdp`` parser)."""
    try:
        with _remembered_sigint(name, defer=True):
            module = importlib.import_module(SUBCOMMANDS[name][0])
    except MissingExtraError as exc:
        top.exit(1, f"tcmdp {name}: error: {exc}\n")
    parser = argparse.ArgumentParser(prog=f"tcmdp {name}", description=SUBCOMMANDS[name][1])
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    args.command_line = shlex.join(["tcmdp", *argv])  # what a run's records say produced them
    try:
        with _remembered_sigint(name, defer=False):
            return int(module.main(args) or 0)
    except ValueError as exc:
        parser.exit(2, f"tcmdp {name}: error: {exc}\n")
    except OSError as exc:
        parser.exit(1, f"tcmdp {name}: error: {describe_os_error(exc)}\n")


@contextlib.contextmanager
def _remembered_sigint(name: str, defer: bool) -> Iterator[None]:
    """A Ctrl-C inside the block ends the command with one line and status 130, even where a library swallows the
    KeyboardInterrupt (some import optional modules under a bare ``except``; the command then ran on as if never
    interrupted): the SIGINT is remembered and raised again when the block ends.

    With ``defer`` (the subcommand's import) it is only remembered, raised at the block's end. Without (the
    subcommand itself) it is raised at once, and a block still running :data:`GRACE_S` seconds later (a loop that
    caught it) is ended then. Handlers the subcommand sets itself (the trainer's, which checkpoints first) take
    precedence while they are set. Outside the main thread, where no handler can be set, the block runs as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    timers: list[threading.Timer] = []

    def end_now() -> None:
        _say_interrupted(name)
        os._exit(130)

    def on_sigint(signum: int, frame: object) -> None:
        caught.append(signum)
        if defer:
            return
        if not timers:
            timers.append(threading.Timer(GRACE_S, end_now))
            timers[0].daemon = True
            timers[0].start()
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        for timer in timers:  # the command ended by itself: the usual way out says the line
            timer.cancel()
    if caught:
        raise KeyboardInterrupt


def describe_os_error(exc: OSError) -> str:
    """``PATH: REASON`` of a file-system error, on one line (a rename names its target; a full disk says so)."""
    from tcmdp.io import no_room

    path = exc.filename2 if exc.filename2 is not None else exc.filename
    reason = no_room(exc) or exc.strerror or str(exc)
    return f"{os.fsdecode(path)}: {reason}" if path is not None else reason


if __name__ == "__main__":
    raise SystemExit(main())
