"""The exact yardstick at the radius the study reports: nature restricted to one psi dimension, solved exactly.

    python benchmarks/exact_yardstick.py paper_figures/results/pendulum --out runs/yardstick --workers 2

For every vanilla and oracle agent of the archive (stacked agents have no policy on ``(s, psi)``) and each psi
dimension ``k`` (mass, length), nature is restricted to ``k``, the other dimension held at the static grid's
``--held``-th value: :class:`tcmdp.bridge.restricted.RestrictedExactNature` solves its problem exactly
on a 1-D grid whose step is at most the study's L (783 points at L = 0.00128) and plays it in Pendulum-v1 from the
env's true state; our natures restricted the same way (``horizon`` and ``search`` with ``dims=(k,)``) and the
zero nature play the same episodes, in an env whose ball is one grid step: the static protocol's episodes at the
10 grid points with the held coordinate (psi_0's dimension ``k`` on the 1-D grid, the protocol's seeds).

Per agent and dimension: each nature's harm (zero minus nature, mean over the episodes), and the fraction of the
exact harm the protocol's restricted worst case (the lower of horizon and search) finds,
``(zero - ours) / (zero - exact)``. The goal is 95%; its paired test is the shortfall ``d_e = (zero_e - ours_e)
- 0.95 (zero_e - exact_e)``, with a Student t interval at the Bonferroni level ``1 - 0.05 / m`` over the ``m``
(agent, dimension) pairs. A restricted nature's optimum is an achievable adversary, so the exact harm is also a
lower bound on what the unrestricted TC worst case must find.

One Ray task per agent (one CPU, torch on one thread); each agent's result goes to ``OUT/agents/<name>.json``
and is read back on a rerun with the same settings. The record is ``benchmarks/results/exact_yardstick.json``,
the page ``docs/exact_yardstick.md``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import records
from tc_natures import find_runs, ray_map, run_name, t_interval

from tcmdp.io import atomic_write_json, atomic_write_text, read_json

DOC = records.ROOT / "docs" / "exact_yardstick.md"
OURS = ("horizon", "search")
GOAL = 0.95
DIMS = ("mass", "length")


def play_agent(run: str, held_index: int) -> dict:
    """Every restricted nature on the agent's episodes, for each psi dimension."""
    import torch

    from tcmdp.bridge.restricted import RestrictedExactNature
    from tcmdp.deep.envs import make_env
    from tcmdp.deep.evaluation.horizon import HorizonConfig, HorizonNature
    from tcmdp.deep.evaluation.natures import ZeroNature, nature_episodes
    from tcmdp.deep.evaluation.policy import batched_policy, rowwise_policy
    from tcmdp.deep.evaluation.search import SearchConfig, SearchNature
    from tcmdp.deep.train.checkpoint import load_run_agent
    from tcmdp.env_registry import param_space

    torch.set_num_threads(1)
    s = read_json(Path(run) / "eval" / "tc_worst.json")["settings"]
    agent, agent_id = load_run_agent(Path(run))
    policy = rowwise_policy(agent.core.actor)
    space = param_space("Pendulum-v1")
    grid = space.grid(s["start_grid"])
    out: dict = {"run": run, "agent": agent_id, "variant": agent.method.variant, "radius": s["radius"]}
    for dim, dim_name in enumerate(DIMS):
        held = np.unique(grid[:, 1 - dim])[held_index]
        exact = RestrictedExactNature(batched_policy(agent.core.actor), agent.method.variant, dim, held, s["radius"])
        env = make_env("Pendulum-v1", nature="tc", variant=agent.method.variant, ball=exact.ball)
        points = [j for j, p in enumerate(grid) if np.isclose(p[1 - dim], held)]
        natures = [
            ZeroNature(2),
            exact,
            HorizonNature(policy, HorizonConfig(seed=s["seed"]), dims=(dim,)),
            SearchNature(policy, SearchConfig(seed=s["seed"]), dims=(dim,)),
        ]
        played = {}
        for nature in natures:
            played[nature.name] = [
                float(nature_episodes(env, policy, nature, s["seed"] + j, 1, exact.start(grid[j])[None])[0])
                for j in points
            ]
        played["cost"] = {n.name: n.cost() for n in natures}
        played["grid_points"], played["held"] = exact.n, float(held)
        out[dim_name] = played
    return out


def rows_of(results: list[dict]) -> list[dict]:
    m = len(results) * len(DIMS)
    level = 1 - 0.05 / m
    rows = []
    for r in results:
        for dim in DIMS:
            p = r[dim]
            zero, exact = np.array(p["zero"]), np.array(p["exact-1d"])
            ours = {k: np.array(p[k]) for k in OURS}
            worst = min(OURS, key=lambda k: ours[k].mean())
            harm_exact, harm_ours = zero.mean() - exact.mean(), zero.mean() - ours[worst].mean()
            shortfall = (zero - ours[worst]) - GOAL * (zero - exact)
            rows.append(
                {
                    "agent": r["name"],
                    "dim": dim,
                    "harm": {
                        "exact": float(harm_exact),
                        **{k: float(zero.mean() - v.mean()) for k, v in ours.items()},
                    },
                    "worst": worst,
                    "fraction": float(harm_ours / harm_exact) if harm_exact > 0 else None,
                    "shortfall": list(t_interval(shortfall, level)),
                }
            )
    return rows


def markdown(rows: list[dict], results: list[dict], args: argparse.Namespace) -> str:
    m = len(rows)
    scored = [r for r in rows if r["fraction"] is not None]
    met = sum(r["fraction"] >= GOAL for r in scored)
    below = sum(r["shortfall"][2] < 0 for r in rows)
    n_points = results[0][DIMS[0]]["grid_points"]
    radius = results[0]["radius"]
    fractions = np.array([r["fraction"] for r in scored])
    lines = [
        "# The exact yardstick at the study's radius",
        "",
        f"Pendulum-v1 at the study's radius L = {radius:g} normalised. Nature is restricted to one psi dimension "
        f"(mass or length), the other held at the static grid's {args.held}-th value, and its problem is solved "
        f"exactly on a 1-D psi grid of {n_points} points (one step {1 / (n_points - 1):.6f}, at most L) against each "
        "agent's actor on a 25 x 25 state grid, then played in the gym env from its true state "
        "(`tcmdp/bridge/restricted.py`). Our natures are restricted the same way and play the same 10 "
        "episodes per dimension (the static protocol's at the grid points with the held value, its seeds), in an "
        "env whose ball is one grid step. Harm: the zero nature's mean return minus the nature's.",
        "",
        f"Of {m} (agent, dimension) pairs, {len(scored)} have a positive exact harm; the protocol's restricted worst "
        f"case (the lower of horizon and search) finds at least {GOAL:.0%} of it on {met} of them (median fraction "
        f"{np.median(fractions):.2f}, lowest {fractions.min():.2f}). The shortfall from {GOAL:.0%} (paired over "
        f"episodes, Student t at the Bonferroni level 1 - 0.05/{m}, simultaneous over the {m} pairs) lies wholly "
        f"below 0 on {below} of them. A fraction above 1 means our nature beat the exact one in the gym env: the "
        "exact nature is exact on the discretised model, and the 25 x 25 state grid is coarse next to the harm a "
        "small radius does.",
        "",
        "| agent | dimension | exact harm | horizon harm | search harm | fraction found | shortfall from 95% |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        h = r["harm"]
        frac = "n/a" if r["fraction"] is None else f"{r['fraction']:.2f}"
        s = r["shortfall"]
        lines.append(
            f"| {r['agent']} | {r['dim']} | {h['exact']:+.2f} | {h['horizon']:+.2f} | {h['search']:+.2f} | {frac} | "
            f"{s[0]:+.2f} [{s[1]:+.2f}, {s[2]:+.2f}] |"
        )
    command = " ".join(str(records.portable(a)) for a in args.argv)
    lines += ["", f"Generated by `python benchmarks/exact_yardstick.py {command}`.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("archive", type=Path, help="the Pendulum-v1 archive (with runs/)")
    parser.add_argument("--out", type=Path, required=True, help="where each agent's result is kept")
    parser.add_argument("--held", type=int, default=4, help="index of the held dimension's value in the grid")
    parser.add_argument("--workers", type=int, default=2, help="Ray workers (one CPU each)")
    parser.add_argument("--limit", type=int, default=0, help="only the first N agents (0: all)")
    parser.add_argument("--no-doc", action="store_true", help="leave docs/ as they are (a smoke run)")
    args = parser.parse_args(argv)
    args.argv = list(argv) if argv is not None else sys.argv[1:]
    runs = [r for r in find_runs(args.archive, ablation=False) if "Stacked" not in r.parent.name]
    runs = runs[: args.limit] if args.limit else runs
    settings = {"held": args.held}
    results, todo = {}, []
    for run in runs:
        path = args.out / "agents" / f"{run_name(run)}.json"
        if path.is_file() and read_json(path).get("settings") == settings:
            results[run] = read_json(path)
        else:
            todo.append((run, path))
    for (run, path), result in ray_map(
        play_agent, [((str(run), args.held), (run, path)) for run, path in todo], args.workers
    ):
        result = {"settings": settings, "name": run_name(run), **result}
        atomic_write_json(path, result)
        results[run] = result
    ordered = [results[run] for run in runs]
    rows = rows_of(ordered)
    share = float(np.mean([r["fraction"] is None or r["fraction"] >= GOAL for r in rows]))
    if not args.no_doc:
        atomic_write_text(DOC, markdown(rows, ordered, args))
    records.write_record(
        "exact_yardstick",
        args={k: v for k, v in vars(args).items() if k != "argv"},
        threads={"torch per worker": 1, "workers": args.workers},
        rounds={r["name"]: {k: v for k, v in r.items() if k not in ("settings", "name")} for r in ordered},
        targets=[
            records.target(
                f"pairs where the TC worst case finds >= 95% of the exact 1-D harm, L = {ordered[0]['radius']:g}",
                measured=share,
                per_round=[share],
                op=">=",
                goal=1.0,
                fmt="percent",
            )
        ],
        unit="episodic returns",
        extra={"pairs": rows, "goal": GOAL},
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
