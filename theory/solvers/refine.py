"""Grid refinement (cascadic multigrid): solve coarser pendulum grids first, each answer the next one's start.

The solution on ``n x n`` states, interpolated onto ``2n - 1`` (bilinear in angle and speed, periodic in angle, per
psi), is not close to the fine grid's ``v*``, but its backup's decisions are nearly the fine grid's optimal ones,
which is what the fast solvers need. :func:`solve_refined` shifts it down to a lower solution
(:func:`tcmdp.theory.solvers.lower_solution`), which starts the safeguarded solvers' monotone phase: their guarantee
and stopping rule are those of a start from ``min r / (1 - gamma)``, only the number of backups and sweeps changes.
The geometry: which coarser problem to solve (:func:`coarser_config`, :func:`coarser`) and how its answer reaches
the finer grid (:func:`upsample_value`).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from tcmdp.theory.formulations import TC, Formulation
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models.pendulum import PendulumConfig, make_pendulum
from tcmdp.theory.solvers.choice import SOLVERS, auto_method
from tcmdp.theory.solvers.mpi import MPIConfig
from tcmdp.theory.solvers.result import SolveResult
from tcmdp.theory.solvers.stopping import lower_solution

MIN_POINTS = 11  # the coarsest grid per state axis (docs/theory.md: why 11)


def coarser_config(problem: Formulation) -> PendulumConfig | None:
    """The pendulum config of :func:`coarser`'s problem, or None where refinement does not apply (builds nothing).

    Refinement applies to the optimal TC operator (``policy=None``, either timing) on a model of
    :func:`tcmdp.theory.models.make_pendulum` whose coarser grid keeps at least ``MIN_POINTS`` points per axis.
    Other formulations and models give None: their values have no grid geometry to interpolate on, or (a fixed
    policy) one that does not carry over.

    Parameters
    ----------
    problem : Formulation
        The problem to refine.

    Returns
    -------
    PendulumConfig or None
        The fine config with ``(n - 1) // 2 + 1`` points per state axis.
    """
    if not isinstance(problem, TC) or problem.policy is not None or problem.mdp.info.get("model") != "pendulum":
        return None
    config = problem.mdp.info["config"]
    a, b = ((int(n) - 1) // 2 + 1 for n in (config.n_theta, config.n_thdot))
    return replace(config, n_theta=a, n_thdot=b) if min(a, b) >= MIN_POINTS else None


def coarser(problem: Formulation) -> TC | None:
    """The same TC problem on the pendulum of :func:`coarser_config` (same torques, psi grid, neighbourhood and
    gamma), or None.

    Parameters
    ----------
    problem : Formulation
        The problem to refine.

    Returns
    -------
    TC or None
        The coarser problem, its model built.
    """
    config = coarser_config(problem)
    return None if config is None else TC(make_pendulum(config), problem.nbhd, problem.timing)


def upsample_value(coarse: ParametricMDP, v: np.ndarray, fine: ParametricMDP) -> np.ndarray:
    """A pendulum value on ``coarse``'s state grid, interpolated bilinearly onto ``fine``'s (same psi grid).

    ``v_fine[g, (theta, thdot)] = bilinear(v[g])(theta, thdot)``, periodic in theta.

    Parameters
    ----------
    coarse, fine : ParametricMDP
        Pendulums from :func:`make_pendulum` with the same psi grid.
    v : ndarray, shape ``(G, S_coarse)``
        The value on ``coarse``.

    Returns
    -------
    ndarray, shape ``(G, S_fine)``
        The interpolated value.
    """
    if coarse.G != fine.G:
        raise ValueError(f"the two pendulums must share their psi grid, got G={coarse.G} and G={fine.G}")
    gc, gf = coarse.info["grid"], fine.info["grid"]
    v = np.asarray(v, dtype=float).reshape(coarse.G, len(gc.theta), len(gc.thdot))
    theta = np.append(gc.theta, gc.theta[0] + 2 * np.pi)  # wrap: the last column interpolates towards the first
    th, w = np.meshgrid(gf.theta, gf.thdot, indexing="ij")
    points = np.stack([th.ravel(), w.ravel()], axis=1)
    return np.stack([RegularGridInterpolator((theta, gc.thdot), np.concatenate([vg, vg[:1]]))(points) for vg in v])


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

    The chain ``problem, coarser(problem), coarser(coarser(problem)), ...`` (:func:`coarser`, each grid with about
    half the points per axis) is solved coarsest first, each level to ``max(tol,
    coarse_tol)`` and the fine one to ``tol``, by :func:`tcmdp.theory.solvers.auto_method`'s solver. Each finer
    level starts from the coarser answer interpolated onto its grid (:func:`upsample_value`) and shifted down to a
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
            v0 = lower_solution(level, upsample_value(chain[k + 1].mdp, results[-1].v, level.mdp))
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
