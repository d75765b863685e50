"""The Pendulum-v1 answer: do the TC methods beat M2TD3, RARL, DR and TD3, with intervals, from a finished sweep.

``python -m paper_figures.pendulum SWEEP_DIR --out DIR`` archives the finished runs of ``tcmdp sweep pendulum``
into ``DIR/runs`` (:mod:`tcmdp.deep.sweep.archive`: configs, metrics, results, the evaluated agents cut to their
actors) and builds from that archive alone, under ``DIR``:

- ``answer.md`` / ``answer.json``: per protocol (TC worst case, static worst case, static average: the paper's
  Tables 1-3), each method's mean return over seeds with a 95% Student t interval of the mean, its IQM, and
  every TC method against each of M2TD3, RARL, DR and TD3: the difference of mean returns with its unadjusted 95%
  Welch interval, Welch's two-sided p-value adjusted by Holm's method over the protocol's pairs (read as
  ``better`` or ``worse`` when the adjusted p is below 0.05, ``not resolved`` otherwise, ``too few seeds`` when a
  side has one seed), and the probability of improvement over pairs of seeds (t statistics, not a bootstrap: at
  3-5 seeds a percentile bootstrap is too narrow); under the TC worst case, the runs above their own static
  average and each method's harm, the zero nature's mean minus the TC worst case (:func:`nature_harm`);
- ``answer.png`` / ``answer.pdf``: the means and intervals, one panel per protocol; ``profiles.png`` /
  ``profiles.pdf``: the performance profiles (the fraction of each method's seeds above each return);
- ``report/`` (the main runs) and ``report-FIELD-ablation/`` (the runs of a swept field, with the main TD3 and
  M2TD3 runs as references): Markdown and LaTeX tables with the paper's normalised scores and their IQM, figures;
- with ``--bridge SETTINGS``, ``bridge/``: the exact bridge (:mod:`paper_figures.bridge`) of every agent that has
  a tabular policy (all but the stacked ones; the radius ablation's agents in rows of their own) at every radius
  the psi grid resolves, with the psi-rectangular value;
- ``run.json``: the command, the commit and the wall time of the sweep (from the invocations ``sweep.json``
  records, or ``--command``, ``--commit``, ``--wall-seconds``), every invocation, its worker-seconds (summed
  from ``sweep.json``), the study's cost per method (training from each run's metrics, evaluation from
  ``sweep.json``), the runs of each report and the bridge's settings.

``python -m paper_figures.pendulum --rebuild DIR --out NEW --check`` rebuilds all of it from ``DIR/runs`` and
``DIR/run.json`` into ``NEW`` (the bridge solved again) and compares every file with ``DIR``'s, byte for byte.
The bridge's rows are kept per agent in ``bridge/agents/`` (named by the run, checked against its agent), so a
study extended by more seeds and archived again with ``--reuse-bridge DIR`` solves only the new agents.

Raw returns are compared, not the paper's normalised score: on Pendulum-v1 the normalisation's denominator
``|v_M2TD3 - v_TD3|`` can be small against the seeds' spread (the report flags it), and a difference of raw
returns needs no reference.
"""

from __future__ import annotations

import argparse
import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from tcmdp.deep.report.runs import collect_runs
from tcmdp.deep.report.scores import iqm, stratified_bootstrap_ci
from tcmdp.deep.train.rundir import DONE
from tcmdp.io import atomic_write_json, atomic_write_text, git_commit, portable_path, read_json
from tcmdp.markdown import markdown_table
from tcmdp.plotting import save_figure

PROTOCOLS = {
    "tc_worst": "TC worst case (paper's Table 1)",
    "static_worst": "static worst case (Table 2)",
    "static_average": "static average (Table 3)",
}
BASELINES = ("M2TD3", "RARL", "DR", "TD3")
ALPHA = 0.05  # the family-wise error rate of each protocol's comparisons (Holm)
BOOTSTRAP = 50_000  # resamples of the IQM intervals (rliable's default, which stratified_bootstrap_ci follows)
VERDICTS = ("better", "worse", "not resolved", "too few seeds")
ZERO = "tc_zero"  # scores' key of each run's zero-nature mean on the TC protocol's episodes (psi held at psi_0)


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
    if np.size(a) == 0 or np.size(b) == 0:
        raise ValueError(f"difference_ci needs scores on both sides, got {np.size(a)} and {np.size(b)}")
    diff, se, nu = _welch(a, b)
    if np.isnan(se):
        return diff, float("nan"), float("nan")
    if se == 0:
        return diff, diff, diff
    half = float(stats.t.ppf(0.5 + confidence / 2, nu) * se)
    return diff, diff - half, diff + half


def _welch(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """``(mean(a) - mean(b), se, nu)`` of :func:`difference_ci`'s formulas; ``se`` is NaN when a side has fewer than
    2 seeds, and ``nu`` NaN when ``se`` is 0 or NaN."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    diff = float(a.mean() - b.mean()) if a.size and b.size else float("nan")
    if a.size < 2 or b.size < 2:
        return diff, float("nan"), float("nan")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = float(np.sqrt(va + vb))
    nu = se**4 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1)) if se > 0 else float("nan")
    return diff, se, nu


def welch_p(a: Sequence[float], b: Sequence[float]) -> float:
    """The two-sided p-value of Welch's t-test of ``mean(a) = mean(b)``, ``2 P(T_nu > |d| / se)`` with the ``d``,
    ``se`` and ``nu`` of :func:`difference_ci`; NaN when a side has fewer than 2 seeds, 0 or 1 when neither side
    has any spread (the means then differ or not for certain)."""
    diff, se, nu = _welch(a, b)
    if np.isnan(se):
        return float("nan")
    if se == 0:
        return 0.0 if diff != 0 else 1.0
    return float(2 * stats.t.sf(abs(diff) / se, nu))


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjustment of ``m`` p-values, which holds the family-wise error rate at any level.

    With the finite p-values sorted, ``p_(1) <= ... <= p_(m)``, the adjusted ``p~_(i) = max_{j <= i} min(1,
    (m - j + 1) p_(j))``; a hypothesis is rejected at level alpha when ``p~ < alpha``. NaN p-values (too few
    seeds) stay NaN and do not count in ``m``.

    Parameters
    ----------
    pvalues : sequence of float
        One p-value per comparison of the family.

    Returns
    -------
    numpy.ndarray
        The adjusted p-values, in the order given.

    Examples
    --------
    >>> holm([0.01, 0.04, 0.03]).round(3).tolist()
    [0.03, 0.06, 0.06]
    """
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    finite = np.flatnonzero(np.isfinite(p))
    order = finite[np.argsort(p[finite], kind="stable")]
    m = order.size
    running = 0.0
    for i, k in enumerate(order):
        running = max(running, min(1.0, (m - i) * p[k]))
        out[k] = running
    return out


def probability_of_improvement(a: Sequence[float], b: Sequence[float]) -> float:
    """``P(X > Y) + P(X = Y) / 2`` for a seed ``X`` of ``a`` and one ``Y`` of ``b`` (the Mann-Whitney statistic
    ``U / (n_a n_b)``), the per-task probability of improvement of Agarwal et al. (2021)."""
    a, b = np.asarray(a, dtype=float)[:, None], np.asarray(b, dtype=float)[None, :]
    return float(np.mean((a > b) + 0.5 * (a == b)))


def verdict(diff: float, p_holm: float, alpha: float = ALPHA) -> str:
    """``better`` / ``worse`` when the Holm-adjusted p-value is below ``alpha`` (by the sign of the difference),
    ``not resolved`` otherwise, ``too few seeds`` when there is no test."""
    if np.isnan(p_holm):
        return "too few seeds"
    return ("better" if diff > 0 else "worse") if p_holm < alpha else "not resolved"


def scores_by_method(run_dirs: Sequence[Path]) -> tuple[dict[str, dict[str, list[float]]], list[str]]:
    """``{protocol: {method: per-seed mean returns}}`` from evaluated run directories, and the report's warnings."""
    runs, warnings = collect_runs(run_dirs)
    scores: dict[str, dict[str, list[float]]] = {p: {} for p in PROTOCOLS}
    for run in sorted(runs, key=lambda r: (r.label, r.seed)):
        for protocol in PROTOCOLS:
            if protocol in run.metrics:
                scores[protocol].setdefault(run.label, []).append(float(run.metrics[protocol]))
        zero = ((run.evals.get("tc_worst.json") or {}).get("natures") or {}).get("zero")
        if zero is not None:
            scores.setdefault(ZERO, {}).setdefault(run.label, []).append(float(zero["mean"]))
    return scores, warnings


def answer(scores: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """Per protocol: each method's mean, interval and IQM, and each TC method against each baseline."""
    out: dict[str, Any] = {}
    for protocol, by_method in ((p, scores[p]) for p in PROTOCOLS if p in scores):
        methods = {}
        for method, values in by_method.items():
            mean, low, high = mean_ci(values)
            if len(values) > 1:
                _, iqm_low, iqm_high = stratified_bootstrap_ci([values], iqm, n_boot=BOOTSTRAP)
            else:
                iqm_low = iqm_high = float("nan")
            methods[method] = {
                "n": len(values),
                "mean": mean,
                "low": low,
                "high": high,
                "iqm": float(iqm(values)),
                "iqm_low": float(iqm_low),
                "iqm_high": float(iqm_high),
            }
        comparisons = []
        for tc in (m for m in by_method if "TC-" in m):
            for base in (b for b in BASELINES if b in by_method):
                a, b = by_method[tc], by_method[base]
                diff, low, high = difference_ci(a, b)
                comparisons.append(
                    {
                        "tc": tc,
                        "baseline": base,
                        "diff": diff,
                        "low": low,
                        "high": high,
                        "p": welch_p(a, b),
                        "p_improvement": probability_of_improvement(a, b),
                    }
                )
        # Holm within the protocol: every TC-versus-baseline pair of it is one family.
        for c, adjusted in zip(comparisons, holm([c["p"] for c in comparisons])):
            c["p_holm"] = float(adjusted)
            c["verdict"] = verdict(c["diff"], c["p_holm"])
        counts = {v: sum(c["verdict"] == v for c in comparisons) for v in VERDICTS}
        out[protocol] = {"methods": methods, "comparisons": comparisons, "counts": counts}
    if "tc_worst" in out and "static_average" in scores:
        out["tc_worst"]["above_static_average"] = above_static_average(scores)
    if "tc_worst" in out and ZERO in scores:
        out["tc_worst"]["harm"] = nature_harm(scores)
    return out


def nature_harm(scores: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """What the worst nature takes off the static value of the TC protocol's own episodes, per method.

    Per run ``h = G_zero - G_worst >= 0``: the zero nature's mean (psi held at psi_0 on the same episodes) minus
    the TC worst case, the lowest mean over the natures, zero among them. ``h = 0`` means no nature played did
    better than leaving psi alone. Per method the mean of ``h`` over seeds with its 95% Student t interval
    (:func:`mean_ci`), and the runs with ``h = 0``; a method some of whose runs have no zero nature is left out
    and named.
    """
    methods, left_out = {}, []
    for method, worst in scores["tc_worst"].items():
        zero = scores[ZERO].get(method, [])
        if len(zero) != len(worst):
            left_out.append(method)  # some of its runs were evaluated without the zero nature
            continue
        h = np.asarray(zero) - np.asarray(worst)
        mean, low, high = mean_ci(h)
        methods[method] = {
            "n": int(h.size),
            "zero": float(np.mean(zero)),
            "worst": float(np.mean(worst)),
            "harm": mean,
            "low": low,
            "high": high,
            "unharmed": int(np.sum(h <= 0)),
        }
    unharmed = sum(m["unharmed"] for m in methods.values())
    runs = sum(m["n"] for m in methods.values())
    return {"methods": methods, "runs": runs, "unharmed": unharmed, "left_out": left_out}


def above_static_average(scores: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """How many runs score higher under the TC worst case than under their own static average (runs paired by
    their place in each method's seed order): a worst case should not beat the average over the grid, and when
    it does the TC protocol's random starts and slow nature, not nature's harm, set its number."""
    per_method = {
        m: int(sum(t > a for t, a in zip(tc, scores["static_average"][m], strict=True)))
        for m, tc in scores["tc_worst"].items()
        if len(scores["static_average"].get(m, [])) == len(tc)
    }
    runs = sum(len(scores["tc_worst"][m]) for m in per_method)
    return {"runs": runs, "above": sum(per_method.values()), "per_method": per_method}


def answer_markdown(result: dict[str, Any]) -> str:
    """The answer as Markdown: one table of methods and one of comparisons per protocol."""
    parts = ["# Pendulum-v1: the TC methods against M2TD3, RARL, DR and TD3\n"]
    for protocol, title in PROTOCOLS.items():
        if protocol not in result:
            continue
        res = result[protocol]
        parts.append(f"## {title}\n")
        rows = [
            [
                m,
                str(r["n"]),
                f"{r['mean']:.1f}",
                f"[{r['low']:.1f}, {r['high']:.1f}]",
                f"{r['iqm']:.1f}",
                "–" if np.isnan(r.get("iqm_low", np.nan)) else f"[{r['iqm_low']:.1f}, {r['iqm_high']:.1f}]",
            ]
            for m, r in sorted(res["methods"].items(), key=lambda kv: -kv[1]["mean"])
        ]
        header = ["method", "seeds", "mean return", "95% t CI of the mean", "IQM", "95% bootstrap CI of the IQM"]
        parts.append(markdown_table(header, rows))
        parts.append(
            f"\nIQM intervals: percentile intervals of the stratified bootstrap over seeds, {BOOTSTRAP:,} resamples "
            "(as rliable computes them); none for one seed.\n"
        )
        if "above_static_average" in res:
            above = res["above_static_average"]
            parts.append(
                f"\nIn {above['above']} of {above['runs']} runs the TC worst case is above the run's own static "
                "average (the static protocol's episodes at every grid point).\n"
            )
        if "harm" in res:
            parts.append(harm_markdown(res["harm"]))
        c = res["counts"]
        counted = ", ".join(f"{c[v]} {v}" for v in VERDICTS if c[v] or v != "too few seeds")
        parts.append(
            f"\nTC method vs baseline: {counted} of {sum(c.values())} pairs, by Welch's t-test with Holm's "
            f"adjustment over this protocol's {sum(c.values())} pairs (family-wise error {ALPHA:.0%}). The interval "
            "is the unadjusted 95% Welch interval of the difference of mean returns; P(TC > baseline) is the "
            "probability of improvement over pairs of seeds (Mann-Whitney U / (n m)).\n"
        )
        rows = [
            [
                x["tc"],
                x["baseline"],
                f"{x['diff']:+.1f}",
                f"[{x['low']:+.1f}, {x['high']:+.1f}]",
                f"{x['p_holm']:.3g}",
                f"{x['p_improvement']:.2f}",
                x["verdict"],
            ]
            for x in res["comparisons"]
        ]
        header = ["TC method", "baseline", "difference", "95% Welch CI", "Holm p", "P(TC > baseline)", "verdict"]
        parts.append(markdown_table(header, rows) + "\n")
    return "\n".join(parts)


def harm_markdown(harm: dict[str, Any]) -> str:
    """The table of :func:`nature_harm`: per method the zero nature's mean, the TC worst case and their gap."""
    rows = [
        [
            m,
            str(r["n"]),
            f"{r['zero']:.1f}",
            f"{r['worst']:.1f}",
            f"{r['harm']:.1f}",
            "–" if np.isnan(r["low"]) else f"[{r['low']:.1f}, {r['high']:.1f}]",
            str(r["unharmed"]),
        ]
        for m, r in sorted(harm["methods"].items(), key=lambda kv: -kv[1]["harm"])
    ]
    header = ["method", "seeds", "zero nature", "TC worst case", "harm", "95% t CI of the harm", "runs unharmed"]
    left_out = harm["left_out"]
    note = f"\nLeft out, some runs without the zero nature: {', '.join(left_out)}.\n" if left_out else ""
    return (
        "\nIs it a worst case? The zero nature holds psi at psi_0 on the TC protocol's own episodes, so its mean "
        "is the static value of those episodes, and the TC worst case (the lowest nature, zero among them) is "
        "never above it. The harm is the zero nature's mean minus the TC worst case, per run, averaged over "
        f"seeds; a run is unharmed when no nature beat leaving psi alone ({harm['unharmed']} of {harm['runs']} "
        "runs).\n\n" + markdown_table(header, rows) + "\n" + note
    )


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


def plot_profiles(scores: dict[str, dict[str, list[float]]]):
    """Performance profiles (Agarwal et al. 2021), one panel per protocol: for each return tau, the fraction of a
    method's seeds whose return exceeds tau; TC methods in red, TD3 in blue, the others in grey."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [p for p in PROTOCOLS if scores.get(p)]
    fig, axes = plt.subplots(1, len(shown), figsize=(5 * len(shown), 4.2), sharey=True, squeeze=False)
    for ax, protocol in zip(axes[0], shown):
        by_method = scores[protocol]
        every = np.concatenate([np.asarray(v, dtype=float) for v in by_method.values()])
        taus = np.linspace(every.min(), every.max(), 200)
        for method, values in sorted(by_method.items()):
            v = np.asarray(values, dtype=float)
            colour = "tab:red" if "TC-" in method else "tab:blue" if method == "TD3" else "tab:grey"
            style = ":" if method.startswith(("Oracle-", "Stacked-")) else "-"
            fraction = (v[None, :] > taus[:, None]).mean(axis=1)
            ax.step(taus, fraction, where="post", color=colour, linestyle=style, alpha=0.7, label=method)
        ax.set_title(PROTOCOLS[protocol], fontsize=10)
        ax.set_xlabel("return tau")
    axes[0][0].set_ylabel("fraction of seeds with return > tau")
    axes[0][-1].legend(fontsize=6, ncol=2, loc="upper right")
    fig.suptitle("Pendulum-v1 performance profiles (red: TC, blue: TD3, grey: the others; dotted: oracle, stacked)")
    fig.tight_layout()
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m paper_figures.pendulum", description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, nargs="?", help="the directory of 'tcmdp sweep pendulum --out DIR'")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--scores",
        type=Path,
        default=None,
        help="rebuild answer.md, answer.json and the figure from the per-seed scores of an earlier answer.json "
        "instead of a sweep (run.json and the reports are left as they are)",
    )
    parser.add_argument(
        "--rebuild",
        type=Path,
        default=None,
        help="rebuild everything but run.json from the archive DIR (its runs/ and run.json) into --out",
    )
    parser.add_argument("--check", action="store_true", help="with --rebuild: compare every file with DIR's, bytes")
    parser.add_argument("--command", default=None, help="the sweep's command line, recorded in run.json")
    parser.add_argument("--commit", default=None, help="the commit the sweep ran on (default: this checkout's)")
    parser.add_argument("--wall-seconds", type=float, default=None, help="the sweep's measured wall time")
    parser.add_argument(
        "--bridge",
        type=json.loads,
        default=None,
        metavar="JSON",
        help="also the exact bridge of every non-stacked agent, with these settings (e.g. '{\"n_psi\": 11}'; "
        "the defaults of python -m paper_figures.bridge otherwise), recorded in run.json",
    )
    parser.add_argument(
        "--reuse-bridge",
        type=Path,
        default=None,
        metavar="ARCHIVE",
        help="with a sweep directory: start from the bridge rows ARCHIVE kept (its bridge/agents/), so that only "
        "the agents it does not hold (by run name, agent and settings) are solved",
    )
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    args = parser.parse_args(argv)
    sources = [x for x in (args.sweep, args.scores, args.rebuild) if x is not None]
    if len(sources) != 1:
        parser.exit(2, "pendulum: error: give one of a sweep directory, --scores ANSWER_JSON or --rebuild DIR\n")
    if args.check and args.rebuild is None:
        parser.exit(2, "pendulum: error: --check goes with --rebuild\n")
    if args.reuse_bridge is not None and (args.sweep is None or args.bridge is None):
        parser.exit(2, "pendulum: error: --reuse-bridge goes with a sweep directory and --bridge\n")
    try:
        if args.scores is not None:
            saved = read_json(args.scores, "give the answer.json of an earlier run")
            return _write_answer(saved["scores"], saved.get("warnings", []), args.out)
        if args.rebuild is not None:
            made = rebuild(args.rebuild, args.out, args.progress)
            return _check(args.rebuild, args.out, made) if args.check else _print(made)
        archive_sweep(args.sweep, args.out, args)
        if args.reuse_bridge is not None:
            reuse_bridge(args.reuse_bridge, args.out)
        return _print([*rebuild(args.out, args.out, args.progress), args.out / "run.json"])
    except ValueError as exc:
        parser.exit(2, f"pendulum: error: {exc}\n")


def archive_sweep(sweep_dir: Path, out: Path, args: argparse.Namespace) -> dict:
    """Archive the finished runs of ``sweep_dir`` into ``out/runs`` (:mod:`tcmdp.deep.sweep.archive`) and write
    ``out/run.json``: the sweep's command, commit and wall time, its worker-seconds, the runs of each report,
    the bridge's settings and the warnings; returns that record."""
    from tcmdp.deep.sweep.archive import archive_runs, archive_state
    from tcmdp.deep.sweep.engine import count_tasks, read_state

    state = sweep_dir / "sweep.json"
    if not state.is_file():
        raise ValueError(f"{str(sweep_dir)!r} has no sweep.json (is it a 'tcmdp sweep' output?)")
    sweep = read_state(state, "run the sweep again to rewrite it")
    keys = sorted({t["run"] for t in sweep["tasks"].values() if t.get("run")})
    # A sweep stopped early: the runs it had not trained are named and left out.
    trained = [k for k in keys if (sweep_dir / "runs" / k / DONE).is_file()]
    main_runs = [k for k in trained if "=" not in k]
    untrained = [k for k in keys if "=" not in k and k not in trained]
    warnings = [f"not trained, left out: {', '.join(untrained)}"] if untrained else []
    archive_runs(trained, sweep_dir, out)
    worker_s = sum(t.get("wall_s") or 0.0 for t in sweep["tasks"].values())
    cost = study_cost(out / "runs", trained, sweep["tasks"])
    # The sweep records each invocation that ran tasks (command, commit, wall time); options override them.
    # Their command lines name the sweep folder as this machine has it: committed, they name it portably.
    invocations = [
        {**i, "command": portable_command(i.get("command"), sweep_dir)} for i in sweep.get("invocations") or []
    ]
    archive_state({**sweep, "invocations": invocations}, trained, out)
    walls = [i["wall_s"] for i in invocations if i.get("wall_s") is not None]
    record = {
        "command": args.command or (invocations[-1]["command"] if invocations else None),
        "commit": args.commit
        or (invocations[-1].get("commit") if invocations else None)
        or git_commit(Path(__file__).resolve().parents[1])["commit"],
        "wall_seconds": args.wall_seconds if args.wall_seconds is not None else (sum(walls) if walls else None),
        "invocations": invocations,
        "worker_seconds": worker_s,
        "cost": cost,
        "tasks": count_tasks(sweep["tasks"].values()),  # every wave's
        "runs": main_runs,
        "reports": report_runs(trained),
        "bridge": args.bridge,
        "warnings": warnings,
    }
    atomic_write_json(out / "run.json", record)
    return record


def reuse_bridge(archive: Path, out: Path) -> list[Path]:
    """Copy the bridge rows kept in ``archive/bridge/agents/`` into ``out/bridge/agents/``, over any file of the
    same name (the same run name and agent: rows of other settings). The bridge reads a kept file only for the
    same run name, agent and settings (:func:`paper_figures.bridge.runs_rows`), so the rows of agents trained
    since, or of other settings, are solved. Returns the files copied; ``ValueError`` when ``archive`` kept
    none."""
    files = sorted((Path(archive) / "bridge" / "agents").glob("*.json"))
    if not files:
        raise ValueError(f"--reuse-bridge: {str(archive)!r} has no bridge/agents/*.json (archive it with --bridge)")
    dest = Path(out) / "bridge" / "agents"
    dest.mkdir(parents=True, exist_ok=True)
    for path in files:
        shutil.copyfile(path, dest / path.name)
    return [dest / path.name for path in files]


def portable_command(command: str | None, sweep_dir: Path) -> str | None:
    """``command`` with every word that names ``sweep_dir`` (absolute or not) replaced by its
    :func:`~tcmdp.io.portable_path` from the current directory: ``--out /home/me/runs/pendulum`` becomes ``--out
    .../runs/pendulum``, ``--out runs/pendulum`` stays as it is."""
    if command is None:
        return None
    target = Path(sweep_dir).resolve()
    words = command.split(" ")
    return " ".join(portable_path(w, Path.cwd()) if w and Path(w).resolve() == target else w for w in words)


def study_cost(runs: Path, keys: Sequence[str], tasks: dict[str, dict]) -> dict[str, Any]:
    """What the study cost, in worker-seconds, per method and in all: each run's training from its metrics
    (:func:`~tcmdp.deep.train.metrics.training_seconds`, so a run trained by an earlier sweep and reused, or
    trained on from a shorter one, counts whole) and its evaluation from ``tasks`` (``sweep.json``'s records)."""
    from tcmdp.deep.train.metrics import training_seconds

    eval_s: dict[str, float] = {}  # run key -> the wall time of its evaluation tasks
    for t in tasks.values():
        if t.get("run") and t.get("kind") != "train":
            eval_s[t["run"]] = eval_s.get(t["run"], 0.0) + (t.get("wall_s") or 0.0)
    per_method: dict[str, dict[str, float]] = {}
    for key in keys:
        row = per_method.setdefault(key.split("/")[1], {"runs": 0, "train_s": 0.0, "eval_s": 0.0})
        row["runs"] += 1
        row["train_s"] += training_seconds(runs / key)
        row["eval_s"] += eval_s.get(key, 0.0)
    total = {k: sum(r[k] for r in per_method.values()) for k in ("runs", "train_s", "eval_s")}
    return {"per_method": dict(sorted(per_method.items())), "total": total}


def report_runs(keys: Sequence[str]) -> dict[str, list[str]]:
    """The runs of each report: ``report`` the main runs (no swept field in the key), ``report-FIELD-ablation``
    the runs of each swept field (``radius=...``) with the main grid's runs of the normalised scores'
    references (TD3, M2TD3), as the sweep's own reports borrow them."""
    from tcmdp.deep.sweep.grid_reports import REFERENCES

    main_runs = [k for k in keys if "=" not in k]
    reports = {"report": main_runs}
    for key in keys:
        for part in key.split("/"):
            if "=" in part:
                name = f"report-{part.partition('=')[0]}-ablation"
                reports.setdefault(name, [k for k in main_runs if k.split("/")[1] in REFERENCES])
                reports[name].append(key)
    return reports


def rebuild(archive: Path, out: Path, progress: bool = True, bridge: bool = True) -> list[Path]:
    """Everything the answer shows, from the archive ``archive`` (its ``runs/`` and ``run.json``) into ``out``:
    ``answer.*`` and ``profiles.*``, each report of ``run.json``'s ``reports`` and, when it records bridge
    settings, ``bridge/``. Into another folder, the archive's ``runs/`` and ``run.json`` are copied there first
    (the reports and the bridge name runs relative to the folder), and the bridge solves every agent again; into
    the archive, the bridge reads the rows it kept; ``bridge=False`` leaves the bridge out. Returns the files
    written."""
    from tcmdp.deep.report.api import build_report

    record = read_json(archive / "run.json", "it is written with the archive; archive the sweep again")
    if Path(out).resolve() != Path(archive).resolve():
        shutil.copytree(archive / "runs", out / "runs", dirs_exist_ok=True)
        shutil.copyfile(archive / "run.json", out / "run.json")
    runs = out / "runs"
    scores, warnings = scores_by_method([runs / k for k in record["runs"]])
    made = _answer_files(scores, [*record.get("warnings", []), *warnings], out)
    for name, keys in record["reports"].items():
        summary = build_report([runs / k for k in keys], out / name)
        made += [out / name / f for f in ("tables.md", "tables.tex", "summary.json")]
        made += [out / name / f for f in summary["figures"]]
    if bridge and record.get("bridge") is not None:
        made += _bridge(runs, bridged_runs(record), out / "bridge", record["bridge"], progress)
    return made


def bridged_runs(record: dict[str, Any]) -> list[str]:
    """The archived runs the bridge solves: the main report's of ``record`` (``run.json``), then the radius
    ablation's (the bridge labels an agent by its training radius, so they are rows of their own; an ablation of
    another field would merge into its method's rows), once each, but the stacked ones, whose agents have no
    tabular policy."""
    from tcmdp.deep.methods import METHODS

    reports = [record["reports"]["report"], record["reports"].get("report-radius-ablation", [])]
    keys = dict.fromkeys(k for keys in reports for k in keys)
    return [k for k in keys if METHODS[k.split("/")[1]].variant != "stacked"]


def _bridge(runs: Path, keys: Sequence[str], out: Path, options: dict, progress: bool) -> list[Path]:
    """The exact bridge (:func:`paper_figures.bridge.run_bridge`, ``options`` over its defaults) of the archived
    runs ``keys``, named inside the archive."""
    from paper_figures.bridge import run_bridge

    return run_bridge([runs / k for k in keys], out, progress, root=runs.parent, **options)


def _check(archive: Path, out: Path, made: list[Path]) -> int:
    """Compare each rebuilt file with the archive's: 0 when every one is byte for byte the same."""

    def same(path: Path) -> bool:
        kept = archive / path.relative_to(out)
        return kept.is_file() and kept.read_bytes() == path.read_bytes()

    differ = [p for p in made if not same(p)]
    for path in differ:
        print(f"differs: {path.relative_to(out)}")
    print(f"{len(made) - len(differ)} of {len(made)} rebuilt files are byte for byte the archive's")
    return 1 if differ else 0


def _print(paths: list[Path]) -> int:
    for path in paths:
        print(path)
    return 0


def _answer_files(scores: dict[str, dict[str, list[float]]], warnings: list[str], out: Path) -> list[Path]:
    """Write ``answer.json``, ``answer.md`` and the figure under ``out``; returns their paths."""
    result = answer(scores)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "answer.json", {"scores": scores, "answer": result, "warnings": warnings})
    atomic_write_text(out / "answer.md", answer_markdown(result))
    figures = [*save_figure(plot_answer(result), out / "answer"), *save_figure(plot_profiles(scores), out / "profiles")]
    return [out / "answer.md", out / "answer.json", *figures]


def _write_answer(scores: dict[str, dict[str, list[float]]], warnings: list[str], out: Path) -> int:
    return _print(_answer_files(scores, warnings, out))


if __name__ == "__main__":
    raise SystemExit(main())
