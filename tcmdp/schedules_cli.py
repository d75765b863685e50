"""``tcmdp schedules``: draw each parameter schedule and write its psi trajectory.

Writes ``schedules.csv`` (one row per schedule and step, physical psi) and
``schedules.png`` / ``schedules.pdf`` (normalised psi against t, one panel per schedule),
and prints each schedule's largest observed per-step change beside its documented bound.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tcmdp.ball import DEFAULT_RADIUS, Ball
from tcmdp.env_registry import PARAM_SPACES, param_space
from tcmdp.io import atomic_write_csv
from tcmdp.memory import require_memory
from tcmdp.options import path_arg
from tcmdp.plotting import pyplot, save_figure
from tcmdp.schedules import SCHEDULES, make_schedule
from tcmdp.space import ParamSpace


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="Pendulum-v1", help=f"whose Psi to use: {', '.join(PARAM_SPACES)}")
    parser.add_argument("--schedules", nargs="+", default=list(SCHEDULES), metavar="NAME", help="default: all")
    parser.add_argument(
        "--radius",
        type=float,
        default=DEFAULT_RADIUS,
        help=f"L of random and cosine, in normalised units (default {DEFAULT_RADIUS})",
    )
    parser.add_argument("--horizon", type=int, default=1000, help="episode length T (default 1000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=path_arg, default=Path("runs/schedules"), help="output directory")


def main(args: argparse.Namespace) -> int:
    if args.horizon < 2:
        raise ValueError(f"--horizon must be >= 2, got {args.horizon}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    space = param_space(args.env)
    ball = Ball(args.radius)
    ball.check_constrains(space, args.env, "--radius")
    # Each step of each schedule is a CSV row held in memory until the file is written (a few hundred bytes).
    steps = args.horizon * len(args.schedules)
    require_memory(512.0 * steps, f"--horizon {args.horizon} of {len(args.schedules)} schedules", "lower --horizon")
    rows, paths = [], {}
    print(f"{'schedule':<12} {'max |du| per step':>18} {'documented bound':>17}")
    for name in args.schedules:
        schedule = make_schedule(name, space, ball=ball, horizon=args.horizon)
        schedule.reset(np.random.default_rng([args.seed, list(SCHEDULES).index(name)]))
        path = schedule.trajectory(args.horizon)
        paths[name] = path
        observed = np.abs(np.diff(space.normalize(path), axis=0)).max()
        print(f"{name:<12} {observed:>18.6f} {schedule.max_step_change().max():>17.6f}")
        for t, psi in enumerate(path):
            rows.append({"schedule": name, "t": t, **dict(zip(space.names, psi.tolist()))})
    out: Path = args.out
    atomic_write_csv(out / "schedules.csv", rows, ["schedule", "t", *space.names])
    title = f"psi schedules on {args.env} (normalised units, L={args.radius}, T={args.horizon}, seed {args.seed})"
    fig = plot_schedules(paths, space, title)
    save_figure(fig, out / "schedules")
    print(f"wrote {out / 'schedules.csv'}, {out / 'schedules.png'} and {out / 'schedules.pdf'}")
    return 0


def plot_schedules(paths: dict[str, np.ndarray], space: ParamSpace, title: str):
    """One panel per schedule: the normalised psi trajectory of each dimension against t. Returns the figure."""
    fig, axes = pyplot().subplots(len(paths), 1, figsize=(7, 1.8 * len(paths)), sharex=True, squeeze=False)
    for ax, (name, path) in zip(axes[:, 0], paths.items()):
        u = space.normalize(path)
        for k, label in enumerate(space.names):
            ax.plot(u[:, k], label=label, lw=1)
        ax.set_ylabel(name)
        ax.set_ylim(-0.05, 1.05)
    axes[0, 0].legend(loc="upper right", fontsize="small", ncol=space.d)
    axes[-1, 0].set_xlabel("step t")
    fig.suptitle(title)
    fig.tight_layout()
    return fig
