"""Where does training flatten? Each method's training budget on one env, measured on held-out episodes.

    tcmdp sweep pendulum-budget --out runs/budget      # 12 methods x 3 seeds x 20k steps, an agent every 1000
    python benchmarks/training_budget.py runs/budget --out runs/budget-scores
    tcmdp sweep hopper-budget --out runs/hopper        # 6 methods x seed 0 x 200k steps, an agent every 20k
    python benchmarks/training_budget.py runs/hopper --env Hopper-v5 --out runs/hopper-scores

Every kept agent (``agents/agent-STEP.pt``) is scored on the same held-out episodes: the static protocol on a
grid of ``--grid`` points per dimension of the env's Psi with ``--episodes`` episodes per point, from seed
``--seed`` (training seeds are 0-9: these episodes are none of them), with the deterministic actor. A method's
curve is the mean of its seeds' scores at each step.

The rule (:func:`flat_budget`): the *final window* is the mean of the curve's last ``--window`` scorings; the
tolerance is ``--tolerance`` (a fraction) of the curve's rise, final window minus first scoring. The budget is
the first step from which every later scoring stays within the tolerance of the final window. The curve is
*flat* when the budget falls at or before three quarters of the measured steps, so that at least the last
quarter of training is within the tolerance; otherwise the method has not flattened within the measured steps
and its budget is unknown (at least the measured steps).

Per run the scores stay under ``--out`` (one static-protocol file per agent, resumable); the record
(``benchmarks/results/ENV_budget.json``, ENV the env's name in lower case without its version, e.g.
``pendulum_budget.json``: commit, machine, threads, every agent's score) and ``docs/ENV_budget.md`` (the table,
and a figure under ``docs/figures/``) are rewritten.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import records
import torch
from tqdm import tqdm

from tcmdp import param_space
from tcmdp.deep.evaluation.policy import rowwise_policy
from tcmdp.deep.evaluation.static import evaluate_static
from tcmdp.deep.methods import METHODS
from tcmdp.deep.train.checkpoint import agent_steps, load_run_agent
from tcmdp.deep.train.config import TrainConfig
from tcmdp.deep.train.metrics import training_seconds
from tcmdp.deep.train.rundir import DONE
from tcmdp.io import atomic_write_text
from tcmdp.plotting import save_figure


def record_name(env: str) -> str:
    """The record's and the page's name: ``Hopper-v5`` -> ``hopper_budget``."""
    return f"{env.split('-')[0].lower()}_budget"


def score_agent(run_dir: Path, step: int, out: Path, args: argparse.Namespace) -> float:
    """The held-out score of the run's agent at ``step``: its static average over the grid (resumes from
    ``out``, which holds the static protocol's file)."""
    agent, agent_id = load_run_agent(run_dir, step)
    result = evaluate_static(
        args.env,
        agent.method.variant,
        rowwise_policy(agent.core.actor),
        out,
        grid_size=args.grid,
        episodes=args.episodes,
        n_envs=args.grid ** param_space(args.env).d,
        seed=args.seed,
        progress=False,
        threads=1,
        agent=agent_id,
    )
    return float(result["average"])


def flat_budget(steps: list[int], curve: list[float], window: int, tolerance: float) -> dict:
    """The budget at which ``curve`` (scores at ``steps``) is flat.

    With the final window ``F = mean(curve[-window:])`` and the tolerance ``tol = tolerance * |F - curve[0]|``,
    the budget is the smallest ``steps[i]`` with ``|curve[j] - F| <= tol`` for every ``j >= i``; the curve is
    flat when that budget is at most ``0.75 * steps[-1]`` (the last quarter within ``tol``).

    Parameters
    ----------
    steps
        The training steps of the scorings, increasing.
    curve
        The score at each step.
    window
        Scorings in the final window.
    tolerance
        The tolerance as a fraction of the curve's rise.

    Returns
    -------
    dict
        ``budget`` (a step), ``flat``, ``final`` (F), ``tol``, ``rise`` (F - first scoring).
    """
    if len(steps) != len(curve) or len(steps) < window + 1:
        raise ValueError(f"steps needs more than window={window} scorings, got {len(steps)} (and {len(curve)} scores)")
    values = np.asarray(curve, dtype=float)
    final = float(values[-window:].mean())
    rise = final - float(values[0])
    tol = tolerance * abs(rise)
    inside = np.abs(values - final) <= tol
    # The first index from which every later scoring is inside the tolerance band.
    outside = np.flatnonzero(~inside)
    first = 0 if len(outside) == 0 else int(outside[-1]) + 1
    budget = int(steps[min(first, len(steps) - 1)])
    return {"budget": budget, "flat": budget <= 0.75 * steps[-1], "final": final, "tol": tol, "rise": rise}


def collect(runs: Path, out: Path, args: argparse.Namespace) -> tuple[list[dict], TrainConfig | None]:
    """Every run's scores, ``[{method, seed, steps, scores}]`` (runs of ``runs/runs/ENV/METHOD/seed-S``), and the
    first run's config (``None`` when there is no finished run)."""
    found = []
    for method in METHODS:
        for run_dir in sorted((runs / "runs" / args.env / method).glob("seed-*"), key=lambda p: int(p.name[5:])):
            if not (run_dir / DONE).is_file():
                continue  # a run still training (or stopped) is left out
            cfg = TrainConfig.from_json(run_dir / "config.json", device="cpu")
            found.append({"method": method, "seed": cfg.seed, "run_dir": run_dir, "steps": agent_steps(run_dir)})
    total = sum(len(r["steps"]) for r in found)
    bar = tqdm(total=total, desc="held-out scores", unit="agent", disable=not args.progress)
    rows = []
    with bar:
        for run in found:
            scores = []
            for step in run["steps"]:
                path = out / run["method"] / f"seed-{run['seed']}" / f"agent-{step}.json"
                scores.append(score_agent(run["run_dir"], step, path, args))
                bar.update()
            seconds = training_seconds(run["run_dir"])
            rows.append(
                {
                    "method": run["method"],
                    "seed": run["seed"],
                    "steps": run["steps"],
                    "scores": scores,
                    "train_s": seconds,
                }
            )
    return rows, (TrainConfig.from_json(found[0]["run_dir"] / "config.json", device="cpu") if found else None)


def per_method(rows: list[dict], args: argparse.Namespace) -> list[dict]:
    """Each method's seed-mean curve and its :func:`flat_budget`; seeds must share their steps."""
    out = []
    for method in METHODS:
        mine = [r for r in rows if r["method"] == method]
        if not mine:
            continue
        steps = mine[0]["steps"]
        if any(r["steps"] != steps for r in mine):
            raise ValueError(f"the seeds of {method} kept agents at different steps: {[r['steps'] for r in mine]}")
        curve = np.mean([r["scores"] for r in mine], axis=0).tolist()
        seeds = [flat_budget(steps, r["scores"], args.window, args.tolerance) for r in mine]
        result = flat_budget(steps, curve, args.window, args.tolerance)
        out.append(
            {
                "method": method,
                "seeds": [r["seed"] for r in mine],
                "steps": steps,
                "curve": curve,
                **result,
                "seed_budgets": [s["budget"] for s in seeds],
                "seeds_flat": sum(s["flat"] for s in seeds),
            }
        )
    return out


def markdown(methods: list[dict], args: argparse.Namespace, cfg: TrainConfig, seconds: float, trained: float) -> str:
    lines = [
        "| method | seeds | measured | first scoring | final window | tolerance | budget | flat | seeds flat (their "
        "budgets) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        budgets = ", ".join(f"{b // 1000}k" for b in m["seed_budgets"])
        lines.append(
            f"| {m['method']} | {len(m['seeds'])} | {m['steps'][-1] // 1000}k | {m['curve'][0]:.0f} | "
            f"{m['final']:.0f} | {m['tol']:.0f} | {m['budget'] // 1000}k | {'yes' if m['flat'] else 'no'} | "
            f"{m['seeds_flat']} of {len(m['seeds'])} ({budgets}) |"
        )
    not_flat = [f"{m['method']} within {m['steps'][-1] // 1000}k" for m in methods if not m["flat"]]
    verdict = (
        "Every method is flat within the steps it was measured at."
        if not not_flat
        else f"{len(methods) - len(not_flat)} of {len(methods)} methods are flat; not flat: {', '.join(not_flat)}."
    )
    command = " ".join(["python benchmarks/training_budget.py", *(str(records.portable(a)) for a in sys.argv[1:])])
    space = param_space(args.env)
    grid = "x".join([str(args.grid)] * space.d)
    return "\n".join(
        [
            f"# Where does training flatten on {args.env}?",
            "",
            f"Each kept agent (every {cfg.checkpoint_every} steps; radius {cfg.radius:g} {cfg.radius_units}, "
            f"learning_starts {cfg.td3.learning_starts}) scored by its static average over a {grid} grid of "
            f"({', '.join(space.names)}) x "
            f"{args.episodes} episodes from seed {args.seed}, the same held-out episodes for every agent. A "
            "method's curve is the mean over its seeds. The final window is the mean of its last "
            f"{args.window} scorings; the tolerance is {args.tolerance:.0%} of the curve's rise (final window "
            "minus first scoring). The budget is the first step from which every scoring stays within the "
            "tolerance of the final window; the curve is flat when that is at or before three quarters of the "
            "measured steps. Per seed, the same rule on that seed's own curve.",
            "",
            "\n".join(lines),
            "",
            verdict,
            "",
            "![each method's held-out curve, its seeds, the tolerance band, the budget]"
            f"(figures/{record_name(args.env)}.png)",
            "",
            f"Training took {trained:.0f} worker-seconds (each run's logged steps over its steps per second, "
            f"summed); scoring {seconds:.0f} s on one thread.",
            "",
            f"Generated by `{command}` at commit {str(records.commit()['commit'])[:12]} on {records.machine()['cpu']}.",
            "",
        ]
    )


def plot(rows: list[dict], methods: list[dict]):
    import matplotlib.pyplot as plt

    cols = 4
    fig, axes = plt.subplots(math.ceil(len(methods) / cols), cols, figsize=(12, 2.4 * math.ceil(len(methods) / cols)))
    for ax, m in zip(np.ravel(axes), methods, strict=False):
        steps = np.asarray(m["steps"]) / 1000
        for r in rows:
            if r["method"] == m["method"]:
                ax.plot(steps, r["scores"], color="0.7", lw=0.8)
        ax.plot(steps, m["curve"], color="C0", lw=1.8)
        ax.axhspan(m["final"] - m["tol"], m["final"] + m["tol"], color="C2", alpha=0.2, lw=0)
        ax.axvline(m["budget"] / 1000, color="C3" if not m["flat"] else "k", ls="--", lw=1)
        ax.set_title(f"{m['method']}: {m['budget'] // 1000}k{'' if m['flat'] else ' (not flat)'}", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in np.ravel(axes)[len(methods) :]:
        ax.axis("off")
    fig.supxlabel("training steps (thousands)", fontsize=9)
    fig.supylabel("held-out static average", fontsize=9)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, help="the sweep directory (e.g. of the pendulum-budget preset)")
    parser.add_argument("--env", default="Pendulum-v1", help="the env whose runs are scored (default Pendulum-v1)")
    parser.add_argument("--out", type=Path, required=True, help="where each agent's held-out score goes")
    parser.add_argument("--grid", type=int, default=3, help="held-out grid points per dimension (default 3)")
    parser.add_argument("--episodes", type=int, default=2, help="held-out episodes per grid point (default 2)")
    parser.add_argument("--seed", type=int, default=100_000, help="the held-out episodes' first seed")
    parser.add_argument("--window", type=int, default=3, help="scorings in the final window (default 3)")
    parser.add_argument("--tolerance", type=float, default=0.1, help="fraction of the rise (default 0.1)")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--no-doc", action="store_true", help="do not rewrite docs/ENV_budget.md")
    parser.add_argument("--record-dir", default=None, help="where the JSON record goes (default benchmarks/results)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    start = time.perf_counter()
    try:
        rows, cfg = collect(args.runs, args.out, args)
        if not rows:
            raise ValueError(f"{args.runs} holds no finished {args.env} run under runs/{args.env}/METHOD/seed-S")
        methods = per_method(rows, args)
    except ValueError as exc:
        parser.exit(2, f"training_budget: error: {exc}\n")
    seconds = time.perf_counter() - start
    text = markdown(methods, args, cfg, seconds, sum(r["train_s"] for r in rows))
    print(text)
    if not args.no_doc:
        atomic_write_text(records.ROOT / "docs" / f"{record_name(args.env)}.md", text)
        save_figure(plot(rows, methods), records.ROOT / "docs" / "figures" / record_name(args.env))
    flat = sum(m["flat"] for m in methods) / len(methods)
    records.write_record(
        record_name(args.env),
        args=vars(args),
        threads={"torch": 1, "stepping": 1},
        rounds={"runs": rows, "methods": methods},
        targets=[
            records.target(
                "methods whose held-out curve is flat within the measured steps",
                measured=flat,
                per_round=[flat],
                op=">=",
                goal=1.0,
                fmt="percent",
            )
        ],
        unit="held-out static average (episodic return)",
        out=args.record_dir,
        extra={"budgets": {m["method"]: m["budget"] for m in methods if m["flat"]}, "scoring_seconds": seconds},
    )
    return 0 if flat == 1.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
