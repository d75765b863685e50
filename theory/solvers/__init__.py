"""Solvers for the robust formulations, each answer with a guaranteed sup-norm error; :func:`solve` is the face.

One job per module:

- :mod:`~tcmdp.theory.solvers.stopping`: the stopping rule, tolerance floors, iteration caps, start values;
- :mod:`~tcmdp.theory.solvers.result`: :class:`SolveResult`, what every solver returns;
- :mod:`~tcmdp.theory.solvers.vi`: :func:`value_iteration`;
- :mod:`~tcmdp.theory.solvers.safeguard`: the safeguard that keeps the two fast solvers convergent;
- :mod:`~tcmdp.theory.solvers.mpi`: :func:`safeguarded_mpi` (robust modified policy iteration);
- :mod:`~tcmdp.theory.solvers.pi`: :func:`policy_iteration` (robust policy iteration);
- :mod:`~tcmdp.theory.solvers.choice`: ``SOLVERS`` by name and :func:`auto_method`, the choice between them;
- :mod:`~tcmdp.theory.solvers.refine`: :func:`solve_refined`, grid refinement on models that offer a coarser grid;
- :mod:`~tcmdp.theory.solvers.chain`: Markov chains, by BiCGSTAB (:func:`bicgstab_sup`, :class:`ChainSolver`) or
  a sparse LU (:func:`evaluate_chain`), and exact policy evaluation (:func:`policy_value`).
"""

from __future__ import annotations

from typing import Any

from tcmdp.theory.formulations import Formulation
from tcmdp.theory.solvers.chain import ChainSolver, bicgstab_sup, evaluate_chain, policy_value
from tcmdp.theory.solvers.choice import SOLVERS, auto_method
from tcmdp.theory.solvers.mpi import MPIConfig, safeguarded_mpi
from tcmdp.theory.solvers.pi import PIConfig, policy_iteration
from tcmdp.theory.solvers.refine import coarsening_of, solve_refined
from tcmdp.theory.solvers.result import SolveResult
from tcmdp.theory.solvers.stopping import check_tol, iteration_cap, lower_solution, lower_start, tol_floor
from tcmdp.theory.solvers.vi import value_iteration


def solve(problem: Formulation, tol: float = 1e-6, method: str = "auto", **kwargs: Any) -> SolveResult:
    """Solve a formulation with the solver ``method`` of ``SOLVERS``, or the faster one for it (``"auto"``).

    ``"auto"`` solves the optimal TC operator by grid refinement (:func:`solve_refined`: coarser grids first, each
    answer the next one's start) where its model offers a coarser grid (the pendulum from 21x21 states on), unless
    a start ``v0`` is given; every grid, and every other problem, gets :func:`auto_method`'s solver:
    :func:`policy_iteration` when ``gamma >= AUTO_PI_GAMMA`` on a small chain (each evaluation is then a sparse
    LU), :func:`safeguarded_mpi` otherwise. An LU's cost does not depend on gamma, while the sweeps and backups of
    the other two grow like ``1 / (1 - gamma)``; on large chains the LU fills in and BiCGSTAB's iterations grow
    with ``1 / (1 - gamma)`` too. ``benchmarks/bench_theory.py`` measures the default against value iteration
    (docs/theory.md gives the measurements).

    Parameters
    ----------
    problem : Formulation
        The robust formulation.
    tol : float
        Guaranteed sup-norm error of the returned value.
    method : str
        ``"auto"``, ``"pi"`` (robust policy iteration), ``"mpi"`` (safeguarded modified policy iteration) or
        ``"vi"``.
    **kwargs
        Passed to the solver.

    Returns
    -------
    SolveResult
        The solver's answer.
    """
    if method == "auto":
        if kwargs.get("v0") is None and coarsening_of(problem) is not None:
            return solve_refined(problem, tol=tol, **kwargs)
        method = auto_method(problem, kwargs.get("config"))
    if method not in SOLVERS:
        raise ValueError(f"method must be 'auto' or one of {sorted(SOLVERS)}, got {method!r}")
    return SOLVERS[method](problem, tol=tol, **kwargs)


__all__ = [
    "SOLVERS",
    "ChainSolver",
    "MPIConfig",
    "PIConfig",
    "SolveResult",
    "auto_method",
    "bicgstab_sup",
    "check_tol",
    "evaluate_chain",
    "iteration_cap",
    "lower_solution",
    "lower_start",
    "policy_iteration",
    "policy_value",
    "safeguarded_mpi",
    "solve",
    "solve_refined",
    "tol_floor",
    "value_iteration",
]
