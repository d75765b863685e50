"""``tcmdp sweep SPEC --out DIR``: train, evaluate and report a grid of runs on Ray, here or on a cluster.

SPEC is a preset (``demo``, ``pendulum``, ``paper``) or a TOML file (format in :mod:`tcmdp.deep.sweep.spec`).
Without ``--address`` a local Ray instance starts with ``--workers`` CPUs (the dashboard off); with it the
sweep joins that cluster, whose every worker must see ``--out``. Restarting a sweep redoes nothing that
finished; ``--report-only`` rebuilds the report from whatever has; ``--estimate`` prints what the sweep will
cost (:mod:`tcmdp.deep.sweep.estimate`) and starts nothing.

One sweep at a time writes a ``--out``: the driver holds an OS lock on ``DIR/.lock`` (:class:`~tcmdp.io.RunLock`,
dropped by the kernel however the driver dies), and a second sweep on the same ``--out`` stops at once naming
the holder. ``--report-only`` reads what the running sweep has finished and takes no lock.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tcmdp.deep.sweep.engine import STATE_FILE, Options, Sweep, check_out_writable, start_ray
from tcmdp.deep.sweep.presets import PRESETS, load_spec
from tcmdp.io import RunLock, RunLocked
from tcmdp.options import add_options, given_options, path_arg


@dataclass(frozen=True)
class SweepCommand:
    """The options of ``tcmdp sweep`` beside :class:`~tcmdp.deep.sweep.engine.Options`."""

    report_only: bool = False
    """Only rebuild the report from finished runs."""
    dashboard: bool = False
    """Start Ray's dashboard on the local instance."""
    estimate: bool = False
    """Print the sweep's worker-hours and wall time on --workers workers, per method and in total, from measured
    per-method rates, and exit (nothing starts; --out is not needed)."""
    rates: Path | None = None
    """The rates record --estimate reads (default: the one shipped with tcmdp; write one with
    benchmarks/bench_sweep.py --rates)."""
    seeds: str | None = None
    """Only these seeds of every grid, e.g. 0-2 or 0,4-6: one wave of a study, which the whole spec later
    extends without redoing it."""
    grids: str | None = None
    """Only these grids of the spec, comma-separated names."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``tcmdp sweep`` options: the spec and ``--out``, then one per field of ``Options`` and
    ``SweepCommand`` (:mod:`tcmdp.options`)."""
    parser.add_argument("spec", help=f"a preset ({', '.join(PRESETS)}) or a TOML spec file")
    parser.add_argument(
        "--out", type=path_arg, help="sweep directory (shared by every worker); required unless --estimate"
    )
    add_options(parser, Options)
    add_options(parser, SweepCommand)


def main(args: argparse.Namespace) -> int:
    from tcmdp.deep.sweep.grid_reports import write_reports

    options = Options(**given_options(Options, args))
    command = SweepCommand(**given_options(SweepCommand, args))
    spec = load_spec(args.spec)
    spec = spec.restricted(command.seeds, command.grids)
    if command.estimate:
        from tcmdp.deep.sweep.estimate import estimate, format_estimate, load_rates

        workers = options.workers or len(os.sched_getaffinity(0))
        print(format_estimate(estimate(spec, load_rates(command.rates), workers)))
        return 0
    if args.out is None:
        raise ValueError("--out DIR is required unless --estimate")
    check_out_writable(args.out)
    if command.report_only:
        return _report(Sweep(spec, args.out, options), write_reports)
    with _sweep_lock(args.out, spec.name):
        return _run(spec, args.out, options, command, write_reports, getattr(args, "command_line", None))


def _sweep_lock(out: Path, name: str) -> RunLock:
    """The lock of one sweep per ``out``, taken; :class:`~tcmdp.io.RunLocked` naming the lock file and its
    holder if another sweep has it."""
    lock = RunLock(out, f"tcmdp sweep {name}")
    try:
        return lock.acquire()
    except RunLocked as exc:
        raise RunLocked(exc.errno, f"{exc.strerror} (one sweep per --out)", str(out / RunLock.FILE)) from None


def _run(spec, out: Path, options: Options, command: SweepCommand, write_reports, command_line=None) -> int:
    """Run every task not yet done, then the reports; the exit code. ``command_line`` is recorded in
    ``sweep.json`` with the commit and the wall time of this invocation."""
    from tcmdp.deep.sweep.grid_reports import report_dirs

    sweep = Sweep(spec, out, options)
    for why in sweep.replaced.values():
        print(f"tcmdp sweep: warning: {why}: evaluating it again", file=sys.stderr)
    todo = [t for t in sweep.tasks if t.state != "done"]
    if not todo:
        # Every grid's report, not the first's alone: a wave cut to other grids writes report-GRID/ only.
        if all((d / "summary.json").is_file() for d in report_dirs(sweep)):
            print(f"tcmdp sweep: nothing to do, all {len(sweep.tasks)} tasks of {spec.name!r} finished ({out})")
            return 0
        # Reports only: no Ray, and no invocation (the study's wall time counts the ones that ran tasks).
        print(f"tcmdp sweep: all {len(sweep.tasks)} tasks of {spec.name!r} finished; writing the missing reports")
        return _report(sweep, write_reports)
    before = len(sweep.tasks) - len(todo)
    print(f"tcmdp sweep {spec.name!r}: {len(todo)} tasks to run ({before} finished before) -> {out}")
    t0 = time.perf_counter()
    with sweep.invocation(command_line):
        started = start_ray(options, command.dashboard)
        try:
            sweep.run()
        finally:
            if started:
                import ray

                ray.shutdown()
    print(f"tasks done in {time.perf_counter() - t0:.0f} s; state in {out / STATE_FILE}")
    status = _report(sweep, write_reports)
    failed = [t for t in sweep.tasks if t.state in ("failed", "blocked")]
    for task in failed:
        print(f"  {task.state}: {task.id}: {task.error}")
    if failed:
        print(f"tcmdp sweep: {len(failed)} of {len(sweep.tasks)} tasks did not finish; rerun the same command to retry")
    if sweep.halted is not None:
        print(f"tcmdp sweep: error: {sweep.halted}", file=sys.stderr)
    return 1 if failed or sweep.halted is not None else status


def _report(sweep: Sweep, write_reports) -> int:
    written = write_reports(sweep)
    for path, warnings in written.items():
        print(f"report: {path / 'tables.md'}")
        for warning in warnings:
            print(f"tcmdp sweep: warning: {path.name}: {warning}", file=sys.stderr)
    if not written:
        print("report: no evaluated run yet")
    return 0
