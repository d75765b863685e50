"""The sweep's reports: one per grid (``DIR/report`` for the first, ``DIR/report-NAME`` for the others), over the
grid's runs that have every protocol evaluated.

The normalised scores need TD3 and M2TD3 runs of the same env; a grid without them (an ablation of the TC
methods) borrows those of the sweep's other grids.
"""

from __future__ import annotations

from pathlib import Path

from tcmdp.deep.sweep.engine import RESULT_FILE, Sweep

REFERENCES = ("TD3", "M2TD3")


def report_dir(sweep: Sweep, grid: str) -> Path:
    first = sweep.spec.grids[0].name
    return sweep.out / ("report" if grid == first else f"report-{grid}")


def write_reports(sweep: Sweep) -> dict[Path, list[str]]:
    """Build every grid's report from its evaluated runs; returns ``{report dir: warnings}``."""
    from tcmdp.deep.report.api import build_report

    if not sweep.spec.protocols:
        return {}
    evaluated = {
        run.key
        for run in sweep.spec.unique_runs()
        if all((sweep.out / "runs" / run.key / "eval" / RESULT_FILE[p]).is_file() for p in sweep.spec.protocols)
    }
    runs = [r for r in sweep.spec.runs() if r.key in evaluated]
    written: dict[Path, list[str]] = {}
    for grid in sweep.spec.grids:
        mine = [r for r in runs if r.grid == grid.name]
        if not mine:
            continue
        methods, envs = {r.config["method"] for r in mine}, {r.config["env"] for r in mine}
        borrowed = [
            r
            for r in runs
            if r.config["method"] in REFERENCES and r.config["method"] not in methods and r.config["env"] in envs
        ]
        keys = list(dict.fromkeys(r.key for r in mine + borrowed))
        out = report_dir(sweep, grid.name)
        summary = build_report([sweep.out / "runs" / k for k in keys], out)
        written[out] = list(summary["warnings"])
    return written
