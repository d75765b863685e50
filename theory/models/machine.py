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
from tcmdp.theory.mdp import ParametricMDP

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
    points = space.grid(shape)
    S, G = n_states, len(points)
    P = np.zeros((G, S, 2, S))
    for g, (p, f) in enumerate(points):
        for s in range(S):
            two = p * p
            P[g, s, OPERATE, min(s + 2, S - 1)] += two
            P[g, s, OPERATE, min(s + 1, S - 1)] += p - two
            P[g, s, OPERATE, s] += 1 - p
            P[g, s, REPLACE, 0] += 1 - f
            P[g, s, REPLACE, S // 2] += f
    revenue = np.linspace(1.0, 0.2, S)
    revenue[-1] = 0.0
    raw = np.stack([revenue, np.full(S, 1.0 - replace_cost)], axis=1)
    reward = (raw - raw.min()) / (raw.max() - raw.min())
    return ParametricMDP(
        space, points, P, reward, gamma, start=np.eye(S)[0], grid_shape=shape, info={"model": "machine_replacement"}
    )
