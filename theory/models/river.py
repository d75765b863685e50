"""River swim (Strehl & Littman 2008) with the river's current as psi.

A swimmer in ``n`` river sections chooses *left* (downstream: always succeeds) or *right* (upstream). Swimming
upstream moves one section up with probability ``0.7 (1 - c)``, is swept one section down with probability
``0.1 c`` and stays otherwise (``0.35`` / ``0.6`` / ``0.05`` at ``c = 0.5``, the classic numbers), where
psi = ``current`` c in [0, 1] is the river's strength. Rewards: 0.005 for resting at the
downstream bank (leftmost section, action left), 1 for swimming at the upstream end (rightmost, action right).
"""

from __future__ import annotations

import numpy as np

from tcmdp import ParamSpace
from tcmdp.theory.mdp import ParametricMDP

LEFT, RIGHT = 0, 1


def river_swim(
    n_states: int = 6, n_psi: int = 11, gamma: float = 0.95, current: tuple[float, float] = (0.0, 1.0)
) -> ParametricMDP:
    """Build river swim (module docstring) on a grid of ``n_psi`` current strengths.

    Parameters
    ----------
    n_states : int
        River sections ``n >= 2``.
    n_psi : int
        Grid points of the current.
    gamma : float
        Discount factor.
    current : tuple of float
        Range of the current ``c`` (nominal 0.5 when in range, else the nearer end).

    Returns
    -------
    ParametricMDP
        The model (dense kernel, rewards independent of psi, start uniform on the two downstream sections).
    """
    if n_states < 2:
        raise ValueError(f"n_states must be >= 2, got {n_states}")
    lo, hi = current
    space = ParamSpace(["current"], [lo], [hi], [min(max(0.5, lo), hi)])
    points = space.grid(n_psi)
    S, G = n_states, len(points)
    P = np.zeros((G, S, 2, S))
    for g, (c,) in enumerate(points):
        up, down = 0.7 * (1 - c), 0.1 * c
        for s in range(S):
            P[g, s, LEFT, max(s - 1, 0)] = 1.0
            P[g, s, RIGHT, min(s + 1, S - 1)] += up
            P[g, s, RIGHT, max(s - 1, 0)] += down
            P[g, s, RIGHT, s] += 1.0 - up - down
    reward = np.zeros((S, 2))
    reward[0, LEFT] = 0.005
    reward[S - 1, RIGHT] = 1.0
    start = np.zeros(S)
    start[: min(2, S)] = 1.0 / min(2, S)
    return ParametricMDP(
        space, points, P, reward, gamma, start=start, grid_shape=(n_psi,), info={"model": "river_swim"}
    )
