"""Solving a fine pendulum grid from a coarser one's answer (grid refinement, a cascadic multigrid).

The TC value of the discretised pendulum changes little from one state grid to a finer one, so the solution on
``n x n`` states, interpolated onto ``2n - 1`` (bilinear in angle and speed, periodic in angle, per psi), is a
start close to the fine grid's ``v*``. Shifted down to a lower solution (:func:`tcmdp.theory.solvers.
lower_solution`), it starts the safeguarded solvers' monotone phase, so their guarantee and stopping rule are
those of a start from ``min r / (1 - gamma)``; only the number of backups changes. Measured (TC L = 0.1, 9
torques, 11x11 psi, gamma 0.99, tol 1e-6, one thread): on 41x41 states MPI needs 45 backups from the 21x21
answer against 169 from the lower start, on 81x81 states 24 backups from the 41x41 answer.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from tcmdp.theory.formulations import TC
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models.pendulum import PendulumConfig, make_pendulum
from tcmdp.theory.solvers import SolveResult, lower_solution, solve

from tcmdp import Ball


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


def solve_refined(
    config: PendulumConfig, ball: Ball, levels: int = 2, tol: float = 1e-6, **kwargs: Any
) -> tuple[ParametricMDP, SolveResult]:
    """The TC pendulum of ``config`` solved from a cascade of coarser state grids.

    Grid ``k`` has ``(n - 1) / 2^k + 1`` points per state axis (``n`` that of ``config``; the same torques, psi grid
    and gamma). The coarsest is solved from the lower start, each finer one from the coarser answer
    (:func:`upsample_value`) shifted to a lower solution; every solve meets ``tol``.

    Parameters
    ----------
    config : PendulumConfig
        The fine grid.
    ball : Ball
        Nature's one-step reach.
    levels : int
        Coarser grids below ``config`` (0: a plain solve).
    tol : float
        Guaranteed sup-norm error of the fine value.
    **kwargs
        Passed to :func:`tcmdp.theory.solvers.solve`.

    Returns
    -------
    tuple
        ``(mdp, result)``: the fine model and its solve (``result.seconds`` counts the fine solve only).
    """
    sizes = [(int(config.n_theta), int(config.n_thdot))]
    for _ in range(levels):
        a, b = ((n - 1) // 2 + 1 for n in sizes[-1])
        if a < 5 or b < 5:
            raise ValueError(f"levels={levels} needs at least 5 points per state axis at every level, got {a}x{b}")
        sizes.append((a, b))
    previous = v = result = mdp = None
    for a, b in reversed(sizes):
        mdp = make_pendulum(replace(config, n_theta=a, n_thdot=b))
        problem = TC(mdp, ball)
        v0 = None if previous is None else lower_solution(problem, upsample_value(previous, v, mdp))
        result = solve(problem, tol=tol, v0=v0, **kwargs)
        previous, v = mdp, result.v
    return mdp, result
