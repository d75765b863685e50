"""Is the TC worst case a worst case? Each nature of the protocol against the exact TC nature, on Pendulum-v1.

    tcmdp train --env Pendulum-v1 --method TD3 --seed 0 --steps 15000 --learning-starts 1000 --out runs/wc/TD3-s0
    ...                                                   # the same for each method and seed to check
    python benchmarks/worst_case_check.py runs/wc/* --out runs/wc-check --episodes 20 --adversary-steps 30000

For every trained agent the TC worst-case protocol (:func:`tcmdp.deep.evaluation.tc_worst.evaluate_tc_worst`)
plays, on the same evaluation episodes (seeds ``seed + 10_000 + e``), its natures at one radius (``--natures``
among the learned adversary, trained until its held-out score stops falling or to the cap, the planning, horizon
and search natures), the exact TC
nature of the discretised pendulum (:class:`tcmdp.bridge.exact_nature.ExactNature`, 200-step solution) and the
zero nature (psi fixed at psi_0). The episodes are shared, so each nature's gap to the exact one is a paired
difference: its mean over episodes with a Student t interval at the Bonferroni level ``1 - 0.05 / m`` for the
``m`` comparisons (each nature and the protocol's worst case, the lowest of them and zero, per agent),
simultaneous over all of them; and the fraction of the exact nature's harm (zero minus exact) the protocol's
worst case finds. A nature is *as harmful as the exact
one* when that interval reaches 0 or below; otherwise it is less harmful by the gap's lower bound at least.

Per agent the run's results (``OUT/<name>/tc_worst.json``, resumable) stay under ``--out``; the record
(``benchmarks/results/worst_case_check.json``: commit, machine, threads, every episode's return) and
``docs/worst_case_check.md`` (the table, and a figure under ``docs/figures/``) are rewritten.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import records
import torch
from scipy import stats

from tcmdp import Ball
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS, UNITS
from tcmdp.bridge.exact_nature import ExactNature
from tcmdp.bridge.policy import agent_tabular_policy, to_gym_return
from tcmdp.deep.agents import TD3Config
from tcmdp.deep.evaluation.natures import ZeroNature
from tcmdp.deep.evaluation.policy import rowwise_policy
from tcmdp.deep.evaluation.tc_worst import AdversaryConfig, evaluate_tc_worst
from tcmdp.deep.report.stats import mean_ci
from tcmdp.deep.train.checkpoint import load_run_agent
from tcmdp.io import atomic_write_text
from tcmdp.plotting import save_figure
from tcmdp.theory import PendulumConfig, make_pendulum

DOC = records.ROOT / "docs" / "worst_case_check.md"
FIGURE = records.ROOT / "docs" / "figures" / "worst_case_check"
OURS = ("learned", "planning", "horizon", "search")  # the protocol's natures that --natures chooses among


def run_label(run_dir: Path) -> str:
    """``TD3-s0`` for a run directory ``.../TD3/seed-0`` (a sweep's), else the directory's name."""
    if run_dir.name.startswith("seed-"):
        return f"{run_dir.parent.name}-s{run_dir.name[5:]}"
    return run_dir.name


def check_run(run_dir: Path, out: Path, ball: Ball, args: argparse.Namespace, mdp) -> dict:
    """Every nature's returns for one run's latest agent, and what each cost (resumes from ``out``)."""
    agent, agent_id = load_run_agent(run_dir)
    label = run_label(run_dir)
    cfg = AdversaryConfig(
        steps=args.adversary_steps,
        radius=ball.radius,
        units=ball.units,
        eval_episodes=args.episodes,
        seed=args.seed,
        td3=TD3Config(learning_starts=args.adversary_learning_starts),
        natures=args.natures,
    )
    start = time.perf_counter()
    exact = ExactNature(mdp, ball, agent_tabular_policy(agent, mdp, str(run_dir)))  # the agent as loaded above
    result = evaluate_tc_worst(
        "Pendulum-v1",
        agent.method.variant,
        rowwise_policy(agent.core.actor),
        out / label / "tc_worst.json",
        cfg,
        progress=args.progress,
        agent=agent_id,
        natures=(exact, ZeroNature(mdp.space.d)),
    )
    names = (*args.natures, "exact", "zero")
    return {
        "run": label,
        "method": agent.method.name,
        "agent": agent_id,
        "returns": {name: result["natures"][name]["returns"] for name in names},
        "cost": {name: result["natures"][name].get("cost", {}) for name in names},
        "stop_step": result.get("stop_step"),
        "stop_reason": result.get("stop_reason"),
        "held_out_scorings": len(result.get("held_out", [])),
        "exact_model_value_gym": to_gym_return(mdp, exact.start_value("mean"), exact.horizon),
        "seconds": time.perf_counter() - start,
    }


def protocol(row: dict, ours: tuple[str, ...]) -> str:
    """The nature the protocol's worst case takes for this agent: the lowest mean among ours and zero."""
    return min((*ours, "zero"), key=lambda n: np.mean(row["returns"][n]))


def gaps(rows: list[dict], ours: tuple[str, ...], confidence: float = 0.95) -> list[dict]:
    """Each of our natures' paired gap to the exact nature, and the protocol's worst case's (the lowest of them),
    with Bonferroni-corrected t intervals over all of them."""
    m = len(rows) * (len(ours) + 1)
    level = 1 - (1 - confidence) / m
    out = []
    for row in rows:
        exact = np.asarray(row["returns"]["exact"])
        for name in (*ours, "protocol"):
            played = protocol(row, ours) if name == "protocol" else name
            d = np.asarray(row["returns"][played]) - exact
            mean, low, high = mean_ci(d, level)
            out.append(
                {
                    "run": row["run"],
                    "nature": name,
                    "gap": mean,
                    "low": low,
                    "high": high,
                    "as_harmful": bool(low <= 0),
                    # One-sided p of "ours is less harmful" (d > 0), for a reader who prefers a test to an interval.
                    "p_less_harmful": float(stats.ttest_1samp(d, 0.0, alternative="greater").pvalue),
                }
            )
    return out


def harm_fraction(row: dict, ours: tuple[str, ...]) -> float:
    """The fraction of the exact nature's harm the protocol's worst case finds: (zero - worst) / (zero - exact)."""
    zero = np.mean(row["returns"]["zero"])
    return float((zero - np.mean(row["returns"][protocol(row, ours)])) / (zero - np.mean(row["returns"]["exact"])))


def markdown(rows: list[dict], gap_rows: list[dict], ball: Ball, args: argparse.Namespace, confidence: float) -> str:
    """The page: per agent each nature's mean with its 95% t interval, the gaps, the costs."""
    m = len(gap_rows)
    ours = tuple(args.natures)
    names = (*ours, "exact", "zero")
    gap_cols = [f"{n} - exact" for n in (*ours, "protocol")]
    header = ["agent", *names, *gap_cols, "harm found"] + (["adversary steps"] if "learned" in ours else [])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    by_run = {(g["run"], g["nature"]): g for g in gap_rows}
    for row in rows:
        cells = []
        for name in names:
            mean, low, high = mean_ci(row["returns"][name], confidence)
            cells.append(f"{mean:.0f} [{low:.0f}, {high:.0f}]")
        for name in (*ours, "protocol"):
            g = by_run[(row["run"], name)]
            mark = "" if g["as_harmful"] else " (less harmful)"
            cells.append(f"{g['gap']:+.0f} [{g['low']:+.0f}, {g['high']:+.0f}]{mark}")
        cells.append(f"{harm_fraction(row, ours):.0%}")
        if "learned" in ours:
            cells.append(f"{row['stop_step']} ({row['stop_reason']})")
        lines.append(f"| {row['run']} | " + " | ".join(cells) + " |")
    passed = sum(g["as_harmful"] for g in gap_rows)
    fractions = [harm_fraction(r, ours) for r in rows]
    protocol_passed = sum(g["as_harmful"] for g in gap_rows if g["nature"] == "protocol")
    command = " ".join(["python benchmarks/worst_case_check.py", *(str(records.portable(a)) for a in sys.argv[1:])])
    sims = {n: np.mean([r["cost"][n].get("sim_steps_per_step", 0.0) for r in rows]) for n in ours if n != "learned"}
    if "learned" in ours:
        trained = [r["stop_step"] for r in rows]
        learned = (
            f"The learned adversary trained {min(trained)} to {max(trained)} steps (cap {args.adversary_steps}; it is "
            "scored every 1000 steps on 5 held-out episodes and stops when 10 scorings in a row fall by under 1%). "
        )
    else:
        learned = "The learned adversary was not played in this check (`--natures`): it trains for each agent. "
    return "\n".join(
        [
            "# Is the TC worst case a worst case?",
            "",
            f"Pendulum-v1, L = {ball.radius:g} {ball.units} (L-inf), {args.episodes} evaluation episodes per nature, "
            "the same episodes (seeds) for every nature. Returns are episodic (higher is better for the agent, so "
            "the more harmful nature has the lower number). A nature's column is its mean return with a "
            f"{confidence:.0%} Student t interval over episodes; a gap is the mean paired difference to the exact "
            f"nature with a t interval at the Bonferroni level 1 - {1 - confidence:.2f}/{m} for the {m} gaps, "
            "simultaneous over the table. *Less harmful* marks a gap whose interval lies above 0.",
            "",
            "\n".join(lines),
            "",
            f"Our natures were as harmful as the exact nature in {passed} of {m} comparisons; the protocol's worst "
            f"case (the lowest of {', '.join(ours)} and zero) in {protocol_passed} of {len(rows)}, and it found "
            f"{min(fractions):.0%} to {max(fractions):.0%} of the exact nature's harm (*harm found*: zero minus the "
            "worst case, over zero minus exact; above 100% the gym-env play of the exact nature, exact on the "
            "discretised model, was beaten). "
            + learned
            + "Simulator steps per episode step: "
            + ", ".join(f"{n} {v:.0f}" for n, v in sims.items())
            + ". The same check at the study's own radius, where this psi grid cannot resolve L, is "
            "[the exact yardstick](exact_yardstick.md).",
            "",
            "![each nature's mean return per agent](figures/worst_case_check.png)",
            "",
            f"Generated by `{command}` at commit {str(records.commit()['commit'])[:12]} on {records.machine()['cpu']}.",
            "",
        ]
    )


def plot(rows: list[dict], confidence: float):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.0))
    names = [n for n in rows[0]["returns"]]
    width = 0.8 / len(names)
    for k, name in enumerate(names):
        stats_ = [mean_ci(r["returns"][name], confidence) for r in rows]
        x = np.arange(len(rows)) + (k - (len(names) - 1) / 2) * width
        means = np.array([s[0] for s in stats_])
        err = np.array([[s[0] - s[1], s[2] - s[0]] for s in stats_]).T
        ax.bar(x, means, width, yerr=err, capsize=2, label=name)
    ax.set_xticks(np.arange(len(rows)), [r["run"] for r in rows], rotation=20, fontsize=8)
    ax.set_ylabel(f"episodic return (mean, {confidence:.0%} t interval)")
    ax.set_title("Pendulum-v1: each nature against each agent (lower is more harmful)")
    ax.legend(fontsize=8, ncol=len(names), loc="upper center", bbox_to_anchor=(0.5, -0.2), frameon=False)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="Pendulum-v1 run directories (tcmdp train)")
    parser.add_argument("--out", type=Path, required=True, help="where each run's protocol results go")
    parser.add_argument("--radius", type=float, default=DEFAULT_RADIUS, help=f"L (default {DEFAULT_RADIUS})")
    parser.add_argument("--units", choices=UNITS, default=DEFAULT_UNITS, help=f"units of L (default {DEFAULT_UNITS})")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes per nature (default 20)")
    parser.add_argument("--adversary-steps", type=int, default=30_000, help="the learned adversary's cap")
    parser.add_argument("--adversary-learning-starts", type=int, default=1000, help="its random steps first")
    parser.add_argument("--seed", type=int, default=0, help="the protocol's seed")
    parser.add_argument(
        "--natures", default=",".join(OURS), help=f"our natures to check, among {','.join(OURS)} (default all)"
    )
    parser.add_argument("--n-psi", type=int, default=11, help="the exact model's psi grid points per dimension")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--no-doc", action="store_true", help="do not rewrite docs/worst_case_check.md")
    parser.add_argument("--record-dir", default=None, help="where the JSON record goes (default benchmarks/results)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    confidence = 0.95
    args.natures = tuple(n.strip() for n in args.natures.split(",") if n.strip())
    if not args.natures or any(n not in OURS for n in args.natures):
        parser.error(f"--natures must name natures among {list(OURS)}, got {args.natures!r}")
    try:
        ball = Ball(args.radius, units=args.units)
        mdp = make_pendulum(PendulumConfig(n_theta=25, n_thdot=25, n_torque=9, n_psi=args.n_psi))
        rows = [check_run(run, args.out, ball, args, mdp) for run in args.runs]
    except ValueError as exc:
        parser.exit(2, f"worst_case_check: error: {exc}\n")
    gap_rows = gaps(rows, args.natures, confidence)
    text = markdown(rows, gap_rows, ball, args, confidence)
    print(text)
    if not args.no_doc:
        atomic_write_text(DOC, text)
        save_figure(plot(rows, confidence), FIGURE)
    found = float(np.mean([harm_fraction(r, args.natures) >= 0.95 for r in rows]))
    records.write_record(
        "worst_case_check",
        args=vars(args),
        threads={"torch": 1},
        rounds={"runs": rows, "gaps": gap_rows},
        targets=[
            records.target(
                f"agents where the TC worst case finds >= 95% of the exact harm, L = {ball.radius:g}",
                measured=found,
                per_round=[found],
                op=">=",
                goal=1.0,
                fmt="percent",
            )
        ],
        unit="episodic return",
        out=args.record_dir,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
