"""River swim (Strehl & Littman 2008) with the river's current as psi.

A swimmer in ``n`` river sections chooses *left* (downstream: always succeeds) or *right* (upstream). Swimming
upstream moves one section up with probability ``u (1 - c)``, is swept one section down with probability
``w c`` and stays otherwise, where psi = ``current`` c in [0, 1] is the river's strength; the classic numbers
``u = 0.7``, ``w = 0.1`` give ``0.35`` / ``0.6`` / ``0.05`` at ``c = 0.5``. Rewards: 0.005 for resting at the
downstream bank (leftmost section, action left), 1 for swimming at the upstream end (rightmost, action right).
"""

from __future__ import annotations

import numpy as np

from tcmdp import ParamSpace
from tcmdp.theory.mdp import ParametricMDP, require_dense_memory

LEFT, RIGHT = 0, 1


def river_kernel(current: np.ndarray, n_states: int, upstream: object = 0.7, swept: object = 0.1) -> np.ndarray:
    """River swim's kernel ``P[..., s, a, s']`` at every current ``c`` of an array (module docstring).

    Parameters
    ----------
    current : ndarray
        Current strengths ``c``, any shape ``(...)``.
    n_states : int
        River sections ``n >= 2``.
    upstream, swept : float or ndarray
        ``u`` and ``w``, broadcast against ``current``; ``u + w <= 1``.

    Returns
    -------
    ndarray, shape ``(..., n, 2, n)``
        The kernel rows.
    """
    c = np.asarray(current, dtype=float)
    up = (np.asarray(upstream, dtype=float) * (1 - c))[..., None]
    down = (np.asarray(swept, dtype=float) * c)[..., None]
    S = n_states
    s = np.arange(S)
    P = np.zeros((*np.broadcast(c, up[..., 0]).shape, S, 2, S))
    P[..., s, LEFT, np.maximum(s - 1, 0)] = 1.0
    # np.add.at: at the banks two of the three moves land on the same section
    for target, prob in ((np.minimum(s + 1, S - 1), up), (np.maximum(s - 1, 0), down), (s, 1.0 - up - down)):
        np.add.at(P, (..., s, RIGHT, target), np.broadcast_to(prob, (*P.shape[:-3], S)))
    return P


def river_reward(n_states: int) -> np.ndarray:
    """River swim's rewards ``r[s, a]``: 0.005 for resting at the downstream bank, 1 at the upstream end.

    Parameters
    ----------
    n_states : int
        River sections.

    Returns
    -------
    ndarray, shape ``(n, 2)``
        The rewards (left, right).
    """
    reward = np.zeros((n_states, 2))
    reward[0, LEFT] = 0.005
    reward[n_states - 1, RIGHT] = 1.0
    return reward


def river_start(n_states: int) -> np.ndarray:
    """River swim's start distribution: uniform on the two downstream sections.

    Parameters
    ----------
    n_states : int
        River sections.

    Returns
    -------
    ndarray, shape ``(n,)``
        The distribution.
    """
    start = np.zeros(n_states)
    start[: min(2, n_states)] = 1.0 / min(2, n_states)
    return start


def river_swim(
    n_states: int = 6,
    n_psi: int = 11,
    gamma: float = 0.95,
    current: tuple[float, float] = (0.0, 1.0),
    upstream: float = 0.7,
    swept: float = 0.1,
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
    upstream, swept : float
        ``u`` and ``w`` of the module docstring, ``u, w >= 0``, ``u + w <= 1``.

    Returns
    -------
    ParametricMDP
        The model (dense kernel, rewards independent of psi, start uniform on the two downstream sections).
    """
    if n_states < 2:
        raise ValueError(f"n_states must be >= 2, got {n_states}")
    if not (upstream >= 0 and swept >= 0 and upstream + swept <= 1):
        raise ValueError(f"upstream and swept must be >= 0 with upstream + swept <= 1, got {upstream!r}, {swept!r}")
    lo, hi = current
    space = ParamSpace(["current"], [lo], [hi], [min(max(0.5, lo), hi)])
    require_dense_memory(int(n_psi), n_states, 2, f"river swim with {n_psi} psi points")
    points = space.grid(n_psi)
    P = river_kernel(points[:, 0], n_states, upstream, swept)
    return ParametricMDP(
        space,
        points,
        P,
        river_reward(n_states),
        gamma,
        start=river_start(n_states),
        grid_shape=(n_psi,),
        info={"model": "river_swim"},
    )
