"""The record a benchmark leaves beside its printed table: ``benchmarks/results/<name>.json``.

A record holds what is needed to judge a number later: the commit (and whether the tree was dirty), the machine
(CPU model, cores, load average before and after), the threads each library ran on, the arguments, every round's
raw measurements, and the targets. ``benchmarks/status.py`` turns the records into the status table of
docs/benchmarks.md.

A target is one headline quantity (a ratio or an overhead against a baseline timed in the same process), its value
in every round (paired round by round, so the spread over rounds shows how much the load moved it), the value the
printed table reports, and the threshold it is held to::

    target("psi-rewrite overhead, Hopper-v5", measured=0.086, per_round=[...], op="<", goal=0.10, fmt="percent")
"""

from __future__ import annotations

import datetime
import os
import platform
import sys
from collections.abc import Sequence
from pathlib import Path

from tcmdp.io import atomic_write_json, git_commit, portable_path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
OPS = ("<", "<=", ">", ">=", None)
FORMATS = ("percent", "ratio", "number")


def commit() -> dict[str, object]:
    """The checkout's commit and whether tracked files differ from it (``"unknown"`` outside a git checkout)."""
    return git_commit(ROOT)


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict[str, object]:
    """The CPU, core count, load average, OS and the versions of the libraries this process has imported."""
    libs = {}
    for name in ("numpy", "scipy", "jax", "torch", "gymnasium", "mujoco"):
        module = sys.modules.get(name)
        if module is not None:
            libs[name] = getattr(module, "__version__", "unknown")
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "system": f"{platform.system()} {platform.release()} {platform.machine()}",
        "python": platform.python_version(),
        "libraries": libs,
    }


def target(
    name: str,
    *,
    measured: float,
    per_round: Sequence[float],
    goal: float | None = None,
    op: str | None = None,
    fmt: str = "ratio",
) -> dict[str, object]:
    """One headline quantity of a benchmark and the threshold it is held to.

    Parameters
    ----------
    name
        What is measured, as the status table shows it.
    measured
        The value the printed table reports (for example a ratio of medians).
    per_round
        The same quantity in every round, paired with the baseline's run of that round.
    goal, op
        The target ``measured op goal``; both ``None`` for a quantity reported without a target.
    fmt
        ``"percent"`` (an overhead, 0.086 -> 8.6%), ``"ratio"`` (1.30x) or ``"number"``.

    Returns
    -------
    dict
        The JSON-ready target, with ``met`` (``None`` without a target).
    """
    if op not in OPS:
        raise ValueError(f"op must be one of {list(OPS)}, got {op!r}")
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {list(FORMATS)}, got {fmt!r}")
    if (goal is None) != (op is None):
        raise ValueError(f"goal and op go together, got goal={goal!r}, op={op!r}")
    rounds = [float(v) for v in per_round]
    if not rounds:
        raise ValueError(f"per_round of {name!r} must hold at least one round")
    met = None
    if op is not None:
        met = {"<": measured < goal, "<=": measured <= goal, ">": measured > goal, ">=": measured >= goal}[op]
    return {
        "name": name,
        "measured": float(measured),
        "per_round": rounds,
        "goal": goal,
        "op": op,
        "fmt": fmt,
        "met": met,
    }


def portable(value: object) -> object:
    """An argument as a committed record may hold it: an absolute path made relative to the checkout, or to
    ``.../`` and its last parts outside it (:func:`tcmdp.io.portable_path`)."""
    if isinstance(value, os.PathLike) or (isinstance(value, str) and os.path.isabs(value)):
        return portable_path(value, ROOT, keep=1)
    return value


def write_record(
    name: str,
    *,
    args: dict[str, object],
    threads: dict[str, int],
    rounds: dict[str, object],
    targets: Sequence[dict[str, object]],
    unit: str,
    out: str | Path | None = None,
    extra: dict[str, object] | None = None,
) -> Path:
    """Write ``<out>/<name>.json`` atomically and return its path.

    Parameters
    ----------
    name
        The benchmark's name (its script's stem).
    args
        The parsed command-line arguments.
    threads
        Threads per library (``{"torch": 1}``, ``{"stepping": 1, "torch": 1}``).
    rounds
        Every round's raw measurements, keyed by configuration (nested dicts allowed).
    targets
        :func:`target` entries.
    unit
        The unit of the raw measurements in ``rounds``.
    out
        Directory of the record; default: ``$TCMDP_BENCH_RECORDS`` if set (the tests' smoke runs set it, so that
        they never overwrite a real record), else ``benchmarks/results``.
    extra
        Anything else the printed table shows (lengths, memory, equality checks).

    Returns
    -------
    Path
        The record's path.
    """
    directory = Path(out or os.environ.get("TCMDP_BENCH_RECORDS") or RESULTS)
    directory.mkdir(parents=True, exist_ok=True)
    record = {
        "benchmark": name,
        **commit(),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": machine(),
        "threads": dict(threads),
        "argv": [portable(a) for a in sys.argv[1:]],
        "args": {k: portable(v) for k, v in args.items()},
        "unit": unit,
        "rounds": rounds,
        "targets": list(targets),
        "extra": extra or {},
    }
    path = atomic_write_json(directory / f"{name}.json", record)
    print(f"record: {path}")
    return path
