"""A nature that plans each move with the simulator: :class:`PlanningNature` (docs/evaluation.md#the-natures).

At each step, after the frozen agent has chosen ``a_t``, the nature scores a set of candidate moves
``x in [-1, 1]^d``: the ball's corners, the zero move, the centres of the cube's faces and a few seeded random
moves on its boundary. Each candidate ``c`` is scored by a lookahead from a copy of the env's current state
(:class:`tcmdp.deep.evaluation.lookahead.Rollouts`): the frozen agent plays on, and psi keeps moving along
``c`` (``psi_{k+1} = proj_Psi(psi_k + ball.action_to_b(c))`` at every lookahead step, so that a candidate is a
direction nature may keep to, not a single step of size L that a short lookahead can hardly tell from another),
for ``horizon`` steps or until the episode ends. The candidates' lookaheads run in lockstep, the agent's actions
for all of them in one batched call. The nature plays the candidate of lowest score, the lookahead's return

    G(c) = sum_{k < K} r_k + (T - t - K) * mean_{k < K} r_k  (the second term only if the episode goes on),

with ``K <= horizon`` the lookahead's length and ``T - t`` the steps left in the episode: a lookahead that stays
alive is extrapolated at its mean reward to the episode's end, one that terminates (a Hopper that falls) has no
future, so its lost rewards count against the agent. Without termination the extrapolation scales every score
by the same factor and changes no choice. Ties go to the zero move, then to the candidates' order.

The real env is only read. The move played goes through the real env's TC nature, and the lookahead moves psi by
the same ball and step rule, so the time constraint and the ball's units are the learned adversary's. Its
lookahead is short: at a small radius every candidate scores alike within it, and the nature falls back to the
zero move; :class:`tcmdp.deep.evaluation.horizon.HorizonNature` looks to the episode's end.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from tcmdp.deep.envs import TCNature
from tcmdp.deep.evaluation.horizon import MAX_FUTURES
from tcmdp.deep.evaluation.lookahead import (
    Rollouts,
    boundary_samples,
    fixed_candidates,
    held,
    layer,
    per_step_cost,
    steps_left,
)


@dataclass(frozen=True)
class PlanningConfig:
    """The planning nature's lookahead (``tcmdp evaluate --planning-horizon --planning-samples``; its seed is the
    protocols' ``--seed``)."""

    horizon: int = 10
    """H: lookahead steps of each candidate move (fewer where the episode ends sooner)."""
    samples: int = 4
    """Random candidate moves per step, on the boundary of [-1, 1]^d, besides the corners, zero and face centres."""
    seed: int = 0
    """Seed of the random candidates (each episode's own stream of it)."""

    def __post_init__(self) -> None:
        for name in ("horizon", "samples", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {value!r}")
        if self.horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {self.horizon!r}")
        if self.samples < 0:
            raise ValueError(f"samples must be a non-negative integer, got {self.samples!r}")
        if self.samples > MAX_FUTURES:
            raise ValueError(f"samples must be at most {MAX_FUTURES} (its cost grows with it), got {self.samples!r}")
        if self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")


class PlanningNature:
    """Nature by lookahead: each step, the candidate move whose lookahead of the frozen agent returns the least.

    Parameters
    ----------
    policy
        The frozen agent, batched: ``obs (n, obs_dim) -> actions (n, act_dim)`` (what the episode loop calls).
    cfg
        Horizon, random candidates and seed (default :class:`PlanningConfig`).

    Notes
    -----
    The nature plays in any env built by ``make_env(name, nature="tc", ...)``; its lookaheads are
    :class:`~tcmdp.deep.evaluation.lookahead.Rollouts` of the held candidates. :meth:`cost` counts simulator
    steps (each one step of the env, e.g. ``frame_skip`` MuJoCo steps) and batched policy calls, per episode step
    played.
    """

    name = "planning"

    def __init__(self, policy: Callable[[np.ndarray], np.ndarray], cfg: PlanningConfig | None = None) -> None:
        self.cfg = PlanningConfig() if cfg is None else cfg
        self.policy = policy
        self.rollouts = Rollouts(policy)
        self._steps = 0

    def reset(self, env: gym.Env, seed: int) -> None:
        """Take ``env``'s ball and seed the random candidates from the planning seed and the episode's ``seed``."""
        nature = layer(env, TCNature)
        if nature is None:
            raise ValueError(f"the planning nature plays in an env built with nature='tc', got {env}")
        self.space = nature.param_space
        self._fixed = fixed_candidates(self.space.d).astype(np.float32)
        self._rng = np.random.default_rng([self.cfg.seed, seed])

    def candidates(self) -> np.ndarray:
        """This step's candidate moves: :func:`fixed_candidates`, then ``samples`` random ones on the boundary."""
        random = boundary_samples(self._rng, self.cfg.samples, self.space.d)
        return np.concatenate([self._fixed, random.astype(np.float32)])

    def scores(self, env: gym.Env, a: np.ndarray, moves: np.ndarray) -> np.ndarray:
        """The lookahead return ``G(c)`` (module docstring) of each move in ``moves``, from ``env``'s state with the
        agent's action ``a``; ``env`` is left as it was."""
        left = steps_left(env)
        totals, lengths, alive = self.rollouts.simulate(env, a, held(moves), len(moves), self.cfg.horizon)
        tail = np.where(alive, left - lengths, 0)
        return totals + tail * totals / lengths

    def act(self, env: gym.Env, obs: np.ndarray, a: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The candidate move of lowest lookahead return (:meth:`scores`)."""
        moves = self.candidates()
        self._steps += 1
        return moves[int(np.argmin(self.scores(env, a, moves)))]

    def cost(self) -> dict[str, float]:
        """Per episode step played: simulator steps, batched policy calls and the rows they evaluated."""
        return per_step_cost(self.rollouts, self._steps)
