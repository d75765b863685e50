"""``python -m paper_figures.bridge RUN_DIR... --out DIR``: the exact bridge of trained Pendulum-v1 agents.

Each agent's exact TC worst case on the discretised pendulum, at every radius its psi grid resolves, beside the
exact TC optimum and the psi-rectangular optimum (:mod:`tcmdp.bridge.tables`).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from tcmdp.bridge.tables import DEFAULTS, add_grid_arguments, run_bridge


def _radii(text: str) -> list[float]:
    try:
        radii = sorted({float(x) for x in text.split(",")})
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"radii must be comma-separated numbers, got {text!r}") from exc
    if not radii or radii[0] < 0:
        raise argparse.ArgumentTypeError(f"radii must be >= 0, got {text!r}")
    return radii


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m paper_figures.bridge", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="Pendulum-v1 run directories (vanilla or oracle agents)")
    parser.add_argument("--out", type=Path, required=True)
    add_grid_arguments(parser)
    tol = DEFAULTS["tol"]
    parser.add_argument("--tol", type=float, default=tol, help=f"solver tolerance on the values (default {tol:g})")
    parser.add_argument(
        "--radii", type=_radii, default=None, help="comma-separated normalised radii (default: all the grid resolves)"
    )
    parser.add_argument(
        "--workers", type=int, default=DEFAULTS["workers"], help="runs solved side by side on Ray (default 1)"
    )
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    options = {k: getattr(args, k) for k in DEFAULTS}
    try:
        made = run_bridge(args.runs, args.out, **options)
    except ValueError as exc:
        parser.exit(2, f"bridge: error: {exc}\n")
    for path in made:
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
