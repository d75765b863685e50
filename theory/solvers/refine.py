"""Grid refinement (cascadic multigrid): solve a model's coarser grids first, each answer the next one's start.

A model offers a coarser grid of itself through its :class:`tcmdp.theory.mdp.Coarsening` (the pendulum of
:func:`tcmdp.theory.models.make_pendulum` does: about half the points per state axis, the same torques, psi grid
and gamma). The coarser answer, mapped onto the finer grid, is not close to the finer ``v*``, but its backup's
decisions are nearly the fine grid's optimal ones, which is what the fast solvers need. It is shifted down to a
lower solution (:func:`tcmdp.theory.solvers.lower_solution`), which starts the safeguarded solvers' monotone phase:
their guarantee and stopping rule are those of a start from ``min r / (1 - gamma)``, only the work changes.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

from tcmdp.theory.formulations import TC, Formulation
from tcmdp.theory.mdp import Coarsening
from tcmdp.theory.solvers.choice import SOLVERS, auto_method
from tcmdp.theory.solvers.mpi import MPIConfig
from tcmdp.theory.solvers.result import SolveResult
from tcmdp.theory.solvers.stopping import lower_solution


def coarsening_of(problem: Formulation) -> Coarsening | None:
    """The coarsening grid refinement uses for ``problem``, or None where it does not apply (builds nothing).

    Refinement applies to the optimal TC operator (``policy=None``, either timing) on a model that offers a
    :class:`tcmdp.theory.mdp.Coarsening`. Other formulations give None: a fixed policy does not carry over to
    another grid, and the other operators are solved directly.

    Parameters
    ----------
    problem : Formulation
        The problem to refine.

    Returns
    -------
    Coarsening or None
        The model's coarsening.
    """
    if not isinstance(problem, TC) or problem.policy is not None:
        return None
    return problem.mdp.coarsening


def coarser(problem: Formulation) -> TC | None:
    """The same TC problem on the model's coarser grid (same neighbourhood and timing), or None.

    Parameters
    ----------
    problem : Formulation
        The problem to refine.

    Returns
    -------
    TC or None
        The coarser problem, its model built.
    """
    coarsening = coarsening_of(problem)
    return None if coarsening is None else TC(coarsening.build(), problem.nbhd, problem.timing)


def refined_mpi_config(gamma: float) -> MPIConfig:
    """MPI's settings from a refined start: 32 first sweeps, at most ``max(128, 2.56 / (1 - gamma))``, and chain
    solves by BiCGSTAB once a candidate of ``max(128, 0.5 / (1 - gamma))`` sweeps has passed.

    Near ``v*`` the decisions hardly change, so candidates may sweep far from the first outer iteration (the
    default's 4 sweeps waste outer iterations), and the sweeps a solve needs grow like ``1 / (1 - gamma)``
    (docs/theory.md gives the measurements behind these numbers).

    Parameters
    ----------
    gamma : float
        Discount factor.

    Returns
    -------
    MPIConfig
        The settings.
    """
    scale = 1.0 / (1.0 - gamma)
    return MPIConfig(start_inner=32, max_inner=max(128, round(2.56 * scale)), krylov_after=max(128, round(0.5 * scale)))


COARSE_TOL = 1e-3  # the coarser grids' tolerance in solve_refined: their values differ from the fine one by more


def solve_refined(
    problem: Formulation, tol: float = 1e-6, coarse_tol: float = COARSE_TOL, progress: bool = False, **kwargs: Any
) -> SolveResult:
    """Solve ``problem`` from the answers of a cascade of coarser state grids (grid refinement).

    The chain ``problem, coarser(problem), coarser(coarser(problem)), ...`` (:func:`coarser`, each grid the one its
    model's :class:`tcmdp.theory.mdp.Coarsening` builds) is solved coarsest first, each level to ``max(tol,
    coarse_tol)`` and the fine one to ``tol``, by :func:`tcmdp.theory.solvers.auto_method`'s solver. Each finer
    level starts from the coarser answer mapped onto its grid (the coarsening's ``upsample``) and shifted down to a
    lower solution (:func:`tcmdp.theory.solvers.lower_solution`), so its solve keeps the guarantee
    ``||v - v*||_inf <= tol`` of a start from :func:`tcmdp.theory.solvers.lower_start`, and its monotone phase.
    What changes is the work. The coarser value is not close to the finer one (the grids' discretisation
    difference, which is also why the coarser levels need no more than ``coarse_tol``), and the shift to a lower
    solution moves it further down; but its *shape* is nearly right: the decisions of its backup are nearly the
    fine grid's optimal ones, so MPI's frozen sweeps remove the near-constant error at little cost and the
    decisions settle within a few outer iterations. A problem without a coarser grid is solved directly.

    Parameters
    ----------
    problem : Formulation
        The fine problem.
    tol : float
        Guaranteed sup-norm error of the fine value.
    coarse_tol : float
        Tolerance of the coarser levels (only their speed depends on it).
    progress : bool
        Show a tqdm bar for the fine solve.
    **kwargs
        Passed to every level's solver.

    Returns
    -------
    SolveResult
        The fine solve's answer; ``seconds`` counts the whole cascade, coarse models' builds included, and
        ``levels`` lists the coarser solves (their values, without decisions). Each coarser model is freed once
        its answer reaches the next grid, so the fine model and its solve set the peak memory.
    """
    start = time.perf_counter()
    chain = [problem]
    while (c := coarser(chain[-1])) is not None:
        chain.append(c)
    results: list[SolveResult] = []
    for k in range(len(chain) - 1, -1, -1):
        level, options = chain[k], dict(kwargs)
        if k == len(chain) - 1:
            v0 = None
        else:
            upsample = level.mdp.coarsening.upsample
            v0 = lower_solution(level, upsample(chain[k + 1].mdp, results[-1].v, level.mdp))
            chain[k + 1] = None  # free the coarser model before the finer solve (the fine one's memory governs)
        method = auto_method(level, kwargs.get("config"))
        if method == "mpi" and v0 is not None:
            options.setdefault("config", refined_mpi_config(level.gamma))
        options["progress"] = progress and k == 0
        result = SOLVERS[method](level, tol=tol if k == 0 else max(tol, coarse_tol), v0=v0, **options)
        results.append(result if k == 0 else replace(result, decision=None))  # a decision holds its backup's W
    result.seconds = time.perf_counter() - start
    result.levels = results[:-1]
    return result
