"""``python -m paper_figures.exact_nature RUN_DIR... --radius L --out DIR``: agents against the exact TC nature.

Each trained Pendulum-v1 agent plays the TC protocol's evaluation episodes against the exact TC nature of the
discretised pendulum and against ``x = 0`` (:mod:`tcmdp.bridge.exact_nature`); one JSON per run under
``DIR/agents/``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from tcmdp import Ball
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS, UNITS
from tcmdp.bridge.exact_nature import HORIZON, check_resolved, evaluate_runs
from tcmdp.bridge.tables import add_grid_arguments
from tcmdp.theory import PendulumConfig, make_pendulum


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m paper_figures.exact_nature", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="Pendulum-v1 run directories (vanilla or oracle agents)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--radius", type=float, default=DEFAULT_RADIUS, help=f"L (default {DEFAULT_RADIUS})")
    parser.add_argument("--units", choices=UNITS, default=DEFAULT_UNITS, help=f"units of L (default {DEFAULT_UNITS})")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per nature (default 10, the protocol's)")
    parser.add_argument("--seed", type=int, default=0, help="the protocol's seed (episodes seed + 10000 + e)")
    add_grid_arguments(parser)  # the psi grid must resolve L
    parser.add_argument(
        "--discounted", action="store_true", help="play the discounted solution rather than the 200-step one"
    )
    parser.add_argument("--tol", type=float, default=1e-6, help="the discounted solve's tolerance (default 1e-6)")
    args = parser.parse_args(argv)
    config = PendulumConfig(n_theta=args.n_theta, n_thdot=args.n_thdot, n_torque=args.n_torque, n_psi=args.n_psi)
    horizon = None if args.discounted else HORIZON
    try:
        ball = Ball(args.radius, units=args.units)
        mdp = make_pendulum(config)
        check_resolved(mdp, ball)
        settings = {
            **vars(config),
            "radius": ball.radius,
            "units": ball.units,
            "norm": ball.norm,
            "episodes": args.episodes,
            "seed": args.seed,
            "horizon": horizon,
            "tol": args.tol,
        }
        results = evaluate_runs(args.runs, mdp, ball, args.episodes, args.out, settings, args.seed, horizon, args.tol)
    except ValueError as exc:
        parser.exit(2, f"exact_nature: error: {exc}\n")
    for run, result in zip(args.runs, results):
        exact, zero = result["exact"], result["zero"]
        print(f"{run}: exact {exact['mean']:.1f}, zero {zero['mean']:.1f}, model {result['exact_value_gym']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
