"""The sweep's reports: one per grid (``DIR/report`` for the first, ``DIR/report-NAME`` for the others; a grid
that sets ``report`` joins that grid's), over the grid's runs that have every protocol evaluated under the spec's
current settings.

A run counts when ``sweep.json`` records its training and every protocol as finished with the spec's settings
(the fingerprint of its config and of the ``[eval]`` sizes). Results made under settings the spec no longer has
(the spec changed since, or this sweep's training of the run failed) are left out, each named in a warning in
the report and on the console; a grid left with no such run gets a report that says so, not the old one.

The normalised scores need TD3 and M2TD3 runs of the same env; a grid without them (an ablation of the TC
methods) borrows those of the sweep's other grids.
"""

from __future__ import annotations

import json
from pathlib import Path

from tcmdp.deep.sweep.engine import RESULT_FILE, Sweep
from tcmdp.deep.sweep.spec import Grid, SweepRun
from tcmdp.io import atomic_write_json, atomic_write_text

REFERENCES = ("TD3", "M2TD3")


def report_dir(sweep: Sweep, grid: str) -> Path:
    """Where the report of ``grid`` goes: ``report/`` for the whole spec's first grid (a wave that cuts it still
    writes the others beside it), ``report-GRID/`` for the others."""
    first = (sweep.spec.naming or sweep.spec.grids)[0].name
    return sweep.out / ("report" if grid == first else f"report-{grid}")


def _report_grids(sweep: Sweep) -> list[Grid]:
    """The grids of ``sweep`` that have a report of their own (the others join one); none without protocols."""
    return [g for g in sweep.spec.grids if g.report is None] if sweep.spec.protocols else []


def report_dirs(sweep: Sweep) -> list[Path]:
    """The report folders :func:`write_reports` writes once every task of ``sweep`` is done."""
    return [report_dir(sweep, g.name) for g in _report_grids(sweep)]


def _flat(config: dict) -> dict:
    td3 = {f"td3.{k}": v for k, v in (config.get("td3") or {}).items()}
    return {**{k: v for k, v in config.items() if k not in ("td3", "device")}, **td3}


def config_changes(run_dir: Path, config: dict) -> list[str]:
    """The fields of ``run_dir/config.json`` that differ from the spec's ``config`` (the device aside), each as
    ``"FIELD OLD -> NEW"``; empty when they agree or either cannot be read."""
    from tcmdp.deep.train import TrainConfig

    try:
        saved = _flat(json.loads((run_dir / "config.json").read_text()))
        wanted = _flat(TrainConfig(**config).to_json())
    except (OSError, ValueError, TypeError):
        return []
    return [f"{k} {saved.get(k)!r} -> {v!r}" for k, v in wanted.items() if saved.get(k) != v]


def _why_not_current(sweep: Sweep, run: SweepRun) -> str:
    train = sweep.by_id[f"train:{run.key}"]
    if train.state == "failed":
        return f"its training failed in this sweep ({train.error})"
    changed = config_changes(sweep.out / "runs" / run.key, train.run.config)
    if changed:
        return "trained under settings the spec no longer has (" + ", ".join(changed) + ")"
    replaced = [sweep.replaced[i] for i in (f"{p}:{run.key}" for p in sweep.spec.protocols) if i in sweep.replaced]
    if replaced:
        return "; ".join(replaced)
    return "not recorded in sweep.json as evaluated under the spec's current settings ([eval] changed since?)"


def current_runs(sweep: Sweep) -> tuple[set[str], dict[str, str]]:
    """The run keys whose training and every protocol ``sweep`` records as done under the spec's settings, and
    ``{key: why}`` of the others that have results on disk (made under settings the spec no longer has)."""
    current, stale = set(), {}
    for run in sweep.spec.unique_runs():
        ids = [f"train:{run.key}", *(f"{p}:{run.key}" for p in sweep.spec.protocols)]
        if all(sweep.by_id[i].state == "done" for i in ids):
            current.add(run.key)
        elif any((sweep.out / "runs" / run.key / "eval" / f).is_file() for f in RESULT_FILE.values()):
            stale[run.key] = _why_not_current(sweep, run)
    return current, stale


def write_reports(sweep: Sweep) -> dict[Path, list[str]]:
    """Build every grid's report from its runs evaluated under the spec's settings; returns ``{report dir:
    warnings}``."""
    from tcmdp.deep.report.api import build_report

    grids = _report_grids(sweep)
    if not grids:
        return {}
    current, stale = current_runs(sweep)
    runs = [r for r in sweep.spec.runs() if r.key in current]
    written: dict[Path, list[str]] = {}
    for grid in grids:
        joins = {g.name for g in sweep.spec.grids if (g.report or g.name) == grid.name}
        keys_of_grid = dict.fromkeys(r.key for r in sweep.spec.runs() if r.grid in joins)
        left_out = [f"{k}: {stale[k]}: left out; run the sweep again to redo it" for k in keys_of_grid if k in stale]
        mine = [r for r in runs if r.grid in joins]
        out = report_dir(sweep, grid.name)
        if not mine:
            if left_out:
                _write_empty_report(out, grid.name, left_out)
                written[out] = left_out
            continue
        methods, envs = {r.config["method"] for r in mine}, {r.config["env"] for r in mine}
        borrowed = [
            r
            for r in runs
            if r.config["method"] in REFERENCES and r.config["method"] not in methods and r.config["env"] in envs
        ]
        keys = list(dict.fromkeys(r.key for r in mine + borrowed))
        summary = build_report([sweep.out / "runs" / k for k in keys], out, notes=left_out)
        written[out] = list(summary["warnings"])
    return written


def _write_empty_report(out: Path, grid: str, warnings: list[str]) -> None:
    """The report of a grid none of whose runs has results under the spec's settings: it says so (and replaces
    an earlier report of results the spec no longer describes)."""
    lines = [f"# tcmdp report\n\nNo run of grid {grid!r} has results under the spec's current settings.\n"]
    atomic_write_text(out / "tables.md", "\n".join(lines + [f"> warning: {w}\n" for w in warnings]))
    atomic_write_text(out / "tables.tex", "")
    empty = {"runs": [], "raw": {}, "normalized": {}, "flagged": {}, "iqm": {}, "figures": []}
    atomic_write_json(out / "summary.json", {**empty, "warnings": warnings})
