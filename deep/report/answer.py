"""A study's answer: do the TC methods beat M2TD3, RARL, DR and TD3, per protocol, with intervals.

From evaluated run directories (:func:`scores_by_method`), per protocol (TC worst case, static worst case, static
average: the paper's Tables 1-3): each method's mean return over seeds with a 95% Student t interval of the mean,
its IQM with a stratified bootstrap interval (:data:`BOOTSTRAP` resamples), and every TC method against each
baseline: the difference of mean returns with its unadjusted 95% Welch interval, Welch's two-sided p-value adjusted
by Holm's method over the protocol's pairs (read as ``better`` or ``worse`` when the adjusted p is below 0.05,
``not resolved`` otherwise, ``too few seeds`` when a side has one seed) and the probability of improvement over
pairs of seeds (:mod:`tcmdp.deep.report.stats`); under the TC worst case, the runs above their own static average
and each method's harm, the zero nature's mean minus the TC worst case (:func:`nature_harm`).

:func:`write_answer` writes ``answer.json``, ``answer.md``, the means' figure and the performance profiles.
Raw returns are compared, not the paper's normalised score: the normalisation's denominator
``|v_M2TD3 - v_TD3|`` can be small against the seeds' spread (the report flags it), and a difference of raw
returns needs no reference.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tcmdp.deep.report.runs import collect_runs
from tcmdp.deep.report.scores import iqm, stratified_bootstrap_ci
from tcmdp.deep.report.stats import ALPHA, difference_ci, holm, mean_ci, probability_of_improvement, verdict, welch_p
from tcmdp.io import atomic_write_json, atomic_write_text
from tcmdp.markdown import markdown_table
from tcmdp.plotting import save_figure

PROTOCOL_TITLES = {
    "tc_worst": "TC worst case (paper's Table 1)",
    "static_worst": "static worst case (Table 2)",
    "static_average": "static average (Table 3)",
}
BASELINES = ("M2TD3", "RARL", "DR", "TD3")
BOOTSTRAP = 50_000  # resamples of the IQM intervals (rliable's default, which stratified_bootstrap_ci follows)
VERDICTS = ("better", "worse", "not resolved", "too few seeds")
ZERO = "tc_zero"  # scores' key of each run's zero-nature mean on the TC protocol's episodes (psi held at psi_0)


def scores_by_method(run_dirs: Sequence[Path]) -> tuple[dict[str, dict[str, list[float]]], list[str]]:
    """``{protocol: {method: per-seed mean returns}}`` from evaluated run directories, and the report's warnings."""
    runs, warnings = collect_runs(run_dirs)
    scores: dict[str, dict[str, list[float]]] = {p: {} for p in PROTOCOL_TITLES}
    for run in sorted(runs, key=lambda r: (r.label, r.seed)):
        for protocol in PROTOCOL_TITLES:
            if protocol in run.metrics:
                scores[protocol].setdefault(run.label, []).append(float(run.metrics[protocol]))
        zero = ((run.evals.get("tc_worst.json") or {}).get("natures") or {}).get("zero")
        if zero is not None:
            scores.setdefault(ZERO, {}).setdefault(run.label, []).append(float(zero["mean"]))
    return scores, warnings


def answer(scores: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """Per protocol: each method's mean, interval and IQM, and each TC method against each baseline."""
    out: dict[str, Any] = {}
    for protocol, by_method in ((p, scores[p]) for p in PROTOCOL_TITLES if p in scores):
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


def answer_markdown(result: dict[str, Any], env: str) -> str:
    """The answer on ``env`` as Markdown: one table of methods and one of comparisons per protocol."""
    parts = [f"# {env}: the TC methods against M2TD3, RARL, DR and TD3\n"]
    for protocol, title in PROTOCOL_TITLES.items():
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


def plot_answer(result: dict[str, Any], env: str):
    """One panel per protocol: each method's mean return with its 95% interval, TC methods in one colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [p for p in PROTOCOL_TITLES if p in result]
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
        ax.set_title(PROTOCOL_TITLES[protocol], fontsize=10)
        ax.set_xlabel("mean return over seeds")
    fig.suptitle(f"{env} (red: TC methods, grey: M2TD3, RARL, DR; 95% t intervals)")
    fig.tight_layout()
    return fig


def plot_profiles(scores: dict[str, dict[str, list[float]]], env: str):
    """Performance profiles (Agarwal et al. 2021), one panel per protocol: for each return tau, the fraction of a
    method's seeds whose return exceeds tau; TC methods in red, TD3 in blue, the others in grey."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [p for p in PROTOCOL_TITLES if scores.get(p)]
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
        ax.set_title(PROTOCOL_TITLES[protocol], fontsize=10)
        ax.set_xlabel("return tau")
    axes[0][0].set_ylabel("fraction of seeds with return > tau")
    axes[0][-1].legend(fontsize=6, ncol=2, loc="upper right")
    fig.suptitle(f"{env} performance profiles (red: TC, blue: TD3, grey: the others; dotted: oracle, stacked)")
    fig.tight_layout()
    return fig


def write_answer(scores: dict[str, dict[str, list[float]]], warnings: list[str], out: Path, env: str) -> list[Path]:
    """Write ``answer.json``, ``answer.md`` and the figure under ``out``; returns their paths."""
    result = answer(scores)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "answer.json", {"scores": scores, "answer": result, "warnings": warnings})
    atomic_write_text(out / "answer.md", answer_markdown(result, env))
    figures = [
        *save_figure(plot_answer(result, env), out / "answer"),
        *save_figure(plot_profiles(scores, env), out / "profiles"),
    ]
    return [out / "answer.md", out / "answer.json", *figures]
