"""The Pendulum-v1 answer: do the TC methods beat M2TD3, RARL and DR, with intervals, from a finished sweep.

``python -m paper_figures.pendulum SWEEP_DIR --out DIR`` reads the runs of ``tcmdp sweep pendulum`` (its first
grid: 12 methods x seeds at the paper's training radius) and writes, under ``DIR``:

- ``answer.md`` / ``answer.json``: per protocol (TC worst case, static worst case, static average: the paper's
  Tables 1-3), each method's mean return over seeds with a 95% Student t interval of the mean, its IQM, and
  every TC method against each of M2TD3, RARL and DR: the difference of mean returns with a 95% Welch interval,
  read as ``better`` or ``worse`` when the interval excludes 0, ``not resolved`` when it holds 0 and ``too few
  seeds`` when a side has one seed (t intervals, not a bootstrap: at 3-5 seeds a percentile bootstrap is too
  narrow);
- ``answer.png`` / ``answer.pdf``: the means and intervals, one panel per protocol;
- ``report/`` and ``report-<grid>/``: copies of the sweep's reports (Markdown and LaTeX tables with the paper's
  normalised scores and their IQM, figures);
- ``run.json``: the command, the commit, the sweep's wall time (``--wall-seconds``, as measured outside) and its
  worker-seconds (summed from ``sweep.json``).

Raw returns are compared, not the paper's normalised score: on Pendulum-v1 the normalisation's denominator
``|v_M2TD3 - v_TD3|`` can be small against the seeds' spread (the report flags it), and a difference of raw
returns needs no reference.
"""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from tcmdp.deep.report.runs import collect_runs
from tcmdp.deep.report.scores import iqm
from tcmdp.deep.train.rundir import DONE
from tcmdp.io import atomic_write_json, atomic_write_text, git_commit, read_json
from tcmdp.markdown import markdown_table
from tcmdp.plotting import save_figure

PROTOCOLS = {
    "tc_worst": "TC worst case (paper's Table 1)",
    "static_worst": "static worst case (Table 2)",
    "static_average": "static average (Table 3)",
}
BASELINES = ("M2TD3", "RARL", "DR")
VERDICTS = ("better", "worse", "not resolved", "too few seeds")


def mean_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """The mean of per-seed scores and its Student t interval, ``mean +- t_{n-1} s / sqrt(n)``.

    With 3 to 5 seeds a percentile bootstrap of the mean is too narrow (it cannot see beyond the seeds' own
    range); the t interval is the one that keeps its coverage at such sizes, for roughly normal seeds.

    Parameters
    ----------
    values : sequence of float
        Per-seed scores.
    confidence : float
        Coverage of the interval.

    Returns
    -------
    tuple of float
        ``(mean, low, high)``; the bounds are NaN for a single seed.
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("mean_ci needs at least one score, got none")
    if x.size < 2:
        return float(x.mean()), float("nan"), float("nan")
    half = stats.t.ppf(0.5 + confidence / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size)
    return float(x.mean()), float(x.mean() - half), float(x.mean() + half)


def difference_ci(a: Sequence[float], b: Sequence[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """``mean(a) - mean(b)`` and its Welch interval (independent runs, unequal variances).

    ``d +- t_nu se`` with ``se^2 = s_a^2 / n_a + s_b^2 / n_b`` and the Welch-Satterthwaite degrees of freedom
    ``nu = se^4 / ((s_a^2 / n_a)^2 / (n_a - 1) + (s_b^2 / n_b)^2 / (n_b - 1))``.

    Parameters
    ----------
    a, b : sequence of float
        Per-seed scores of two methods (the counts may differ).
    confidence : float
        Coverage of the interval.

    Returns
    -------
    tuple of float
        ``(estimate, low, high)``; the bounds are NaN when a side has fewer than 2 seeds.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size == 0 or b.size == 0:
        raise ValueError(f"difference_ci needs scores on both sides, got {a.size} and {b.size}")
    diff = float(a.mean() - b.mean())
    if a.size < 2 or b.size < 2:
        return diff, float("nan"), float("nan")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = np.sqrt(va + vb)
    if se == 0:
        return diff, diff, diff
    nu = se**4 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    half = float(stats.t.ppf(0.5 + confidence / 2, nu) * se)
    return diff, diff - half, diff + half


def verdict(low: float, high: float) -> str:
    """``better`` / ``worse`` when the interval of a difference excludes 0, ``not resolved`` when it holds 0,
    ``too few seeds`` when there is none."""
    if np.isnan(low) or np.isnan(high):
        return "too few seeds"
    return "better" if low > 0 else "worse" if high < 0 else "not resolved"


def scores_by_method(run_dirs: Sequence[Path]) -> tuple[dict[str, dict[str, list[float]]], list[str]]:
    """``{protocol: {method: per-seed mean returns}}`` from evaluated run directories, and the report's warnings."""
    runs, warnings = collect_runs(run_dirs)
    scores: dict[str, dict[str, list[float]]] = {p: {} for p in PROTOCOLS}
    for run in sorted(runs, key=lambda r: (r.label, r.seed)):
        for protocol in PROTOCOLS:
            if protocol in run.metrics:
                scores[protocol].setdefault(run.label, []).append(float(run.metrics[protocol]))
    return scores, warnings


def answer(scores: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """Per protocol: each method's mean, interval and IQM, and each TC method against each baseline."""
    out: dict[str, Any] = {}
    for protocol, by_method in scores.items():
        methods = {}
        for method, values in by_method.items():
            mean, low, high = mean_ci(values)
            methods[method] = {"n": len(values), "mean": mean, "low": low, "high": high, "iqm": float(iqm(values))}
        comparisons = []
        for tc in (m for m in by_method if "TC-" in m):
            for base in (b for b in BASELINES if b in by_method):
                diff, low, high = difference_ci(by_method[tc], by_method[base])
                comparisons.append(
                    {"tc": tc, "baseline": base, "diff": diff, "low": low, "high": high, "verdict": verdict(low, high)}
                )
        counts = {v: sum(c["verdict"] == v for c in comparisons) for v in VERDICTS}
        out[protocol] = {"methods": methods, "comparisons": comparisons, "counts": counts}
    return out


def answer_markdown(result: dict[str, Any]) -> str:
    """The answer as Markdown: one table of methods and one of comparisons per protocol."""
    parts = ["# Pendulum-v1: the TC methods against M2TD3, RARL and DR\n"]
    for protocol, title in PROTOCOLS.items():
        if protocol not in result:
            continue
        res = result[protocol]
        parts.append(f"## {title}\n")
        rows = [
            [m, str(r["n"]), f"{r['mean']:.1f}", f"[{r['low']:.1f}, {r['high']:.1f}]", f"{r['iqm']:.1f}"]
            for m, r in sorted(res["methods"].items(), key=lambda kv: -kv[1]["mean"])
        ]
        parts.append(markdown_table(["method", "seeds", "mean return", "95% t CI of the mean", "IQM"], rows))
        c = res["counts"]
        counted = ", ".join(f"{c[v]} {v}" for v in VERDICTS if c[v] or v != "too few seeds")
        parts.append(
            f"\nTC method vs baseline (difference of mean returns, 95% Welch CI): {counted} of {sum(c.values())} "
            "pairs.\n"
        )
        rows = [
            [x["tc"], x["baseline"], f"{x['diff']:+.1f}", f"[{x['low']:+.1f}, {x['high']:+.1f}]", x["verdict"]]
            for x in res["comparisons"]
        ]
        parts.append(markdown_table(["TC method", "baseline", "difference", "95% CI", "verdict"], rows) + "\n")
    return "\n".join(parts)


def plot_answer(result: dict[str, Any]):
    """One panel per protocol: each method's mean return with its 95% interval, TC methods in one colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [p for p in PROTOCOLS if p in result]
    fig, axes = plt.subplots(1, len(shown), figsize=(5 * len(shown), 4.8), sharey=True, squeeze=False)
    order = sorted(result[shown[0]]["methods"])
    for ax, protocol in zip(axes[0], shown):
        methods = result[protocol]["methods"]
        y = np.arange(len(order))
        mean = np.array([methods[m]["mean"] if m in methods else np.nan for m in order])
        low = np.array([methods[m]["low"] if m in methods else np.nan for m in order])
        high = np.array([methods[m]["high"] if m in methods else np.nan for m in order])
        colours = ["tab:red" if "TC-" in m else "tab:grey" if m in BASELINES else "tab:blue" for m in order]
        ax.barh(y, mean, xerr=[mean - low, high - mean], color=colours, capsize=3)
        ax.set_yticks(y, order)
        ax.invert_yaxis()
        ax.set_title(PROTOCOLS[protocol], fontsize=10)
        ax.set_xlabel("mean return over seeds")
    fig.suptitle("Pendulum-v1 (red: TC methods, grey: M2TD3, RARL, DR; 95% t intervals)")
    fig.tight_layout()
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m paper_figures.pendulum", description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="the directory of 'tcmdp sweep pendulum --out DIR'")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--command", default=None, help="the sweep's command line, recorded in run.json")
    parser.add_argument("--commit", default=None, help="the commit the sweep ran on (default: this checkout's)")
    parser.add_argument("--wall-seconds", type=float, default=None, help="the sweep's measured wall time")
    args = parser.parse_args(argv)
    state = args.sweep / "sweep.json"
    if not state.is_file():
        parser.exit(2, f"pendulum: error: {str(args.sweep)!r} has no sweep.json (is it a 'tcmdp sweep' output?)\n")
    sweep = read_json(state, "run the sweep again to rewrite it")
    keys = sorted({t["run"] for t in sweep["tasks"].values() if t.get("run") and "=" not in t["run"]})
    # A sweep stopped early: the runs it had not trained are named and left out.
    main_runs = [r for r in keys if (args.sweep / "runs" / r / DONE).is_file()]
    try:
        scores, warnings = scores_by_method([args.sweep / "runs" / r for r in main_runs])
    except ValueError as exc:
        parser.exit(2, f"pendulum: error: {exc}\n")
    if len(main_runs) < len(keys):
        warnings.append(f"not trained, left out: {', '.join(r for r in keys if r not in main_runs)}")
    result = answer(scores)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out / "answer.json", {"scores": scores, "answer": result, "warnings": warnings})
    atomic_write_text(args.out / "answer.md", answer_markdown(result))
    made = save_figure(plot_answer(result), args.out / "answer")
    for report in sorted(args.sweep.glob("report*")):
        shutil.copytree(report, args.out / report.name, dirs_exist_ok=True)
    worker_s = sum(t.get("wall_s") or 0.0 for t in sweep["tasks"].values())
    record = {
        "command": args.command,
        "commit": args.commit or git_commit(Path(__file__).resolve().parents[1])["commit"],
        "wall_seconds": args.wall_seconds,
        "worker_seconds": worker_s,
        "tasks": sweep["counts"],
        "runs": main_runs,
        "warnings": warnings,
    }
    atomic_write_json(args.out / "run.json", record)
    for path in [args.out / "answer.md", args.out / "answer.json", *made, args.out / "run.json"]:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
