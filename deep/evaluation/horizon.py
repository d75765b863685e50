"""A nature that plans to the end of the episode: :class:`HorizonNature` (docs/evaluation.md#the-natures).

A slow nature's harm builds up over the whole episode: one step of size L changes little, a direction held for
the rest of the episode moves psi by up to ``(T - t) L``. So every ``m`` steps (``replan_every``) this nature
scores each candidate move ``c`` by the return of the *rest of the episode* with psi moving along ``c`` at full
speed and the frozen agent acting,

    G_t(c) = sum_{k = t}^{T - 1} r_k   (psi_{k+1} = proj_Psi(psi_k + ball.action_to_b(c)) at every step k >= t),

simulated from a copy of the env's state (:class:`~tcmdp.deep.evaluation.lookahead.Rollouts`, all candidates in
lockstep), and plays the candidate of lowest ``G_t`` until the next re-plan: receding-horizon control over held
directions. The candidates are the move being played (from the first re-plan on), the zero move, the ``2^d``
corners and ``2 d`` face centres of ``[-1, 1]^d`` and ``samples`` seeded random moves on its boundary.

Why the move being played is a candidate. Let ``c*`` be the candidate played since the re-plan at ``t``. At the
next re-plan ``t + m``, ``G_{t+m}(c*)`` is exactly the rest of the episode that ``G_t(c*)`` simulated, so the
nature switches only to a move that does better from there; by induction the episode's return is at most
``min_c G_0(c)``: never less harmful than committing at ``t = 0`` to any one candidate for the whole episode.
That holds when the futures are the real episode (an env deterministic after reset, a policy whose rows do not
depend on the batch: :mod:`tcmdp.deep.evaluation.lookahead`); the tests check it, they do not assume it. With a
stochastic env the scores are one-sample estimates and the bound holds only in expectation of the estimate.

Cost. A re-plan at step ``t`` simulates ``C (T - t)`` steps for ``C`` candidates, so an episode of ``T`` steps
costs about ``C T (T / m + 1) / 2`` simulator steps and ``T (T / m + 1) / 2`` batched policy calls (fewer when
futures terminate early). The default ``m`` re-plans four times an episode (:data:`REPLANS`): on Pendulum-v1
at the study's radius, re-planning 2.5 times as often added a small fraction of the harm at well over the cost
(docs/tc_natures.md#re-planning-interval), and on MuJoCo it keeps the evaluation of a run below the cost of
training it (docs/evaluation.md#cost-of-the-natures).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from tcmdp.deep.envs import TCNature
from tcmdp.deep.evaluation.lookahead import (
    Rollouts,
    boundary_samples,
    fixed_candidates,
    held,
    layer,
    per_step_cost,
    steps_left,
)

REPLANS = 4  # re-plans per episode when replan_every is 0: every T // 4 steps


# The most futures a simulating nature runs side by side: each is a scratch env on MuJoCo, and the cost of every
# step grows with them, so a larger count is refused rather than run until it is killed.
MAX_FUTURES = 1024


def check_integer(owner: object, names: tuple[str, ...], minimum: int, maximum: int | None = None) -> None:
    """``ValueError`` naming the first field of ``owner`` among ``names`` that is not an integer in
    ``[minimum, maximum]``."""
    for name in names:
        value = getattr(owner, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
        if maximum is not None and value > maximum:
            raise ValueError(f"{name} must be at most {maximum} (its cost grows with it), got {value!r}")


def dims_mask(d: int, dims: tuple[int, ...] | None) -> np.ndarray:
    """1 on the psi dimensions ``dims`` a restricted nature moves (all when None), 0 elsewhere, as float32."""
    mask = np.ones(d, dtype=np.float32)
    if dims is not None:
        if not dims or any(not 0 <= k < d for k in dims):
            raise ValueError(f"dims must name psi dimensions among 0..{d - 1}, got {dims!r}")
        mask[:] = 0.0
        mask[list(dims)] = 1.0
    return mask


@dataclass(frozen=True)
class HorizonConfig:
    """The horizon nature's re-planning (``tcmdp evaluate --horizon-replan-every --horizon-samples``; its seed is
    the protocols' ``--seed``)."""

    replan_every: int = 0
    """m: steps between re-plans; 0 re-plans four times an episode (every T // 4 steps)."""
    samples: int = 2
    """Random candidate moves per re-plan, on the boundary of [-1, 1]^d, besides the move being played, zero, the
    corners and the face centres."""
    seed: int = 0
    """Seed of the random candidates (each episode's own stream of it)."""

    def __post_init__(self) -> None:
        check_integer(self, ("replan_every", "seed"), 0)
        check_integer(self, ("samples",), 0, MAX_FUTURES)


class HorizonNature:
    """Receding-horizon nature: every ``m`` steps, the held move whose simulated rest of the episode returns least.

    Parameters
    ----------
    policy
        The frozen agent, batched: ``obs (n, obs_dim) -> actions (n, act_dim)`` (what the episode loop calls).
    cfg
        Re-planning and candidates (default :class:`HorizonConfig`).
    dims
        The psi dimensions the nature moves (default all): the candidates' other components are 0, a nature
        restricted as an exact yardstick on a 1-D psi grid is (docs/worst_case_check.md).

    Notes
    -----
    The nature plays in any env built by ``make_env(name, nature="tc", ...)``. :meth:`cost` counts simulator
    steps and batched policy calls per episode step played; :attr:`plans` holds, per episode, the step and move of
    each re-plan.
    """

    name = "horizon"

    def __init__(
        self,
        policy: Callable[[np.ndarray], np.ndarray],
        cfg: HorizonConfig | None = None,
        dims: tuple[int, ...] | None = None,
    ) -> None:
        self.cfg = HorizonConfig() if cfg is None else cfg
        self.dims = dims
        self.rollouts = Rollouts(policy)
        self._steps = 0
        self.plans: list[list[tuple[int, list[float]]]] = []

    def reset(self, env: gym.Env, seed: int) -> None:
        """Seed the episode's random candidates from the nature's seed and the episode's ``seed``."""
        nature = layer(env, TCNature)
        if nature is None:
            raise ValueError(f"the horizon nature plays in an env built with nature='tc', got {env}")
        self.space = nature.param_space
        self._mask = dims_mask(self.space.d, self.dims)
        self._fixed = fixed_candidates(self.space.d).astype(np.float32) * self._mask
        self._rng = np.random.default_rng([self.cfg.seed, seed])
        length = steps_left(env)
        self.every = self.cfg.replan_every or max(1, length // REPLANS)
        self._t, self._move = 0, None
        self.plans.append([])

    def candidates(self) -> np.ndarray:
        """This re-plan's candidates: the move being played (after the first re-plan), then zero, the corners,
        the face centres and ``samples`` random moves on the boundary."""
        random = boundary_samples(self._rng, self.cfg.samples, self.space.d).astype(np.float32) * self._mask
        current = [] if self._move is None else [self._move[None]]
        return np.concatenate([*current, self._fixed, random])

    def scores(self, env: gym.Env, a: np.ndarray, moves: np.ndarray) -> np.ndarray:
        """``G_t(c)`` (module docstring) of each move in ``moves``: the return of the rest of the episode from
        ``env``'s state with the agent's action ``a``, the move held; ``env`` is left as it was."""
        return self.rollouts.simulate(env, a, held(moves), len(moves))[0]

    def act(self, env: gym.Env, obs: np.ndarray, a: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """Re-plan every ``m`` steps (ties keep the move being played); otherwise the move being played."""
        if self._t % self.every == 0:
            moves = self.candidates()
            self._move = moves[int(np.argmin(self.scores(env, a, moves)))]
            self.plans[-1].append((self._t, self._move.tolist()))
        self._t += 1
        self._steps += 1
        return self._move

    def cost(self) -> dict[str, float]:
        """Per episode step played: simulator steps, batched policy calls and the rows they evaluated."""
        return per_step_cost(self.rollouts, self._steps)
