"""Gymnasium ids for the parametric envs: ``gymnasium.make("tcmdp/Hopper-v5", nature="schedule", ...)``.

Importing :mod:`tcmdp.deep.envs` registers ``tcmdp/<name>`` for every name of ``ENV_NAMES``; the
``"tcmdp.deep.envs:tcmdp/<name>"`` form of ``gymnasium.make`` imports it first. The keyword arguments are
those of :func:`make_registered`: plain values, so that they survive ``env.spec``, pickling and
``gymnasium.make(env.spec)``::

    import gymnasium, tcmdp.deep.envs
    env = gymnasium.make("tcmdp/Hopper-v5", nature="schedule", schedule="cosine", radius=0.1, variant="oracle")
    env.spec.kwargs          # {"nature": "schedule", "schedule": "cosine", "radius": 0.1, "variant": "oracle", ...}
    vec = gymnasium.make_vec("tcmdp/Pendulum-v1", num_envs=8, vectorization_mode="sync", psi0="uniform")

``gymnasium.make(..., max_episode_steps=T)`` adds gymnasium's ``TimeLimit`` outside the env (it truncates, and a
named schedule keeps its own horizon); ``horizon=T`` sets the env's own episode length, the one a named schedule
is built for.
"""

from __future__ import annotations

import copy
import functools

import gymnasium as gym
from gymnasium.envs.registration import EnvSpec

from tcmdp import Ball
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS
from tcmdp.deep.envs.factory import ENV_NAMES, make_env

NAMESPACE = "tcmdp"
ENV_IDS = tuple(f"{NAMESPACE}/{name}" for name in ENV_NAMES)


class RegisteredEnv(gym.Wrapper):
    """The outermost layer of an env built from a ``tcmdp/`` id: its ``spec`` is the registered one.

    ``gymnasium.make`` writes the spec it built into ``env.unwrapped.spec`` after the entry point returns; the
    layers that :func:`~tcmdp.deep.envs.make_env` stacks would otherwise report the inner ``gym.make(name)`` spec
    followed by one wrapper spec per layer (whose kwargs hold objects such as a ``Schedule``), which
    ``gymnasium.make(env.spec)`` cannot rebuild. The layers are the entry point's own, so the spec leaves them out.
    """

    @property
    def spec(self) -> EnvSpec | None:
        spec = self.unwrapped.spec
        if spec is None or not spec.id.startswith(f"{NAMESPACE}/"):
            return None
        return copy.deepcopy(spec)


def make_registered(
    name: str,
    nature: str = "none",
    variant: str = "vanilla",
    psi0: str = "uniform",
    schedule: str | None = None,
    radius: float = DEFAULT_RADIUS,
    norm: str = "inf",
    units: str = DEFAULT_UNITS,
    horizon: int | None = None,
    render_mode: str | None = None,
) -> gym.Env:
    """The entry point of ``tcmdp/<name>``: :func:`~tcmdp.deep.envs.make_env` with plain-valued arguments.

    Parameters
    ----------
    name
        An env of ``ENV_NAMES`` (fixed by the id).
    nature, variant, psi0
        As in :func:`~tcmdp.deep.envs.make_env`: who moves psi ("none", "schedule", "tc", "rarl"), what the agent
        observes ("vanilla", "stacked", "oracle"), the psi_0 rule ("uniform": domain randomisation, "nominal").
    schedule
        A name of ``tcmdp.SCHEDULES``, exactly when ``nature="schedule"``.
    radius, norm, units
        The ball ``Ball(radius, norm, units)`` of a named schedule and of nature "tc" (the time constraint L).
    horizon
        The env's episode length and a named schedule's horizon (default gymnasium's: 1000 for MuJoCo, 200 for
        Pendulum).
    render_mode
        Passed to the inner ``gymnasium.make(name)``.

    Returns
    -------
    gymnasium.Env
        The env of ``make_env`` inside a :class:`RegisteredEnv`.
    """
    if schedule is not None and not isinstance(schedule, str):
        raise ValueError(f"schedule must be a name of tcmdp.SCHEDULES for a registered id, got {schedule!r}")
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1):
        raise ValueError(f"horizon must be a positive integer or None, got {horizon!r}")
    ball = Ball(radius, norm, units)
    env = make_env(name, nature, variant, psi0, ball, schedule, horizon, render_mode=render_mode)
    return RegisteredEnv(env)


def register_envs() -> None:
    """Register ``tcmdp/<name>`` for every name of ``ENV_NAMES`` (again, harmlessly, on a second call)."""
    for name, env_id in zip(ENV_NAMES, ENV_IDS):
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=functools.partial(make_registered, name))
