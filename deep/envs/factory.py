"""``make_env``: one factory for every parametric env, nature and observation variant."""

from __future__ import annotations

import math

import gymnasium as gym

from tcmdp import ENV_NAMES, PARAM_SPACES, Ball
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS
from tcmdp.deep.envs.nature_wrappers import RARLNature, ScheduleNature, TCNature
from tcmdp.deep.envs.observations import OBS_WRAPPERS
from tcmdp.deep.envs.parametric import PSI0_RULES, ParametricEnv
from tcmdp.deep.methods import VARIANTS
from tcmdp.schedules import Schedule, make_schedule

NATURE_KINDS = ("none", "schedule", "tc", "rarl")  # who moves psi in an env (its nature= argument)
DEFAULT_BALL = Ball(DEFAULT_RADIUS, units=DEFAULT_UNITS)


def _choice(field: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{field} must be one of {list(allowed)}, got {value!r}")


def make_env(
    name: str,
    nature: str = "none",
    variant: str = "vanilla",
    psi0: str = "uniform",
    ball: Ball | None = None,
    schedule: str | Schedule | None = None,
    max_episode_steps: int | None = None,
    render_mode: str | None = None,
) -> gym.Env:
    """Build ``name`` with psi (``ParametricEnv``), then the nature, then the observation variant (outermost).

    - ``nature="none"``: psi fixed for the episode by the psi_0 rule ``psi0`` ("uniform": domain
      randomisation; "nominal"), or by ``reset(options={"psi": psi})``.
    - ``nature="schedule"``: ``schedule`` (a name of ``tcmdp.SCHEDULES`` or a ``Schedule`` on this env's
      Psi) moves psi every step; a named schedule gets ``ball`` (default ``DEFAULT_BALL``: L = 0.1 normalised,
      the default of every entry point) for its radius and the episode length for its horizon. psi_0 is the schedule's.
    - ``nature="tc"``: ``action = (a_t, x_t)``, ``psi_{t+1} = proj(psi_t + ball.action_to_b(x_t))``,
      ``ball`` defaulting to ``DEFAULT_BALL``. ``nature="rarl"``: same action, psi_{t+1} anywhere in Psi.
    - ``variant``: "vanilla" ``s_t``, "stacked" ``[s_t, s_{t-1}, a_{t-1}]``, "oracle" ``[s_t, u_t]``.
    - ``max_episode_steps``: default gymnasium's (1000 for MuJoCo, 200 for Pendulum).
    - ``render_mode``: passed to ``gym.make(name)`` ("rgb_array" for videos).

    ``ball`` is ignored by natures "none" and "rarl" (a trainer may pass its configured ball to any method).
    """
    _choice("name", name, ENV_NAMES)
    _choice("nature", nature, NATURE_KINDS)
    _choice("variant", variant, VARIANTS)
    _choice("psi0", psi0, PSI0_RULES)
    if ball is not None and not isinstance(ball, Ball):
        raise ValueError(f"ball must be a tcmdp.Ball or None, got {ball!r}")
    if (schedule is None) != (nature != "schedule"):
        raise ValueError(
            f"schedule must be given exactly when nature='schedule', got schedule={schedule!r} with nature={nature!r}"
        )
    if max_episode_steps is not None and (
        isinstance(max_episode_steps, (bool, str))
        or not math.isfinite(float(max_episode_steps))
        or int(max_episode_steps) != max_episode_steps
        or max_episode_steps < 1
    ):
        raise ValueError(f"max_episode_steps must be a positive integer or None, got {max_episode_steps!r}")
    ball = DEFAULT_BALL if ball is None else ball
    space = PARAM_SPACES[name]

    base = gym.make(name, max_episode_steps=max_episode_steps, render_mode=render_mode)
    env: gym.Env = ParametricEnv(base, psi0)
    if nature == "schedule":
        if isinstance(schedule, Schedule):
            if schedule.space is not space:
                raise ValueError(f"schedule must be built on PARAM_SPACES[{name!r}], got one on {schedule.space!r}")
        else:
            schedule = make_schedule(str(schedule), space, ball=ball, horizon=base.spec.max_episode_steps)
        env = ScheduleNature(env, schedule)
    elif nature == "tc":
        env = TCNature(env, ball)
    elif nature == "rarl":
        env = RARLNature(env)
    return OBS_WRAPPERS[variant](env)
