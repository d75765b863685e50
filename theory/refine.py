"""Coarser pendulum grids and the map of their values onto finer ones, for grid refinement (cascadic multigrid).

The solution on ``n x n`` states, interpolated onto ``2n - 1`` (bilinear in angle and speed, periodic in angle, per
psi), is not close to the fine grid's ``v*`` (the 21x21 answer is off the 41x41 one by up to 7, on values in
[0, 100]), but its backup's decisions are nearly the fine grid's optimal ones, which is what the fast solvers need.
:func:`tcmdp.theory.solvers.solve_refined` shifts it down to a lower solution
(:func:`tcmdp.theory.solvers.lower_solution`), which starts the safeguarded solvers' monotone phase: their guarantee
and stopping rule are those of a start from ``min r / (1 - gamma)``, only the number of backups and sweeps changes.
This module holds the geometry: which coarser problem to solve (:func:`coarser_config`, :func:`coarser`) and how
its answer reaches the finer grid (:func:`upsample_value`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from tcmdp.theory.formulations import TC, Formulation
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models.pendulum import PendulumConfig, make_pendulum

# The coarsest grid per state axis: for 41x41 states, the levels 11 and 21 took 12 + 16 backups (0.8 s), 21 alone 29.
MIN_POINTS = 11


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
