"""A nature that plans each move with the simulator: :class:`PlanningNature` (docs/evaluation.md#the-natures).

At each step, after the frozen agent has chosen ``a_t``, the nature scores a set of candidate moves
``x in [-1, 1]^d``: the ball's corners, the zero move, the centres of the cube's faces and a few seeded random
moves on its boundary. Each candidate ``c`` is scored by a lookahead from a copy of the env's current state
(the simulator's state, psi, the time limit's step count, a stacked observation's history) in a scratch env:
the frozen agent plays on, and psi keeps moving along ``c`` (``psi_{k+1} = proj_Psi(psi_k + ball.action_to_b(c))``
at every lookahead step, so that a candidate is a direction nature may keep to, not a single step of size L that a
short lookahead can hardly tell from another), for ``horizon`` steps or until the episode ends. The candidates'
lookaheads run in
lockstep, the agent's actions for all of them in one batched call. The nature plays the candidate of lowest
score, the lookahead's return

    G(c) = sum_{k < K} r_k + (T - t - K) * mean_{k < K} r_k  (the second term only if the episode goes on),

with ``K <= horizon`` the lookahead's length and ``T - t`` the steps left in the episode: a lookahead that stays
alive is extrapolated at its mean reward to the episode's end, one that terminates (a Hopper that falls) has no
future, so its lost rewards count against the agent. Without termination the extrapolation scales every score
by the same factor and changes no choice. Ties go to the zero move, then to the candidates' order.

The real env is only read: its state is copied out with ``mujoco.mj_copyData`` (MuJoCo) or ``state`` (Pendulum)
into scratch envs built by :func:`tcmdp.deep.envs.make_env` with the real one's id and observation variant. The
move played goes through the real env's TC nature, and the lookahead moves psi by the same ball and step rule,
so the time constraint and the ball's units are the learned adversary's.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.wrappers import TimeLimit

from tcmdp.deep.envs import ParametricEnv, StackedObs, TCNature, make_env
from tcmdp.deep.envs.observations import OBS_WRAPPERS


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
        if self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")


def fixed_candidates(d: int) -> np.ndarray:
    """The zero move, the ``2^d`` corners and the ``2 d`` face centres of ``[-1, 1]^d``, in that order.

    Examples
    --------
    >>> fixed_candidates(1).tolist()
    [[0.0], [-1.0], [1.0]]
    >>> fixed_candidates(2).shape
    (9, 2)
    """
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=d)))
    faces = np.concatenate([-np.eye(d), np.eye(d)]) if d > 1 else np.empty((0, d))  # in 1-d the faces are corners
    return np.concatenate([np.zeros((1, d)), corners, faces])


def _layer(env: gym.Env, kind: type) -> Any:
    """The wrapper (or env) of type ``kind`` in ``env``'s stack, or None."""
    while not isinstance(env, kind):
        if not isinstance(env, gym.Wrapper):
            return None
        env = env.env
    return env


def copy_state(src: gym.Env, dst: gym.Env) -> None:
    """Make ``dst`` continue exactly as ``src`` would: same simulator state, psi, step count and observation history.

    Both envs must be built by :func:`tcmdp.deep.envs.make_env` with the same env id and observation variant (their
    natures may differ). ``src`` is only read.

    Parameters
    ----------
    src
        The env whose state is copied.
    dst
        A scratch env of the same id and observation variant.
    """
    source, target = _layer(src, ParametricEnv), _layer(dst, ParametricEnv)
    target.set_psi(source.get_psi())
    source, target = _layer(src, TimeLimit), _layer(dst, TimeLimit)
    target._elapsed_steps, target._max_episode_steps = source._elapsed_steps, source._max_episode_steps
    source, target = _layer(src, StackedObs), _layer(dst, StackedObs)
    if source is not None:
        target._prev = source._prev.copy()
    base, scratch = src.unwrapped, dst.unwrapped
    if isinstance(base, MujocoEnv):
        mujoco.mj_copyData(scratch.data, scratch.model, base.data)
    else:
        scratch.state = np.array(base.state, copy=True)


def steps_left(env: gym.Env) -> int:
    """Steps until ``env``'s time limit truncates the episode."""
    limit = _layer(env, TimeLimit)
    return int(limit._max_episode_steps - limit._elapsed_steps)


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
    The nature plays in any env built by ``make_env(name, nature="tc", ...)``; at its first episode in an env of
    another id or observation variant it builds its scratch envs, with nature "none": it moves their psi itself
    along each candidate, by the real env's ball and step rule. :meth:`cost` counts scratch env steps (each one
    step of the env, e.g. ``frame_skip`` MuJoCo steps) and batched policy calls, per episode step played.
    """

    name = "planning"

    def __init__(self, policy: Callable[[np.ndarray], np.ndarray], cfg: PlanningConfig | None = None) -> None:
        self.cfg = PlanningConfig() if cfg is None else cfg
        self.policy = policy
        self._scratch: list[gym.Env] = []
        self._kind: tuple[str, str] | None = None  # the env id and variant the scratch envs were built for
        self._steps = self._sim_steps = self._calls = self._rows = 0

    def reset(self, env: gym.Env, seed: int) -> None:
        """Take ``env``'s ball, build scratch envs like it if needed, and seed the random candidates from the
        planning seed and the episode's ``seed``."""
        nature = _layer(env, TCNature)
        if nature is None:
            raise ValueError(f"the planning nature plays in an env built with nature='tc', got {env}")
        self.ball, self.space = nature.ball, nature.param_space
        name = env.unwrapped.spec.id
        variant = next(v for v, wrapper in OBS_WRAPPERS.items() if isinstance(env, wrapper))
        if self._kind != (name, variant):
            for scratch in self._scratch:
                scratch.close()
            fixed = fixed_candidates(self.space.d)
            self._fixed = fixed.astype(np.float32)
            self._scratch = [make_env(name, variant=variant) for _ in range(len(fixed) + self.cfg.samples)]
            for k, scratch in enumerate(self._scratch):
                scratch.reset(seed=k)  # gymnasium's order check: a step needs a reset first
            self._set_psi = [scratch.get_wrapper_attr("set_psi") for scratch in self._scratch]
            self._kind = (name, variant)
        self._rng = np.random.default_rng([self.cfg.seed, seed])

    def candidates(self) -> np.ndarray:
        """This step's candidate moves: :func:`fixed_candidates`, then ``samples`` random ones on the boundary."""
        g = self._rng.standard_normal((self.cfg.samples, self.space.d))
        random = g / np.maximum(np.abs(g).max(axis=1, keepdims=True), 1e-12)
        return np.concatenate([self._fixed, random.astype(np.float32)])

    def scores(self, env: gym.Env, a: np.ndarray, moves: np.ndarray) -> np.ndarray:
        """The lookahead return ``G(c)`` (module docstring) of each move in ``moves``, from ``env``'s state with the
        agent's action ``a``; ``env`` is left as it was."""
        n = len(moves)
        left = steps_left(env)
        horizon = min(self.cfg.horizon, left)
        totals, lengths = np.zeros(n), np.zeros(n, dtype=int)
        alive = np.ones(n, dtype=bool)
        for scratch in self._scratch[:n]:
            copy_state(env, scratch)
        psi = np.repeat(env.get_wrapper_attr("get_psi")()[None], n, axis=0)
        b = self.ball.action_to_b(moves, self.space.d)
        actions = np.repeat(np.asarray(a)[None], n, axis=0)
        obs = [None] * n
        for k in range(horizon):
            if k > 0:
                idx = np.flatnonzero(alive)
                actions[idx] = self.policy(np.stack([obs[i] for i in idx]))
                self._calls, self._rows = self._calls + 1, self._rows + len(idx)
            psi = self.ball.step(self.space, psi, b)  # the TC nature's step rule, for every candidate at once
            stepped = np.flatnonzero(alive)
            for i in stepped:
                self._set_psi[i](psi[i])
                # Truncation comes at k = left - 1, the lookahead's last step anyway: its tail is empty.
                obs[i], r, terminated, _, _ = self._scratch[i].step(actions[i])
                totals[i] += float(r)
                lengths[i] += 1
                alive[i] = not terminated
            self._sim_steps += len(stepped)
            if not alive.any():
                break
        tail = np.where(alive, left - lengths, 0)
        return totals + tail * totals / lengths

    def act(self, env: gym.Env, obs: np.ndarray, a: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The candidate move of lowest lookahead return (:meth:`scores`)."""
        moves = self.candidates()
        self._steps += 1
        return moves[int(np.argmin(self.scores(env, a, moves)))]

    def cost(self) -> dict[str, float]:
        """Per episode step played: scratch env steps, batched policy calls and the rows they evaluated."""
        steps = max(self._steps, 1)
        return {
            "sim_steps_per_step": self._sim_steps / steps,
            "policy_calls_per_step": self._calls / steps,
            "policy_rows_per_step": self._rows / steps,
        }
