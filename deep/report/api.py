"""The report of evaluated run directories: :func:`build_report`, the work of ``tcmdp report``.

Writes ``tables.md`` and ``tables.tex`` (raw mean ± sample SD over seeds for every protocol, and for each nature the
TC worst case played, right after its table; the three normalised tables with their Agg. column; IQM with 95%
stratified-bootstrap intervals), ``summary.json`` (every number, and every warning), and ``figures/`` (training
curves, the static grid as heatmaps, fixed-adversary bars, evaluation-adversary curves and held-out scores,
schedule trajectories).

Which results are used is decided by :func:`tcmdp.deep.report.runs.collect_runs` (stale, duplicated and
mismatched evaluations are left out with a warning; no usable evaluation at all is an error). The normalised
score of an env needs its TD3 and M2TD3 runs; envs without them are named and left out of the normalised and
IQM tables, and a normalised column whose references the seeds do not tell apart is flagged (see
:mod:`tcmdp.deep.report.tables`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from tcmdp.deep.report import figures
from tcmdp.deep.report.runs import (
    NATURE_METRIC,
    EvaluatedRun,
    adversary_capped,
    cap_note,
    collect_runs,
    nature_metrics,
    worst_nature_note,
)
from tcmdp.deep.report.tables import (
    BOOTSTRAP,
    METRICS,
    NORMALIZED_METRICS,
    iqm_latex,
    iqm_markdown,
    iqm_rows,
    missing_references,
    normalized_table,
    raw_table,
    reference_flags,
    to_latex,
    to_markdown,
)
from tcmdp.io import atomic_write_json, atomic_write_text
from tcmdp.memory import require_memory


@dataclass(frozen=True)
class ReportOptions:
    """How a report is built. Each field's docstring is also its ``tcmdp report`` option's help
    (:mod:`tcmdp.options`)."""

    bootstrap: int = BOOTSTRAP
    """Bootstrap resamples for the IQM intervals (stated in the IQM tables' captions)."""
    figures: bool = True
    """Draw the figures (--no-figures: tables and summary only)."""

    def __post_init__(self) -> None:
        if isinstance(self.bootstrap, bool) or not isinstance(self.bootstrap, int) or self.bootstrap < 1:
            raise ValueError(f"bootstrap must be a positive integer (resamples), got {self.bootstrap!r}")
        # Every resample's statistic is kept for the percentiles: 8 bytes each, per table cell.
        require_memory(8.0 * self.bootstrap, f"bootstrap={self.bootstrap}", "lower --bootstrap")


def build_report(
    run_dirs: list[Path], out: Path, options: ReportOptions | None = None, notes: Sequence[str] = ()
) -> dict:
    """Write the report of ``run_dirs`` into ``out`` and return its summary (also written as ``summary.json``).

    Parameters
    ----------
    run_dirs
        Evaluated run directories (each with ``config.json`` and ``eval/``).
    out
        The report folder: ``tables.md``, ``tables.tex``, ``summary.json`` and ``figures/``.
    options
        Bootstrap resamples and whether to draw the figures (default :class:`ReportOptions`).
    notes
        Warnings of the caller (results it left out, and why), listed first among the report's own.

    Returns
    -------
    dict
        The summary: every number of the tables, the figures written, and every warning.

    Raises
    ------
    ValueError
        When no run has a usable evaluation.
    """
    options = ReportOptions() if options is None else options
    runs, warnings = collect_runs(run_dirs)
    warnings = [*notes, *warnings]
    capped = adversary_capped(runs)
    cap_notes = {"tc_worst": [cap_note(capped)] if capped else []}
    warnings += cap_notes["tc_worst"]
    cap_notes[NATURE_METRIC.format("learned")] = cap_notes["tc_worst"]
    by_nature = worst_nature_note(runs)
    cap_notes["tc_worst"] = cap_notes["tc_worst"] + ([by_nature] if by_nature else [])
    md = [f"# tcmdp report\n\n{len(runs)} runs: " + ", ".join(sorted({f"{r.label}/{r.env}" for r in runs})) + "\n"]
    md += [f"> warning: {w}\n" for w in warnings]
    tex: list[str] = []
    summary: dict = {
        "runs": [_relative(r.path, out) for r in runs],
        "raw": {},
        "normalized": {},
        "flagged": {},
        "iqm": {},
        "warnings": warnings,
    }
    for metric in NORMALIZED_METRICS:
        if not raw_table(runs, metric):
            continue
        missing = missing_references(runs, metric)
        if missing:
            warning = f"{metric}: the normalised score needs both TD3 and M2TD3 runs; missing for {missing}: left out"
            warnings.append(warning)
            md.append(f"> warning: {warning}\n")
        table = normalized_table(runs, metric)
        if not table:
            continue
        flags = {env: why for env, why in reference_flags(runs, metric).items() if why is not None}
        notes = [f"{env}: {why}; the score's scale is noise, left out of Agg. and IQM" for env, why in flags.items()]
        notes += cap_notes.get(metric, [])
        summary["flagged"][metric] = flags
        summary["normalized"][metric] = {m: {e: asdict(c) for e, c in row.items()} for m, row in table.items()}
        caption = f"Avg. of normalized {METRICS[metric][2]} over seeds for each method"
        md.append(to_markdown(table, caption, notes=notes))
        tex.append(to_latex(table, caption, f"tab:normalized_{metric}", notes=notes))
        rows = iqm_rows(runs, metric, n_boot=options.bootstrap)
        if not rows:
            warning = f"{metric}: no env with resolved TD3 and M2TD3 references, so no IQM"
            warnings.append(warning)
            md.append(f"> warning: {warning}\n")
            continue
        summary["iqm"][metric] = {m: dict(zip(("iqm", "low", "high"), v)) for m, v in rows.items()}
        iqm_caption = (
            f"IQM of the normalized {METRICS[metric][2]} with 95% stratified bootstrap CIs "
            f"({options.bootstrap:,} resamples)"
        )
        md.append(iqm_markdown(rows, iqm_caption))
        tex.append(iqm_latex(rows, iqm_caption, f"tab:iqm_{metric}"))
    captions: dict[str, str] = {}
    for metric, (_, _, what) in METRICS.items():
        captions[metric] = what
        if metric == "tc_worst":  # each nature's table right after the worst case they make
            captions |= nature_metrics(runs)
    for metric, what in captions.items():
        table = raw_table(runs, metric)
        if not table:
            continue
        summary["raw"][metric] = {m: {e: asdict(c) for e, c in row.items()} for m, row in table.items()}
        caption = f"Avg. of raw {what} over seeds for each method"
        notes = cap_notes.get(metric, [])
        md.append(to_markdown(table, caption, digits=0, notes=notes))
        tex.append(to_latex(table, caption, f"tab:raw_{metric}", digits=0, notes=notes))
    made = draw_figures(runs, out / "figures") if options.figures else []
    summary["figures"] = [_relative(p, out) for p in made]
    atomic_write_text(out / "tables.md", "\n".join(md))
    atomic_write_text(out / "tables.tex", "\n".join(tex))
    atomic_write_json(out / "summary.json", summary)
    return summary


def _relative(path: Path, out: Path) -> str:
    """``path`` relative to the report folder, so a report copied with its runs still names them."""
    return os.path.relpath(Path(path).resolve(), Path(out).resolve())


def draw_figures(runs: list[EvaluatedRun], fig_dir: Path) -> list[Path]:
    """Every figure of the report into ``fig_dir``; returns the files written."""
    made = figures.training_curves(runs, fig_dir)
    made += figures.static_grids(runs, fig_dir)
    made += figures.fixed_adversaries(runs, fig_dir)
    made += figures.adversary_curves(runs, fig_dir)
    made += figures.held_out_curves(runs, fig_dir)
    made += figures.schedule_trajectories(sorted({r.env for r in runs}), fig_dir)
    return made
