"""Futures of the episode in flight, simulated from a copy of the env: what the simulating natures score with.

:class:`Rollouts` continues the real env's episode ``n`` times at once, every future from the env's current state
with the agent's action ``a_t`` already chosen. In future ``i`` psi moves at its ``k``-th step by the move
``x_{i,k} in [-1, 1]^d`` through the real env's ball and step rule,

    psi_{k+1} = proj_Psi(psi_k + ball.action_to_b(x_{i,k})),

the frozen agent acting on each future's own observations (one batched policy call a step for all of them), until
the episode ends (terminated, or truncated by the time limit) or ``steps`` steps. It returns each future's
undiscounted return ``sum_k r_k`` and length.

Two backends give the same numbers:

- any env built by :func:`tcmdp.deep.envs.make_env`: scratch envs of the same id and observation variant, the real
  env's state copied into each (:func:`copy_state`), each stepped by its own
  wrapped ``step``;
- Pendulum-v1: gymnasium's ``PendulumEnv.step`` vectorised over the futures in numpy, operation for operation in
  the same dtypes; the squares go element by element through numpy's scalar power, as in gymnasium's scalar code,
  because an array's ``x**2`` rounds differently in a few cases in 10^4. Each future is bit for bit the scratch
  env's (tested), and the backend is about ten times cheaper per step than the scratch envs.

What the futures assume of the env. A future is the episode the real env would play under the same moves when the
env is deterministic after reset and the policy's rows do not depend on the batch: gymnasium's MuJoCo envs and
Pendulum-v1 draw no random numbers in ``step``, and :func:`tcmdp.deep.evaluation.policy.rowwise_policy` (what the
protocols evaluate) gives each row its one-observation forward bit for bit. With a stochastic env (or a policy
whose rows depend on the batch) a future is one sample, and a score built on it an estimate.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.classic_control.pendulum import PendulumEnv
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.wrappers import TimeLimit

from tcmdp import Ball
from tcmdp.deep.envs import ParametricEnv, StackedObs, TCNature, make_env
from tcmdp.deep.envs.observations import OBS_WRAPPERS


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


def layer(env: gym.Env, kind: type) -> Any:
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
    source, target = layer(src, ParametricEnv), layer(dst, ParametricEnv)
    target.set_psi(source.get_psi())
    source, target = layer(src, TimeLimit), layer(dst, TimeLimit)
    target._elapsed_steps, target._max_episode_steps = source._elapsed_steps, source._max_episode_steps
    source, target = layer(src, StackedObs), layer(dst, StackedObs)
    if source is not None:
        target._prev = source._prev.copy()
    base, scratch = src.unwrapped, dst.unwrapped
    if isinstance(base, MujocoEnv):
        mujoco.mj_copyData(scratch.data, scratch.model, base.data)
    else:
        scratch.state = np.array(base.state, copy=True)


def steps_left(env: gym.Env) -> int:
    """Steps until ``env``'s time limit truncates the episode."""
    limit = layer(env, TimeLimit)
    if limit is None or limit._max_episode_steps is None:
        raise ValueError(f"a simulating nature needs an env with a time limit (make_env adds one), got {env}")
    return int(limit._max_episode_steps - limit._elapsed_steps)


def boundary_samples(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    """``n`` random moves on the boundary of ``[-1, 1]^d`` (a Gaussian direction scaled to the cube's surface)."""
    g = rng.standard_normal((n, d))
    return g / np.maximum(np.abs(g).max(axis=1, keepdims=True), 1e-12)


def held(moves: np.ndarray) -> Callable[[int], np.ndarray]:
    """The schedule that keeps each future's move ``moves[i]`` (shape ``(n, d)``) at every step."""
    return lambda k: moves


def piecewise(schedules: np.ndarray, t0: int, segment: int) -> Callable[[int], np.ndarray]:
    """The schedule of piecewise-constant move sequences ``schedules`` (shape ``(n, K, d)``, segment ``j`` held
    over episode steps ``[j segment, (j + 1) segment)``), for futures that start at episode step ``t0``."""
    last = schedules.shape[1] - 1
    return lambda k: schedules[:, min((t0 + k) // segment, last)]


class Rollouts:
    """The frozen agent's futures from the real env's state (module docstring).

    Parameters
    ----------
    policy
        The frozen agent, batched: ``obs (n, obs_dim) -> actions (n, act_dim)``.
    vectorise
        Whether Pendulum-v1's futures take the vectorised backend (False: scratch envs, the reference it is
        tested against).

    Notes
    -----
    :meth:`cost` counts simulator steps (each one step of the env, for example ``frame_skip`` MuJoCo steps) and
    batched policy calls since the last :meth:`reset_cost`.
    """

    def __init__(self, policy: Callable[[np.ndarray], np.ndarray], vectorise: bool = True) -> None:
        self.policy, self.vectorise = policy, vectorise
        self._kind: tuple[str, str] | None = None
        self._scratch: list[gym.Env] = []
        self.sim_steps = self.calls = self.rows = 0

    def _bind(self, env: gym.Env, n: int) -> None:
        nature = layer(env, TCNature)
        if nature is None:
            raise ValueError(f"a simulating nature plays in an env built with nature='tc', got {env}")
        self.ball: Ball = nature.ball
        self.space = nature.param_space
        name = env.unwrapped.spec.id
        variant = next(v for v, wrapper in OBS_WRAPPERS.items() if isinstance(env, wrapper))
        if self._kind != (name, variant):
            self.close()
            self._kind, self.variant = (name, variant), variant
        self.vectorised = self.vectorise and isinstance(env.unwrapped, PendulumEnv)
        if not self.vectorised:
            while len(self._scratch) < n:
                scratch = make_env(name, variant=variant)
                scratch.reset(seed=len(self._scratch))  # gymnasium's order check: a step needs a reset first
                self._scratch.append(scratch)

    def close(self) -> None:
        """Close the scratch envs."""
        for scratch in self._scratch:
            scratch.close()
        self._scratch = []

    def simulate(
        self, env: gym.Env, a: np.ndarray, moves: Callable[[int], np.ndarray], n: int, steps: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``n`` futures of ``env``'s episode from its current state; ``env`` is only read.

        Parameters
        ----------
        env
            The real env, built with ``nature="tc"``.
        a
            The agent's action for the step about to be taken (the first step of every future).
        moves
            ``moves(k)``: the moves ``(n, d)`` of the futures' ``k``-th step (:func:`held`, :func:`piecewise`).
        n
            How many futures.
        steps
            At most this many steps (default: to the episode's end).

        Returns
        -------
        tuple of ndarray
            ``(returns, lengths, alive)``: each future's return, its steps, and whether its episode goes on after
            them (neither terminated nor truncated).
        """
        self._bind(env, n)
        left = steps_left(env)
        steps = left if steps is None else min(steps, left)
        psi = np.repeat(env.get_wrapper_attr("get_psi")()[None], n, axis=0)
        actions = np.repeat(np.asarray(a)[None], n, axis=0)
        step = self._pendulum(env, n) if self.vectorised else self._scratch_step(env, n)
        totals, lengths = np.zeros(n), np.zeros(n, dtype=int)
        alive = np.ones(n, dtype=bool)
        obs = None
        for k in range(steps):
            idx = np.flatnonzero(alive)
            if k > 0:
                actions[idx] = self.policy(obs[idx])
                self.calls, self.rows = self.calls + 1, self.rows + len(idx)
            x = np.asarray(moves(k), dtype=float)  # the real env's nature takes x in float64 too
            # Ball.step's arithmetic without its checks: every move is in the cube and psi stays in the box.
            psi = self.ball.advance(self.space, psi, self.ball.action_to_b(x, self.space.d))
            obs, r, ended = step(idx, psi, actions)
            totals[idx] += r
            lengths[idx] += 1
            alive[idx] = ~ended
            self.sim_steps += len(idx)
            if not alive.any():
                break
        return totals, lengths, alive & (lengths < left)

    def _scratch_step(self, env: gym.Env, n: int):
        scratch = self._scratch[:n]
        for s in scratch:
            copy_state(env, s)
        setters = [s.get_wrapper_attr("set_psi") for s in scratch]
        obs = np.zeros((n, *env.observation_space.shape), dtype=np.float32)

        def step(idx: np.ndarray, psi: np.ndarray, actions: np.ndarray):
            rewards, ended = np.zeros(len(idx)), np.zeros(len(idx), dtype=bool)
            for j, i in enumerate(idx.tolist()):
                setters[i](psi[i])
                obs[i], r, terminated, truncated, _ = scratch[i].step(actions[i])
                rewards[j], ended[j] = float(r), terminated or truncated
            return obs, rewards, ended

        return step

    def _pendulum(self, env: gym.Env, n: int):
        base: PendulumEnv = env.unwrapped
        th = np.full(n, base.state[0], dtype=float)
        thdot = np.full(n, base.state[1], dtype=float)
        g, dt, max_torque, max_speed = base.g, base.dt, base.max_torque, base.max_speed
        low, width = self.space.low, self.space.width
        stacked = layer(env, StackedObs)
        prev = None if stacked is None else np.repeat(stacked._prev[None], n, axis=0)
        a_low = None if stacked is None else stacked._a_low
        a_high = None if stacked is None else stacked._a_high
        variant = self.variant
        pi = np.pi

        def step(idx: np.ndarray, psi: np.ndarray, actions: np.ndarray):
            nonlocal th, thdot, prev
            t, w = th[idx], thdot[idx]
            m, l = psi[idx, 0].tolist(), psi[idx, 1].tolist()
            # gymnasium's PendulumEnv.step, each line over the futures: u is float32 as the agent's action is.
            u = np.clip(actions[idx, 0], -max_torque, max_torque)
            norm = ((t + pi) % (2 * pi)) - pi
            u2 = np.array([v**2 for v in u], dtype=np.float32)
            costs = _squares(norm) + 0.1 * _squares(w) + 0.001 * u2
            gravity = np.array([3 * g / (2 * li) for li in l])
            inertia = np.array([3.0 / (mi * li**2) for mi, li in zip(m, l)]).astype(np.float32)
            new_w = w + (gravity * np.sin(t) + inertia * u) * dt
            new_w = np.clip(new_w, -max_speed, max_speed)
            new_t = t + new_w * dt
            th[idx], thdot[idx] = new_t, new_w
            s = np.stack([np.cos(new_t), np.sin(new_t), new_w], axis=1).astype(np.float32)
            if variant == "oracle":
                s = np.concatenate([s, ((psi[idx] - low) / width).astype(np.float32)], axis=1)
            elif variant == "stacked":
                a = np.clip(actions[idx].astype(np.float32), a_low, a_high)
                state, s = s, np.concatenate([s, prev[idx], a], axis=1)
                prev[idx] = state
            out = np.zeros((n, s.shape[1]), dtype=np.float32)
            out[idx] = s
            return out, -costs, np.zeros(len(idx), dtype=bool)

        return step

    def reset_cost(self) -> None:
        """Start counting simulator steps and policy calls afresh."""
        self.sim_steps = self.calls = self.rows = 0


def per_step_cost(rollouts: Rollouts, steps: int) -> dict[str, float]:
    """A simulating nature's cost per episode step played: simulator steps, batched policy calls and their rows."""
    steps = max(steps, 1)
    return {
        "sim_steps_per_step": rollouts.sim_steps / steps,
        "policy_calls_per_step": rollouts.calls / steps,
        "policy_rows_per_step": rollouts.rows / steps,
    }


def _squares(x: np.ndarray) -> np.ndarray:
    """``x**2`` element by element through numpy's scalar power, as gymnasium's scalar code computes it."""
    return np.array([v**2 for v in x], dtype=x.dtype)
