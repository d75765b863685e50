"""What the agent observes: Vanilla ``s_t``, Oracle ``[s_t, u_t]``, Stacked ``[s_t, s_{t-1}, a_{t-1}]``.

docs/design.md#observations: ``u_t = normalize(psi_t)`` is the psi under which ``s_t`` was generated (``info["u"]``);
Stacked starts with ``s_{-1} = s_0`` and ``a_{-1} = 0``. In every variant the first ``state_dim`` entries are
the raw state ``s_t``, and observations are float32. With a nature's ``Tuple((agent, nature))`` action, the
agent's part ``action[0]`` is the one stacked. The stacked action is clipped to the agent's action box (what
the simulator applies), so the observation stays inside ``observation_space``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


def _state_box(env: gym.Env) -> gym.spaces.Box:
    space = env.observation_space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"observation wrappers need a flat Box observation space, got {space}")
    return space


def _box(*parts: tuple[np.ndarray, np.ndarray]) -> gym.spaces.Box:
    low = np.concatenate([np.asarray(lo, dtype=np.float32) for lo, _ in parts])
    high = np.concatenate([np.asarray(hi, dtype=np.float32) for _, hi in parts])
    return gym.spaces.Box(low, high, dtype=np.float32)


class VanillaObs(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """``s_t`` as float32."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)
        state = _state_box(env)
        self.state_dim = state.shape[0]
        self.observation_space = _box((state.low, state.high))

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.asarray(observation, dtype=np.float32)


class OracleObs(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``[s_t, u_t]`` with ``u_t = info["u"]``, the normalised psi of the current step."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)
        state = _state_box(env)
        d = env.get_wrapper_attr("param_space").d
        self.state_dim = state.shape[0]
        self.observation_space = _box((state.low, state.high), (np.zeros(d), np.ones(d)))

    @staticmethod
    def _obs(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return np.concatenate([np.asarray(obs, dtype=np.float32), info["u"]]).astype(np.float32, copy=False)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        return self._obs(obs, info), info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._obs(obs, info), reward, terminated, truncated, info


class StackedObs(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``[s_t, s_{t-1}, a_{t-1}]``; at reset ``[s_0, s_0, 0]``."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        super().__init__(env)
        state = _state_box(env)
        agent = env.get_wrapper_attr("agent_action_space")
        self._split = isinstance(env.action_space, gym.spaces.Tuple)
        self._a_low = agent.low.astype(np.float32)
        self._a_high = agent.high.astype(np.float32)
        self.state_dim = state.shape[0]
        self.observation_space = _box((state.low, state.high), (state.low, state.high), (agent.low, agent.high))
        self._prev = np.zeros(self.state_dim, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        s = np.asarray(obs, dtype=np.float32)
        self._prev = s
        return np.concatenate([s, s, np.zeros_like(self._a_low)]), info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        a = action[0] if self._split else action
        a = np.clip(np.asarray(a, dtype=np.float32), self._a_low, self._a_high)
        s = np.asarray(obs, dtype=np.float32)
        out = np.concatenate([s, self._prev, a])
        self._prev = s
        return out, reward, terminated, truncated, info


OBS_WRAPPERS: dict[str, type[gym.Wrapper]] = {"vanilla": VanillaObs, "stacked": StackedObs, "oracle": OracleObs}
