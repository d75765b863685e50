"""The paper's tables from the runs a report may use (:func:`tcmdp.deep.report.runs.collect_runs`).

Tables are ``{row: {env: Cell}}`` (a row is a method, or a method at one training radius); rendering keeps the
paper's row order (oracle methods first) and its highlighting: the best non-oracle mean of a column in bold
(bold green in LaTeX, as the paper has it), and an oracle mean above it marked too (italic in Markdown, bold
black in LaTeX).

The normalised score ``(v - v_TD3) / |v_M2TD3 - v_TD3|`` of an env is computed where that env has both reference
runs. Its scale is meaningful only if the two references are told apart by their seeds: a column is flagged
(``†``), kept out of the bold, the ``Agg.`` column and the IQM, when either reference has fewer than two seeds
or ``|mean v_M2TD3 - mean v_TD3| < 2 sqrt(s_TD3^2 / n_TD3 + s_M2TD3^2 / n_M2TD3)`` (sample standard deviations:
the two means are within two standard errors of their difference).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from tcmdp import ENV_NAMES
from tcmdp.deep.methods import METHODS, TABLE_ORDER
from tcmdp.deep.report.runs import METRICS, EvaluatedRun
from tcmdp.deep.report.scores import iqm, normalized_score, stratified_bootstrap_ci
from tcmdp.markdown import markdown_table

__all__ = ["METRICS", "NORMALIZED_METRICS", "Cell", "EvaluatedRun", "raw_table", "normalized_table", "iqm_rows"]

NORMALIZED_METRICS = ("tc_worst", "static_worst", "static_average")
# The paper's row order: methods that see psi first, then the rest.
ORACLE_ROWS = tuple(name for name in TABLE_ORDER if METHODS[name].variant == "oracle")
OTHER_ROWS = tuple(name for name in TABLE_ORDER if name not in ORACLE_ROWS)
ENV_ORDER = ENV_NAMES
REFERENCES = ("TD3", "M2TD3")
FLAG = "†"
BOOTSTRAP = 50_000  # resamples of the IQM intervals, as stratified_bootstrap_ci's default; the captions state it


@dataclass(frozen=True)
class Cell:
    mean: float
    std: float
    n: int
    flagged: bool = False  # a normalised score whose references the seeds do not tell apart


Table = dict[str, dict[str, Cell]]


def _cell(values: Sequence[float]) -> Cell:
    """Mean and sample standard deviation (ddof = 1) over seeds; the deviation of one seed is NaN (unknown)."""
    arr = np.asarray(values, dtype=float)
    return Cell(float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else float("nan"), int(arr.size))


def _by_method_env(runs: Iterable[EvaluatedRun], metric: str) -> dict[str, dict[str, list[float]]]:
    out: dict[str, dict[str, list[float]]] = {}
    for run in runs:
        if metric in run.metrics:
            out.setdefault(run.label, {}).setdefault(run.env, []).append(run.metrics[metric])
    return out


def raw_table(runs: Iterable[EvaluatedRun], metric: str) -> Table:
    """Mean and sample standard deviation over seeds of ``metric``, per row (method) and env."""
    grouped = _by_method_env(runs, metric)
    return {m: {e: _cell(v) for e, v in envs.items()} for m, envs in grouped.items()}


def missing_references(runs: Iterable[EvaluatedRun], metric: str) -> list[str]:
    """Envs (with results for ``metric``) that lack a TD3 or an M2TD3 run: their normalised score is undefined."""
    grouped = _by_method_env(runs, metric)
    envs = {e for per_env in grouped.values() for e in per_env}
    return sorted(e for e in envs if not all(e in grouped.get(ref, {}) for ref in REFERENCES))


def unresolved_references(v_td3: Sequence[float], v_m2td3: Sequence[float]) -> str | None:
    """Why the normalised score's denominator ``|mean v_M2TD3 - mean v_TD3|`` is noise, or None if it is not.

    Flagged when either reference has fewer than two seeds (no spread to compare with), or when the gap is
    below two standard errors of the difference of the two means, ``2 sqrt(s_TD3^2 / n_TD3 + s_M2TD3^2 /
    n_M2TD3)`` with sample standard deviations (ddof = 1).
    """
    td3, m2td3 = np.asarray(v_td3, dtype=float), np.asarray(v_m2td3, dtype=float)
    gap = abs(m2td3.mean() - td3.mean())
    if min(td3.size, m2td3.size) < 2:
        return f"|v_M2TD3 - v_TD3| = {gap:.3g} from {td3.size} TD3 and {m2td3.size} M2TD3 seed(s): spread unknown"
    two_se = 2 * np.sqrt(td3.var(ddof=1) / td3.size + m2td3.var(ddof=1) / m2td3.size)
    if gap < two_se:
        return f"|v_M2TD3 - v_TD3| = {gap:.3g} is below two standard errors of the difference ({two_se:.3g})"
    return None


def reference_flags(runs: Iterable[EvaluatedRun], metric: str) -> dict[str, str | None]:
    """Per env with both references, :func:`unresolved_references` of its TD3 and M2TD3 seeds."""
    runs = list(runs)
    grouped = _by_method_env(runs, metric)
    missing = set(missing_references(runs, metric))
    envs = {e for per_env in grouped.values() for e in per_env} - missing
    return {e: unresolved_references(grouped["TD3"][e], grouped["M2TD3"][e]) for e in sorted(envs)}


def normalized_values(runs: Iterable[EvaluatedRun], metric: str) -> dict[str, dict[str, np.ndarray]]:
    """Per row and env, each seed's ``(v - mean v_TD3) / |mean v_M2TD3 - mean v_TD3|``, for the envs that
    have both references (:func:`missing_references` names the others)."""
    runs = list(runs)
    missing = set(missing_references(runs, metric))
    grouped = _by_method_env(runs, metric)
    out: dict[str, dict[str, np.ndarray]] = {}
    for method, per_env in grouped.items():
        for env, values in per_env.items():
            if env in missing:
                continue
            td3, m2td3 = np.mean(grouped["TD3"][env]), np.mean(grouped["M2TD3"][env])
            if td3 == m2td3:
                continue  # undefined score: reference_flags flags it (gap 0)
            out.setdefault(method, {})[env] = np.asarray(normalized_score(np.asarray(values), td3, m2td3))
    return out


def normalized_table(runs: Iterable[EvaluatedRun], metric: str) -> Table:
    """The paper's normalised tables: per env mean and std over seeds of the normalised score, and an
    ``Agg.`` column averaging the per-env means and stds (as the paper does) over the envs not flagged by
    :func:`reference_flags`; flagged env cells carry ``flagged=True``."""
    runs = list(runs)
    flags = reference_flags(runs, metric)
    table: Table = {}
    for method, per_env in normalized_values(runs, metric).items():
        row = {env: _cell(v) for env, v in per_env.items()}
        row = {env: Cell(c.mean, c.std, c.n, flagged=flags.get(env) is not None) for env, c in row.items()}
        sound = [c for c in row.values() if not c.flagged]
        if sound:
            spreads = [c.std for c in sound if c.n > 1]
            row["Agg."] = Cell(
                float(np.mean([c.mean for c in sound])),
                float(np.mean(spreads)) if spreads else float("nan"),
                sum(c.n for c in sound),
            )
        table[method] = row
    return table


def iqm_rows(
    runs: Iterable[EvaluatedRun], metric: str, n_boot: int = BOOTSTRAP, seed: int = 0
) -> dict[str, tuple[float, float, float]]:
    """Per row, the IQM of the normalised scores over all (seed, env) pairs of the envs not flagged by
    :func:`reference_flags`, with a 95% stratified bootstrap interval (seeds resampled within each env):
    ``(iqm, low, high)``, the bounds NaN for a row of one seed per env (every resample would be the same).
    Empty when every env is flagged or lacks its references."""
    runs = list(runs)
    flags = reference_flags(runs, metric)
    out = {}
    for method, per_env in normalized_values(runs, metric).items():
        sound = [v for env, v in per_env.items() if flags.get(env) is None]
        if sound and all(np.size(v) == 1 for v in sound):
            # Seeds are resampled within each env: with one seed per env every resample is the same.
            out[method] = (float(iqm(np.concatenate([np.ravel(v) for v in sound]))), float("nan"), float("nan"))
        elif sound:
            out[method] = stratified_bootstrap_ci(sound, iqm, n_boot=n_boot, seed=seed)
    return out


def _base(row: str) -> str:
    return row.split(" ")[0]  # the method: a row's settings follow it, space-separated


def is_oracle(row: str) -> bool:
    return _base(row).startswith("Oracle-")


def ordered_rows(table: Table | dict) -> tuple[list[str], list[str]]:
    """(oracle rows, other rows) present in ``table``, in the paper's order (rows of one method at several
    training radii or settings together, by radius, then by name); unknown names go last."""
    known = ORACLE_ROWS + OTHER_ROWS

    def rank(row: str) -> tuple:
        base = _base(row)
        radius = next((float(part[2:]) for part in row.split()[1:] if part.startswith("L=")), -1.0)
        return (known.index(base) if base in known else len(known), base, radius, row)

    rows = sorted(table, key=rank)
    return [r for r in rows if is_oracle(r)], [r for r in rows if not is_oracle(r)]


def ordered_columns(table: Table) -> list[str]:
    cols = {c for row in table.values() for c in row}
    envs = [e for e in ENV_ORDER if e in cols] + sorted(c for c in cols if c not in ENV_ORDER and c != "Agg.")
    return envs + (["Agg."] if "Agg." in cols else [])


def highlights(table: Table | dict[str, tuple], columns: list[str]) -> dict[tuple[str, str], str]:
    """``{(row, column): "best" | "oracle"}``: per column the best non-oracle mean, and an oracle mean above it.

    Flagged cells are never highlighted. ``table`` may also be IQM rows ``{row: (iqm, low, high)}`` (one
    column, "IQM")."""
    marks: dict[tuple[str, str], str] = {}
    for col in columns:
        means = {}
        for row, cells in table.items():
            if isinstance(cells, tuple):
                means[row] = cells[0]
            elif col in cells and not cells[col].flagged:
                means[row] = cells[col].mean
        other = {r: v for r, v in means.items() if not is_oracle(r)}
        oracle = {r: v for r, v in means.items() if is_oracle(r)}
        if other:
            best = max(other, key=other.get)
            marks[(best, col)] = "best"
            if oracle and max(oracle.values()) > other[best]:
                marks[(max(oracle, key=oracle.get), col)] = "oracle"
        elif oracle:
            marks[(max(oracle, key=oracle.get), col)] = "oracle"
    return marks


def _fmt(cell: Cell, digits: int, pm: str = "±") -> str:
    spread = "(1 seed)" if np.isnan(cell.std) else f"{pm} {cell.std:.{digits}f}"
    return f"{cell.mean:.{digits}f} {spread}"


_MD_MARK = {"best": "**{}**", "oracle": "*{}*"}
_MD_LEGEND = (
    "Mean ± sample standard deviation over seeds (ddof = 1; none for one seed). "
    "Bold: the best method without access to psi; italic: an oracle method above it."
)
_TEX_MARK = {"best": "\\textcolor[rgb]{{0,0.5,0}}{{\\mathbf{{{}}}}}", "oracle": "\\mathbf{{{}}}"}


def to_markdown(table: Table, title: str, digits: int = 2, notes: Sequence[str] = ()) -> str:
    """A Markdown table, oracle rows first; the best non-oracle mean per column in bold, an oracle mean above
    it in italic; ``notes`` go below it (the reasons for flagged columns)."""
    columns = ordered_columns(table)
    marks = highlights(table, columns)
    oracle, other = ordered_rows(table)
    rows = []
    for method in oracle + other:
        cells = [method]
        for col in columns:
            cell = table[method].get(col)
            text = "–" if cell is None else _fmt(cell, digits) + (f" {FLAG}" if cell.flagged else "")
            mark = marks.get((method, col))
            cells.append(_MD_MARK[mark].format(text) if mark else text)
        rows.append(cells)
    lines = [f"### {title}", "", markdown_table(["method", *columns], rows), _MD_LEGEND]
    return "\n".join([*lines, *[f"{FLAG} {note}" for note in notes]]) + "\n"


def to_latex(table: Table, caption: str, label: str, digits: int = 2, notes: Sequence[str] = ()) -> str:
    """A booktabs LaTeX table in the paper's layout: oracle rows, a rule, the rest; the best non-oracle mean
    in bold green, an oracle mean above it in bold (needs the ``xcolor`` package)."""
    columns = ordered_columns(table)
    marks = highlights(table, columns)
    oracle, other = ordered_rows(table)
    header = " & ".join(["Method", *[c.removesuffix("-v5").removesuffix("-v1") for c in columns]])
    lines = [
        "\\begin{table}[ht!]",
        "\\centering",
        "\\begin{tabular}{l" + "l" * len(columns) + "}",
        "\\toprule",
        header + " \\\\",
        "\\midrule",
    ]
    for group in (oracle, other):
        for method in group:
            cells = []
            for col in columns:
                cell = table[method].get(col)
                if cell is None:
                    cells.append("--")
                    continue
                one = np.isnan(cell.std)
                body = f"{cell.mean:.{digits}f}" + ("" if one else f" \\pm {cell.std:.{digits}f}")
                mark = marks.get((method, col))
                body = _TEX_MARK[mark].format(body) if mark else body
                cells.append(f"${body}$" + (" (1 seed)" if one else "") + ("$^\\dagger$" if cell.flagged else ""))
            lines.append(" & ".join([method, *cells]) + " \\\\")
        if group is oracle and oracle and other:
            lines.append("\\midrule")
    caption += "".join(f" $^\\dagger${_tex_escape(n)}" for n in notes)
    lines += ["\\bottomrule", "\\end{tabular}", f"\\caption{{{caption}}}", f"\\label{{{label}}}", "\\end{table}"]
    return "\n".join(lines) + "\n"


def _tex_escape(text: str) -> str:
    return text.replace("_", "\\_").replace("%", "\\%").replace("|", "$|$")


def iqm_markdown(rows: dict[str, tuple[float, float, float]], title: str) -> str:
    oracle, other = ordered_rows(rows)
    marks = highlights(rows, ["IQM"])
    cells = []
    for m in oracle + other:
        text = f"{rows[m][0]:.2f}"
        mark = marks.get((m, "IQM"))
        interval = "– (one seed per env)" if np.isnan(rows[m][1]) else f"[{rows[m][1]:.2f}, {rows[m][2]:.2f}]"
        cells.append([m, _MD_MARK[mark].format(text) if mark else text, interval])
    return "\n".join([f"### {title}", "", markdown_table(["method", "IQM", "95% CI"], cells), _MD_LEGEND]) + "\n"


def iqm_latex(rows: dict[str, tuple[float, float, float]], caption: str, label: str) -> str:
    oracle, other = ordered_rows(rows)
    marks = highlights(rows, ["IQM"])
    lines = [
        "\\begin{table}[ht!]",
        "\\centering",
        "\\begin{tabular}{lll}",
        "\\toprule",
        "Method & IQM & 95\\% CI \\\\",
        "\\midrule",
    ]
    for m in oracle + other:
        body = f"{rows[m][0]:.2f}"
        mark = marks.get((m, "IQM"))
        body = _TEX_MARK[mark].format(body) if mark else body
        interval = "-- (one seed per env)" if np.isnan(rows[m][1]) else f"$[{rows[m][1]:.2f}, {rows[m][2]:.2f}]$"
        lines.append(f"{m} & ${body}$ & {interval} \\\\")
        if m == (oracle[-1] if oracle else None) and other:
            lines.append("\\midrule")
    lines += ["\\bottomrule", "\\end{tabular}", f"\\caption{{{caption}}}", f"\\label{{{label}}}", "\\end{table}"]
    return "\n".join(lines) + "\n"
