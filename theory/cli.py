"""``tcmdp theory solve``: robust values of one model under every formulation, as a table (and CSV / JSON).

For each formulation (sa-rect L1 and KL around the nominal kernel, psi-rectangular, TC at several L, static)
it prints the robust value at the start distribution, the solver's iterations and the time taken. Values are
``J = min_{psi_0} sum_s mu(s) v(s, psi_0)`` (nature also picks the initial psi; the ``mean`` column averages
psi_0 over the grid instead). psi-rect and sa-rect values do not depend on psi_0.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from tcmdp import NORMS, UNITS, Ball
from tcmdp.io import atomic_write_csv, atomic_write_json
from tcmdp.theory.formulations import TC, PerPsi, PsiRect, SaRect, covering_l1_budget
from tcmdp.theory.inner import matrix_game
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models import MODELS, PendulumConfig, machine_replacement, make_pendulum, river_swim
from tcmdp.theory.solvers import SOLVERS, check_tol, lower_start, solve
from tcmdp.theory.worst_case import start_value

FIELDS = ["formulation", "L", "value", "value_mean_psi0", "iterations", "backups", "seconds", "error_bound"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``solve`` action and its options to the ``tcmdp theory`` parser.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The ``theory`` subcommand's parser.
    """
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    p = sub.add_parser("solve", help="robust values of a model under every formulation")
    p.add_argument("--model", choices=sorted(MODELS), default="pendulum")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--n-theta", type=int, default=41, help="pendulum: angle grid points (default 41)")
    p.add_argument("--n-thdot", type=int, default=41, help="pendulum: speed grid points (default 41)")
    p.add_argument("--n-torque", type=int, default=9, help="pendulum: torque grid points (default 9)")
    p.add_argument("--n-psi", type=int, default=11, help="psi grid points per dimension (default 11)")
    p.add_argument(
        "--radii",
        type=float,
        nargs="+",
        default=[0.0, 0.05, 0.1, 0.2, 1.0],
        metavar="L",
        help="TC radii L (default 0 0.05 0.1 0.2 1.0)",
    )
    p.add_argument("--norm", choices=NORMS, default="inf")
    p.add_argument("--units", choices=UNITS, default="normalized")
    p.add_argument("--timing", choices=["sa", "s"], default="sa", help='TC adversary timing ("s": small models)')
    p.add_argument(
        "--l1-budget",
        default="covering",
        help="sa-rect L1 budget (largest L1 distance from the nominal kernel's rows): a number or 'covering' (the "
        "smallest set holding every P_psi)",
    )
    p.add_argument(
        "--kl-budget",
        type=float,
        default=0.05,
        help="sa-rect KL budget (largest KL divergence from the nominal rows, default 0.05)",
    )
    p.add_argument("--tol", type=float, default=1e-6, help="guaranteed sup-norm accuracy of every value")
    p.add_argument(
        "--solver",
        choices=["auto", *sorted(SOLVERS)],
        default="auto",
        help="auto (default): grid refinement for TC where the model offers a coarser grid (pendulums of 21x21 states "
        "or more); per grid policy iteration from gamma 0.995 on small chains, safeguarded MPI otherwise",
    )
    p.add_argument(
        "--max-seconds",
        type=float,
        default=3600.0,
        help='refuse a "s"-timing solve whose estimated time exceeds this (default 3600)',
    )
    p.add_argument("--out", type=Path, default=None, help="directory for theory_solve.csv and .json")


def build_model(args: argparse.Namespace) -> ParametricMDP:
    """The model the options name, at their grid sizes and gamma.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options (``--model``, the grid sizes, ``--gamma``).

    Returns
    -------
    ParametricMDP
        The pendulum, river swim or machine replacement.
    """
    if args.model == "pendulum":
        cfg = PendulumConfig(args.n_theta, args.n_thdot, args.n_torque, args.n_psi, args.gamma)
        return make_pendulum(cfg)
    if args.model == "river_swim":
        return river_swim(n_psi=args.n_psi, gamma=args.gamma)
    return machine_replacement(n_psi=args.n_psi, gamma=args.gamma)


def _l1_budget(text: str) -> float | str:
    if text == "covering":
        return text
    try:
        value = float(text)
    except ValueError as exc:
        raise ValueError(f"--l1-budget must be a number or 'covering', got {text!r}") from exc
    if not value >= 0:
        raise ValueError(f"--l1-budget must be >= 0, got {text!r}")
    return value


def check_args(args: argparse.Namespace) -> None:
    """Raise every option error before any model is built.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options.

    Raises
    ------
    ValueError
        Naming the first invalid option.
    """
    for name in ("tol", "kl_budget", "max_seconds"):
        value = getattr(args, name)
        if not (value > 0 and (name == "max_seconds" or math.isfinite(value))):
            raise ValueError(f"--{name.replace('_', '-')} must be a finite number > 0, got {value!r}")
    if not 0 <= args.gamma < 1:
        raise ValueError(f"--gamma must satisfy 0 <= gamma < 1, got {args.gamma!r}")
    for name, least in (("n_theta", 2), ("n_thdot", 2), ("n_torque", 2), ("n_psi", 1)):
        if getattr(args, name) < least:
            raise ValueError(f"--{name.replace('_', '-')} must be >= {least}, got {getattr(args, name)!r}")
    bad = [L for L in args.radii if not L >= 0]
    if bad:
        raise ValueError(f"--radii must be >= 0, got {bad[0]!r}")
    _l1_budget(args.l1_budget)


def estimate_s_timing(mdp: ParametricMDP, problem: TC) -> float:
    """Seconds of one ``"s"``-timing backup: G*S matrix games, timed on a sample of them.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    problem : TC
        The ``"s"``-timing formulation (its neighbourhood).

    Returns
    -------
    float
        The estimated seconds per backup.
    """
    w = mdp.q_values(lower_start(problem))
    rng = np.random.default_rng(0)
    sample = rng.integers(0, mdp.G * mdp.S, size=min(20, mdp.G * mdp.S))
    start = time.perf_counter()
    for flat in sample:
        g, s = divmod(int(flat), mdp.S)
        matrix_game(w[np.unique(problem.nbhd.shifted[:, g]), s, :])
    return (time.perf_counter() - start) / len(sample) * mdp.G * mdp.S


def main(args: argparse.Namespace) -> int:
    """Run ``tcmdp theory solve``: solve every formulation, print the table, write CSV / JSON under ``--out``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options.

    Returns
    -------
    int
        Exit status: 0, or 1 when a solve did not reach ``--tol`` within its iteration cap.
    """
    check_args(args)
    t0 = time.perf_counter()
    mdp = build_model(args)
    built = time.perf_counter() - t0
    print(f"{args.model}: {mdp!r}, kernel {mdp.kernel_nbytes() / 2**20:.1f} MiB, built in {built:.2f} s")
    l1 = _l1_budget(args.l1_budget)
    l1 = covering_l1_budget(mdp) if l1 == "covering" else l1
    problems = [
        ("sa-rect L1", None, SaRect(mdp, "l1", l1)),
        ("sa-rect KL", None, SaRect(mdp, "kl", args.kl_budget)),
        ("psi-rect", None, PsiRect(mdp)),
    ]
    problems += [(f"TC L={L:g}", L, TC(mdp, Ball(L, args.norm, args.units), args.timing)) for L in args.radii]
    problems.append(("static", 0.0, PerPsi(mdp)))
    for label, _, problem in problems:
        try:
            check_tol(problem, args.tol)
        except ValueError as exc:
            raise ValueError(f"--tol for {label}: {exc}") from exc
    if args.timing == "s":
        tc_problem = next(p for _, L, p in problems if isinstance(p, TC))
        per_backup = estimate_s_timing(mdp, tc_problem)
        # Every solver needs at least ~10 backups; value iteration needs the contraction's count.
        need = 10 * per_backup * sum(isinstance(p, TC) for _, _, p in problems)
        print(f'note: "s" timing solves {mdp.G * mdp.S} matrix games per backup, about {per_backup:.1f} s each backup')
        if need > args.max_seconds:
            raise ValueError(
                f"--timing s would take at least {need:.0f} s here ({mdp.G * mdp.S} matrix games per backup, about "
                f"{per_backup:.1f} s per backup, >= 10 backups per TC radius), above --max-seconds {args.max_seconds:g}"
                ": use a smaller model or raise --max-seconds"
            )
    for label, L, problem in problems:
        if L and isinstance(problem, TC) and max(len(n) for n in problem.nbhd.lists) == 1:
            print(f"note: {label} is below the psi grid's spacing: nature cannot move on this grid (TC = static)")
    rows = []
    print(f"{'formulation':<14} {'value':>10} {'mean psi0':>10} {'iters':>6} {'backups':>8} {'seconds':>8}")
    for label, L, problem in problems:
        res = solve(problem, tol=args.tol, method=args.solver)
        if not res.converged:
            bound = f"{res.error_bound:.1e}"
            print(f"error: {label} did not reach --tol {args.tol:g} within its iteration cap (bound {bound})")
            return 1
        row = {
            "formulation": label,
            "L": L,
            "value": start_value(mdp, res.v, "worst"),
            "value_mean_psi0": start_value(mdp, res.v, "mean"),
            "iterations": res.iterations,
            "backups": res.backups,
            "seconds": res.seconds,
            "error_bound": res.error_bound,
        }
        rows.append(row)
        print(
            f"{label:<14} {row['value']:>10.4f} {row['value_mean_psi0']:>10.4f} {res.iterations:>6d} "
            f"{res.backups:>8d} {res.seconds:>8.2f}"
        )
    if args.out is not None:
        atomic_write_csv(args.out / "theory_solve.csv", rows, FIELDS)
        meta = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        atomic_write_json(args.out / "theory_solve.json", {"args": meta, "rows": rows})
        print(f"wrote {args.out / 'theory_solve.csv'} and {args.out / 'theory_solve.json'}")
    return 0
