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
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from tcmdp import NORMS, UNITS, Ball
from tcmdp.ball import DEFAULT_UNITS
from tcmdp.io import atomic_write_csv, atomic_write_json
from tcmdp.options import add_options, given_options
from tcmdp.theory.formulations import TC, PerPsi, PsiRect, SaRect, covering_l1_budget
from tcmdp.theory.inner import matrix_game
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models import MODELS, PendulumConfig, machine_replacement, make_pendulum, river_swim
from tcmdp.theory.solvers import SOLVERS, check_tol, lower_start, solve
from tcmdp.theory.worst_case import start_value

FIELDS = ["formulation", "L", "value", "value_mean_psi0", "iterations", "backups", "seconds", "error_bound"]


@dataclass(frozen=True)
class SolveCommand:
    """The settings of ``tcmdp theory solve``: the model and its grid, and how every formulation is solved.

    Each field's docstring is also its option's help (:mod:`tcmdp.options`); construction checks every value, so
    an option error is reported before any model is built.
    """

    model: str = "pendulum"
    """The model: pendulum, river_swim or machine."""
    pendulum: PendulumConfig = field(default_factory=PendulumConfig)
    """The grid sizes and discount; its n_psi and gamma are also the river swim's and the machine's."""
    radii: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 1.0)
    """TC radii L."""
    norm: str = "inf"
    """Norm of the TC balls."""
    units: str = DEFAULT_UNITS
    """Units of the TC radii (docs/protocol.md#one-unit-for-l)."""
    timing: str = "sa"
    """TC adversary timing ("s": small models)."""
    l1_budget: str = "covering"
    """sa-rect L1 budget (largest L1 distance from the nominal kernel's rows): a number or 'covering' (the smallest
    set holding every P_psi)."""
    kl_budget: float = 0.05
    """sa-rect KL budget (largest KL divergence from the nominal rows)."""
    tol: float = 1e-6
    """Guaranteed sup-norm accuracy of every value."""
    solver: str = "auto"
    """auto: grid refinement for TC where the model offers a coarser grid (pendulums of 21x21 states or more); per
    grid policy iteration from gamma 0.995 on small chains, safeguarded MPI otherwise."""
    max_seconds: float = 3600.0
    """Refuse a "s"-timing solve whose estimated time exceeds this."""
    out: Path | None = None
    """Directory for theory_solve.csv and .json."""

    def __post_init__(self) -> None:
        for name in ("tol", "kl_budget", "max_seconds"):
            value = getattr(self, name)
            if not (value > 0 and (name == "max_seconds" or math.isfinite(value))):
                raise ValueError(f"--{name.replace('_', '-')} must be a finite number > 0, got {value!r}")
        if not 0 <= self.pendulum.gamma < 1:
            raise ValueError(f"--gamma must satisfy 0 <= gamma < 1, got {self.pendulum.gamma!r}")
        for name, least in (("n_theta", 2), ("n_thdot", 2), ("n_torque", 2), ("n_psi", 1)):
            if getattr(self.pendulum, name) < least:
                raise ValueError(f"--{name.replace('_', '-')} must be >= {least}, got {getattr(self.pendulum, name)!r}")
        bad = [L for L in self.radii if not (math.isfinite(L) and L >= 0)]
        if bad:
            raise ValueError(f"--radii must be finite and >= 0, got {bad[0]!r}")
        _l1_budget(self.l1_budget)

    def record(self) -> dict[str, Any]:
        """Every setting under its option's name, as ``theory_solve.json`` records them.

        Returns
        -------
        dict
            ``{field: value}`` of this command's fields and of ``pendulum``'s, paths as text and tuples as lists.
        """
        settings = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "pendulum"}
        settings |= asdict(self.pendulum)
        return {
            k: str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v for k, v in settings.items()
        }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``solve`` action and its options, one per field of :class:`SolveCommand` and of
    :class:`PendulumConfig` (:mod:`tcmdp.options`), to the ``tcmdp theory`` parser.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The ``theory`` subcommand's parser.
    """
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    p = sub.add_parser("solve", help="robust values of a model under every formulation")
    add_options(p, SolveCommand, only=("model",), extra={"model": {"choices": sorted(MODELS)}})
    add_options(p, PendulumConfig, only=("gamma", "n_psi"), extra={"n_psi": {"type": int}})
    add_options(p.add_argument_group("pendulum grid"), PendulumConfig, exclude=("gamma", "n_psi"))
    add_options(
        p,
        SolveCommand,
        exclude=("model",),
        extra={
            "radii": {"metavar": "L"},
            "norm": {"choices": NORMS},
            "units": {"choices": UNITS},
            "timing": {"choices": ("sa", "s")},
            "solver": {"choices": ("auto", *sorted(SOLVERS))},
        },
    )


def command_of(args: argparse.Namespace) -> SolveCommand:
    """The settings the parsed options give (an option left out takes its field's default).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``tcmdp theory solve`` options.

    Returns
    -------
    SolveCommand
        The checked settings.

    Raises
    ------
    ValueError
        Naming the first invalid option.
    """
    pendulum = PendulumConfig(**given_options(PendulumConfig, args))
    return SolveCommand(pendulum=pendulum, **given_options(SolveCommand, args, exclude=("pendulum",)))


def build_model(command: SolveCommand) -> ParametricMDP:
    """The model the settings name, at their grid sizes and gamma.

    Parameters
    ----------
    command : SolveCommand
        The settings (``model``, the grid sizes and gamma of ``pendulum``).

    Returns
    -------
    ParametricMDP
        The pendulum, river swim or machine replacement.
    """
    cfg = command.pendulum
    if command.model == "pendulum":
        return make_pendulum(cfg)
    if command.model == "river_swim":
        return river_swim(n_psi=cfg.n_psi, gamma=cfg.gamma)
    return machine_replacement(n_psi=cfg.n_psi, gamma=cfg.gamma)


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
    command = command_of(args)
    t0 = time.perf_counter()
    mdp = build_model(command)
    built = time.perf_counter() - t0
    print(f"{command.model}: {mdp!r}, kernel {mdp.kernel_nbytes() / 2**20:.1f} MiB, built in {built:.2f} s")
    l1 = _l1_budget(command.l1_budget)
    l1 = covering_l1_budget(mdp) if l1 == "covering" else l1
    problems = [
        ("sa-rect L1", None, SaRect(mdp, "l1", l1)),
        ("sa-rect KL", None, SaRect(mdp, "kl", command.kl_budget)),
        ("psi-rect", None, PsiRect(mdp)),
    ]
    ball = {L: Ball(L, command.norm, command.units) for L in command.radii}
    problems += [(f"TC L={L:g}", L, TC(mdp, ball[L], command.timing)) for L in command.radii]
    problems.append(("static", 0.0, PerPsi(mdp)))
    for label, _, problem in problems:
        try:
            check_tol(problem, command.tol)
        except ValueError as exc:
            raise ValueError(f"--tol for {label}: {exc}") from exc
    if command.timing == "s":
        tc_problem = next(p for _, L, p in problems if isinstance(p, TC))
        per_backup = estimate_s_timing(mdp, tc_problem)
        # Every solver needs at least ~10 backups; value iteration needs the contraction's count.
        need = 10 * per_backup * sum(isinstance(p, TC) for _, _, p in problems)
        print(f'note: "s" timing solves {mdp.G * mdp.S} matrix games per backup, about {per_backup:.1f} s each backup')
        if need > command.max_seconds:
            raise ValueError(
                f"--timing s would take at least {need:.0f} s here ({mdp.G * mdp.S} matrix games per backup, about "
                f"{per_backup:.1f} s per backup, >= 10 backups per TC radius), above --max-seconds "
                f"{command.max_seconds:g}: use a smaller model or raise --max-seconds"
            )
    for label, L, problem in problems:
        if L and isinstance(problem, TC) and max(len(n) for n in problem.nbhd.lists) == 1:
            print(f"note: {label} is below the psi grid's spacing: nature cannot move on this grid (TC = static)")
    rows = []
    print(f"{'formulation':<14} {'value':>10} {'mean psi0':>10} {'iters':>6} {'backups':>8} {'seconds':>8}")
    for label, L, problem in problems:
        res = solve(problem, tol=command.tol, method=command.solver)
        if not res.converged:
            bound = f"{res.error_bound:.1e}"
            print(f"error: {label} did not reach --tol {command.tol:g} within its iteration cap (bound {bound})")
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
    if command.out is not None:
        atomic_write_csv(command.out / "theory_solve.csv", rows, FIELDS)
        meta = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()} | command.record()
        atomic_write_json(command.out / "theory_solve.json", {"args": meta, "rows": rows})
        print(f"wrote {command.out / 'theory_solve.csv'} and {command.out / 'theory_solve.json'}")
    return 0
