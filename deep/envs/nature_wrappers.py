"""Nature: who moves psi during an episode (docs/design.md#the-game).

Each nature wraps a :class:`~tcmdp.deep.envs.parametric.ParametricEnv` (directly or under other wrappers) and
writes ``psi_{t+1}`` into the model *before* the physics steps with the agent's action ``a_t``, so that
``s_{t+1} ~ p_{psi_{t+1}}(. | s_t, a_t)`` (docs/design.md#the-game). Nature "none" (psi fixed for the
episode, including domain randomisation) needs no wrapper.

- :class:`ScheduleNature`: a ``tcmdp`` schedule (the paper's fixed adversaries) sets ``psi_t = schedule.psi(t)``;
  psi_0 is the schedule's own, so ``reset(options={"psi": ...})`` is refused.
- :class:`TCNature`: the time-constrained adversary. Action ``(a_t, x_t)`` with ``x_t in [-1, 1]^d``;
  ``b_t = ball.action_to_b(x_t)``, ``psi_{t+1} = ball.step(space, psi_t, b_t) = proj_Psi(psi_t + b_t)``.
- :class:`RARLNature`: the unconstrained per-step adversary: ``psi_{t+1} = denormalize((x_t + 1) / 2)``.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np

from tcmdp import Ball
from tcmdp.deep.envs.parametric import stream_rng
from tcmdp.schedules import Schedule


class ScheduleNature(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """psi follows ``schedule``: ``psi_0 = schedule.reset(rng)``, then ``psi_{t+1} = schedule.psi(t + 1)``.

    The schedule is copied: a schedule holds its episode's state, so two envs must never share one."""

    def __init__(self, env: gym.Env, schedule: Schedule) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, schedule=schedule)
        gym.Wrapper.__init__(self, env)
        self.schedule = copy.deepcopy(schedule)
        self._set_psi = env.get_wrapper_attr("set_psi")
        self._check_action = env.get_wrapper_attr("check_action")
        self._rng = np.random.default_rng()
        self._t = 0

    @property
    def fixed_psi(self) -> None:
        """Always None: psi_0 is the schedule's (shadows ``ParametricEnv.fixed_psi`` so pinning fails loudly)."""
        return None

    @fixed_psi.setter
    def fixed_psi(self, psi: object) -> None:
        raise ValueError(f"a {self.schedule.name!r} schedule sets psi_0; it cannot be pinned to {psi!r}")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if options and "psi" in options:
            raise ValueError(f"options['psi'] cannot be given to a {self.schedule.name!r} schedule: it sets psi_0")
        if seed is not None:
            self._rng = stream_rng(seed, 1)
        self._t = 0
        psi0 = self.schedule.reset(self._rng)
        return self.env.reset(seed=seed, options={**(options or {}), "psi": psi0})

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self._check_action(action)  # before psi moves: a refused step changes nothing
        self._t += 1
        self._set_psi(self.schedule.psi(self._t))
        return self.env.step(action)


class _AdversaryNature(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """An adversary that plays ``x_t in [-1, 1]^d`` beside the agent: ``action_space = Tuple((agent, nature))``."""

    def __init__(self, env: gym.Env, **recorded: Any) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, **recorded)
        gym.Wrapper.__init__(self, env)
        self.param_space = env.get_wrapper_attr("param_space")
        self.nature_action_space = gym.spaces.Box(-1.0, 1.0, (self.param_space.d,), np.float32)
        self.action_space = gym.spaces.Tuple((env.action_space, self.nature_action_space))
        self._check_action = env.get_wrapper_attr("check_action")
        self._get_psi = env.get_wrapper_attr("get_psi")
        self._set_psi = env.get_wrapper_attr("set_psi")

    def _split(self, action: Any) -> tuple[Any, np.ndarray]:
        if not isinstance(action, (tuple, list)) or len(action) != 2:
            raise ValueError(f"action must be a pair (agent action, nature action), got {action!r}")
        a, x = action
        try:
            self._check_action(a)
        except ValueError as exc:
            raise ValueError(f"agent {exc}") from None
        if np.shape(x) != (self.param_space.d,):
            raise ValueError(f"nature action must have shape ({self.param_space.d},), got shape {np.shape(x)}")
        x = np.asarray(x, dtype=float)
        if not np.isfinite(x).all():
            raise ValueError(f"nature action must be finite, got {x.tolist()} (the adversary produced NaN/inf)")
        return a, x

    def _next_psi(self, psi: np.ndarray, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        a, x = self._split(action)
        self._set_psi(self._next_psi(self._get_psi(), x))
        return self.env.step(a)


class TCNature(_AdversaryNature):
    """Time-constrained nature: ``psi_{t+1} = proj_Psi(psi_t + ball.action_to_b(x_t))``, so
    ``||psi_{t+1} - psi_t|| <= L`` in the ball's norm and units (docs/design.md#units)."""

    def __init__(self, env: gym.Env, ball: Ball) -> None:
        super().__init__(env, ball=ball)
        self.ball = ball

    def _next_psi(self, psi: np.ndarray, x: np.ndarray) -> np.ndarray:
        return self.ball.step(self.param_space, psi, self.ball.action_to_b(x, self.param_space.d))


class RARLNature(_AdversaryNature):
    """Unconstrained per-step nature (RARL): ``psi_{t+1} = denormalize((clip(x_t, -1, 1) + 1) / 2)``,
    anywhere in Psi."""

    def _next_psi(self, psi: np.ndarray, x: np.ndarray) -> np.ndarray:
        u = (np.clip(x, -1.0, 1.0) + 1.0) / 2.0
        return self.param_space.project(self.param_space.denormalize(u))
