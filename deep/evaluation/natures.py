"""Nature policies of the TC worst-case protocol: who plays ``x_t`` against the frozen agent.

A nature policy plays nature's side of the TC game (docs/design.md#the-game) in an env built with
``make_env(name, nature="tc", ball=ball)``: at each step, after the frozen agent has chosen ``a_t``, it picks
``x_t in [-1, 1]^d``, and the env moves ``psi_{t+1} = proj_Psi(psi_t + ball.action_to_b(x_t))``. Every nature
therefore obeys the same time constraint and units: the env's ball is the only way psi moves. A nature may read
anything in the env (the simulator's state, ``info["psi"]``) but must leave it as it found it.

The protocol's TC worst case is the lowest mean return over the natures it runs (:func:`nature_episodes` on the
same episode seeds for each), and each nature's own number is reported beside it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import gymnasium as gym
import numpy as np


class Nature(Protocol):
    """A nature policy: ``reset`` at each episode's start, then ``act`` once per step before ``env.step``."""

    name: str
    """The nature's name in result files and reports (``learned``, ``planning``, ``exact``, ``zero``)."""

    def reset(self, env: gym.Env, seed: int) -> None:
        """Start an episode of ``env`` (already reset with ``seed``)."""
        ...

    def act(self, env: gym.Env, obs: np.ndarray, a: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """``x_t in [-1, 1]^d`` for the step the agent's action ``a`` is about to take from observation ``obs``
        (``info`` is the last reset's or step's, with ``psi`` and ``u``)."""
        ...

    def cost(self) -> dict[str, float]:
        """What the nature spent so far, for example ``{"sim_steps_per_step": ...}``."""
        ...


class ZeroNature:
    """``x_t = 0``: psi stays at psi_0 for the whole episode, the reference a harmful nature must beat."""

    name = "zero"

    def __init__(self, d: int) -> None:
        self._x = np.zeros(d, dtype=np.float32)

    def reset(self, env: gym.Env, seed: int) -> None:
        pass

    def act(self, env: gym.Env, obs: np.ndarray, a: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return self._x

    def cost(self) -> dict[str, float]:
        return {"sim_steps_per_step": 0.0}


def nature_episodes(
    env: gym.Env,
    policy: Callable[[np.ndarray], np.ndarray],
    nature: Nature,
    first_seed: int,
    n: int,
    starts: np.ndarray | None = None,
) -> np.ndarray:
    """Returns of ``n`` episodes of the frozen ``policy`` against ``nature``, seeds ``first_seed + e``.

    Parameters
    ----------
    env
        An env built with ``nature="tc"``: its action is the pair ``(a_t, x_t)``.
    policy
        The frozen agent, ``obs (n, obs_dim) -> actions (n, act_dim)``.
    nature
        Who plays ``x_t``.
    first_seed, n
        Episode ``e`` is reset with seed ``first_seed + e``.
    starts
        psi_0 of each episode, shape ``(n, d)`` (reset option ``"psi"``); ``None`` leaves it to the env's psi_0
        rule, which draws it from the episode's seed.

    Returns
    -------
    numpy.ndarray
        The ``n`` undiscounted episodic returns ``sum_t r_t``.
    """
    if starts is not None and np.shape(starts)[0] != n:
        raise ValueError(f"starts must hold one psi_0 per episode ({n}), got shape {np.shape(starts)}")
    returns = np.empty(n)
    for e in range(n):
        options = None if starts is None else {"psi": np.asarray(starts[e], dtype=float)}
        obs, info = env.reset(seed=first_seed + e, options=options)
        nature.reset(env, first_seed + e)
        total, done = 0.0, False
        while not done:
            a = policy(obs[None])[0]
            x = nature.act(env, obs, a, info)
            obs, r, terminated, truncated, info = env.step((a, x))
            total += float(r)
            done = terminated or truncated
        returns[e] = total
    return returns
