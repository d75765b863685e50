"""``tcmdp sweep SPEC --out DIR``: train, evaluate and report a grid of runs on Ray, here or on a cluster.

SPEC is a preset (``demo``, ``pendulum``, ``paper``) or a TOML file (format in :mod:`tcmdp.deep.sweep.spec`).
Without ``--address`` a local Ray instance starts with ``--workers`` CPUs (the dashboard off); with it the
sweep joins that cluster, whose every worker must see ``--out``. Restarting a sweep redoes nothing that
finished; ``--report-only`` rebuilds the report from whatever has.
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

from tcmdp.deep.sweep.engine import STATE_FILE, Options, Sweep, check_out_writable
from tcmdp.deep.sweep.presets import PRESETS
from tcmdp.deep.sweep.spec import SweepSpec, spec_from_toml

from tcmdp.options import add_options, given_options


@dataclass(frozen=True)
class SweepCommand:
    """The options of ``tcmdp sweep`` beside :class:`~tcmdp.deep.sweep.engine.Options`."""

    report_only: bool = False
    """Only rebuild the report from finished runs."""
    dashboard: bool = False
    """Start Ray's dashboard on the local instance."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``tcmdp sweep`` options: the spec and ``--out``, then one per field of ``Options`` and
    ``SweepCommand`` (:mod:`tcmdp.options`)."""
    parser.add_argument("spec", help=f"a preset ({', '.join(PRESETS)}) or a TOML spec file")
    parser.add_argument("--out", type=Path, required=True, help="sweep directory (shared by every worker)")
    add_options(parser, Options)
    add_options(parser, SweepCommand)


def load_spec(name: str) -> SweepSpec:
    """A preset by name, or the spec of a TOML file."""
    if name in PRESETS:
        return PRESETS[name]
    path = Path(name)
    if not path.is_file():
        raise ValueError(f"spec {name!r} is neither a preset ({', '.join(PRESETS)}) nor a TOML file")
    return spec_from_toml(path)


def start_ray(options: Options, dashboard: bool = False) -> bool:
    """Connect to ``options.address`` or start a local instance; returns whether this call started Ray (and so
    must shut it down). An instance already initialised in this process (tests) is used as it is."""
    import ray

    if ray.is_initialized():
        return False
    quiet = {"log_to_driver": False, "logging_level": logging.WARNING}
    if options.address is not None:
        ray.init(address=options.address, **quiet)
        return True
    workers = options.workers or len(os.sched_getaffinity(0))
    gpus = None
    if options.device.startswith("cuda"):
        import torch

        gpus = torch.cuda.device_count()
    # address="local": always a fresh instance of our own, never a cluster someone started on this machine.
    ray.init(address="local", num_cpus=workers, num_gpus=gpus, include_dashboard=dashboard, **quiet)
    return True


def main(args: argparse.Namespace) -> int:
    from tcmdp.deep.sweep.grid_reports import write_reports

    spec = load_spec(args.spec)
    options = Options(**given_options(Options, args))
    command = SweepCommand(**given_options(SweepCommand, args))
    check_out_writable(args.out)
    sweep = Sweep(spec, args.out, options)
    if command.report_only:
        return _report(sweep, write_reports)
    todo = [t for t in sweep.tasks if t.state != "done"]
    reports_done = (args.out / "report" / "summary.json").is_file()
    if not todo and reports_done:
        print(f"tcmdp sweep: nothing to do, all {len(sweep.tasks)} tasks of {spec.name!r} finished ({args.out})")
        return 0
    before = len(sweep.tasks) - len(todo)
    print(f"tcmdp sweep {spec.name!r}: {len(todo)} tasks to run ({before} finished before) -> {args.out}")
    t0 = time.perf_counter()
    started = start_ray(options, command.dashboard)
    try:
        sweep.run()
    finally:
        if started:
            import ray

            ray.shutdown()
    print(f"tasks done in {time.perf_counter() - t0:.0f} s; state in {args.out / STATE_FILE}")
    status = _report(sweep, write_reports)
    failed = [t for t in sweep.tasks if t.state in ("failed", "blocked")]
    for task in failed:
        print(f"  {task.state}: {task.id}: {task.error}")
    if failed:
        print(f"tcmdp sweep: {len(failed)} of {len(sweep.tasks)} tasks did not finish; rerun the same command to retry")
        return 1
    return status


def _report(sweep: Sweep, write_reports) -> int:
    written = write_reports(sweep)
    for path, warnings in written.items():
        print(f"report: {path / 'tables.md'}")
        for warning in warnings:
            print(f"    warning: {warning}")
    if not written:
        print("report: no evaluated run yet")
    return 0
