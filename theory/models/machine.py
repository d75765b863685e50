"""Machine replacement with psi = (wear rate, repair failure probability).

A machine has wear levels ``0 .. n-1`` (0 = new). Each step the operator either *operates* it (revenue
falling with wear) or *replaces* it (a fixed cost). Operating wears the machine by one level with probability
``wear`` (psi 1, per-step physical degradation) and by two levels with probability ``wear^2``; the last level is
broken (no revenue). Replacing resets to level 0, except that the new machine is faulty with probability
``fail`` (psi 2: supplier quality) and starts at level ``n // 2``. Rewards are revenues net of costs, rescaled
into [0, 1].
"""

from __future__ import annotations

import numpy as np

from tcmdp import ParamSpace
from tcmdp.theory.mdp import ParametricMDP, require_dense_memory

OPERATE, REPLACE = 0, 1


def machine_replacement(
    n_states: int = 10,
    n_psi: int | tuple[int, int] = 6,
    gamma: float = 0.95,
    wear: tuple[float, float] = (0.1, 0.6),
    fail: tuple[float, float] = (0.0, 0.4),
    replace_cost: float = 0.6,
) -> ParametricMDP:
    """Build machine replacement (module docstring) on the psi grid ``n_psi`` over ``wear x fail``.

    Parameters
    ----------
    n_states : int
        Wear levels ``n >= 3`` (the last one broken).
    n_psi : int or tuple of int
        Grid points per psi dimension (wear rate, repair failure probability).
    gamma : float
        Discount factor.
    wear : tuple of float
        Range of the wear rate.
    fail : tuple of float
        Range of the repair failure probability.
    replace_cost : float
        Cost of a replacement, before the rewards are rescaled into [0, 1].

    Returns
    -------
    ParametricMDP
        The model (dense kernel, rewards independent of psi, start at a new machine).
    """
    if n_states < 3:
        raise ValueError(f"n_states must be >= 3, got {n_states}")
    space = ParamSpace(["wear_rate", "repair_failure"], [wear[0], fail[0]], [wear[1], fail[1]])
    shape = (int(n_psi),) * 2 if np.isscalar(n_psi) else tuple(n_psi)
    require_dense_memory(int(np.prod(shape, dtype=float)), n_states, 2, f"machine replacement on a {shape} psi grid")
    points = space.grid(shape)
    P = machine_kernel(points[:, 0], points[:, 1], n_states)
    return ParametricMDP(
        space,
        points,
        P,
        machine_reward(n_states, replace_cost),
        gamma,
        start=np.eye(n_states)[0],
        grid_shape=shape,
        info={"model": "machine_replacement"},
    )


def machine_kernel(wear: np.ndarray, fail: np.ndarray, n_states: int) -> np.ndarray:
    """Machine replacement's kernel ``P[..., s, a, s']`` at every ``(wear, fail)`` pair of two arrays.

    Parameters
    ----------
    wear, fail : ndarray
        Wear rates and repair failure probabilities, broadcast together to a shape ``(...)``.
    n_states : int
        Wear levels ``n >= 3``.

    Returns
    -------
    ndarray, shape ``(..., n, 2, n)``
        The kernel rows.
    """
    p, f = np.broadcast_arrays(np.asarray(wear, dtype=float), np.asarray(fail, dtype=float))
    S = n_states
    s = np.arange(S)
    P = np.zeros((*p.shape, S, 2, S))
    p, f, two = p[..., None], f[..., None], (p * p)[..., None]
    # np.add.at: near the broken level the one- and two-level moves land on the same level
    moves = ((np.minimum(s + 2, S - 1), OPERATE, two), (np.minimum(s + 1, S - 1), OPERATE, p - two))
    moves += ((s, OPERATE, 1 - p), (np.zeros_like(s), REPLACE, 1 - f), (np.full_like(s, S // 2), REPLACE, f))
    for target, a, prob in moves:
        np.add.at(P, (..., s, a, target), np.broadcast_to(prob, (*P.shape[:-3], S)))
    return P


def machine_reward(n_states: int, replace_cost: float = 0.6) -> np.ndarray:
    """Machine replacement's rewards ``r[s, a]``: revenue falling with wear, a replacement's cost, into [0, 1].

    Parameters
    ----------
    n_states : int
        Wear levels ``n >= 3``.
    replace_cost : float
        Cost of a replacement, before the rescaling.

    Returns
    -------
    ndarray, shape ``(n, 2)``
        The rewards (operate, replace).
    """
    revenue = np.linspace(1.0, 0.2, n_states)
    revenue[-1] = 0.0
    raw = np.stack([revenue, np.full(n_states, 1.0 - replace_cost)], axis=1)
    return (raw - raw.min()) / (raw.max() - raw.min())
