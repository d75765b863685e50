"""Natures: the time constraint, schedules, RARL; check_env over every combination; reproducibility."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

from tcmdp import PARAM_SPACES, SCHEDULES, Ball, make_schedule
from tcmdp.deep.envs import ENV_NAMES, NATURE_KINDS, VARIANTS, make_env
from tcmdp.deep.envs.parametric import stream_rng

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
SCHEDULE_NAMES = sorted(SCHEDULES)


def _combinations():
    i = 0
    for name in ENV_NAMES:
        for nature in NATURE_KINDS:
            for variant in VARIANTS:
                # Cycle through the schedules so that every one is checked somewhere.
                schedule = SCHEDULE_NAMES[i % len(SCHEDULE_NAMES)] if nature == "schedule" else None
                i += nature == "schedule"
                yield name, nature, variant, schedule


@pytest.mark.parametrize(("name", "nature", "variant", "schedule"), list(_combinations()))
def test_check_env_passes(name, nature, variant, schedule):
    env = make_env(name, nature=nature, variant=variant, schedule=schedule)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)


@settings(max_examples=30, deadline=None)
@given(
    name=st.sampled_from(["Pendulum-v1", "Hopper-v5"]),
    radius=st.sampled_from([0.0, 0.01, 0.2, 1.0, 5.0]),
    norm=st.sampled_from(["inf", "2"]),
    units=st.sampled_from(["normalized", "raw"]),
    seed=st.integers(0, 2**16),
    xs=st.lists(st.lists(st.floats(-3, 3), min_size=3, max_size=3), min_size=1, max_size=40),
)
def test_tc_nature_respects_the_ball_and_the_box(name, radius, norm, units, seed, xs):
    ball = Ball(radius, norm=norm, units=units)
    env = make_env(name, nature="tc", ball=ball)
    space = PARAM_SPACES[name]
    agent = np.zeros(env.action_space[0].shape, np.float32)
    _, info = env.reset(seed=seed)
    for x in xs:
        _, _, terminated, _, new = env.step((agent, np.array(x[: space.d])))
        np.testing.assert_array_equal(new["psi_prev"], info["psi"])
        assert space.contains(new["psi"])
        assert ball.length(space, new["psi"] - new["psi_prev"]) <= radius * (1 + 1e-9) + 1e-12
        info = new
        if terminated:
            break


def test_tc_physics_steps_under_the_new_psi():
    """The step order (docs/design.md#the-game): psi_{t+1} is written, THEN the physics steps with a_t."""
    space = PARAM_SPACES["Pendulum-v1"]
    p0, x = np.array([1.0, 1.0]), np.array([1.0, -1.0])
    a = np.array([2.0], np.float32)
    tc = make_env("Pendulum-v1", nature="tc", ball=Ball(0.5))
    tc.reset(seed=3, options={"psi": p0})
    obs_tc, _, _, _, info = tc.step((a, x))
    p1 = info["psi"]
    np.testing.assert_allclose(p1, space.project(p0 + 0.5 * x * space.width))
    for psi, same in ((p1, True), (p0, False)):
        plain = make_env("Pendulum-v1")
        plain.reset(seed=3, options={"psi": p0})
        plain.get_wrapper_attr("set_psi")(psi)
        obs = plain.step(a)[0]
        assert np.array_equal(obs, obs_tc) is same


def test_tc_nature_moves_psi_by_exactly_l_when_pushed_inward():
    env = make_env("Hopper-v5", nature="tc", psi0="nominal", ball=Ball(0.02))
    space = PARAM_SPACES["Hopper-v5"]
    env.reset(seed=0, options={"psi": space.denormalize([0.5, 0.5, 0.5])})
    _, _, _, _, info = env.step((np.zeros(3), np.array([1.0, -1.0, 0.0])))
    np.testing.assert_allclose(space.normalize(info["psi"]), [0.52, 0.48, 0.5])


@pytest.mark.parametrize("schedule", SCHEDULE_NAMES)
def test_schedule_nature_follows_the_schedule(schedule):
    space = PARAM_SPACES["Walker2d-v5"]
    env = make_env("Walker2d-v5", nature="schedule", schedule=schedule, ball=Ball(0.05), max_episode_steps=50)
    reference = make_schedule(schedule, space, ball=Ball(0.05), horizon=50)
    reference.reset(stream_rng(11, 1))
    _, info = env.reset(seed=11)
    np.testing.assert_array_equal(info["psi"], reference.psi(0))
    for t in range(1, 20):
        _, _, terminated, _, info = env.step(np.zeros(6))
        np.testing.assert_array_equal(info["psi"], reference.psi(t))
        np.testing.assert_array_equal(info["psi_prev"], reference.psi(t - 1))
        if terminated:
            break
    with pytest.raises(ValueError, match="schedule: it sets psi_0"):
        env.reset(options={"psi": space.nominal})


def test_rarl_covers_the_box_and_clips():
    env = make_env("Ant-v5", nature="rarl")
    space = PARAM_SPACES["Ant-v5"]
    env.reset(seed=0)
    for x, u in [([-1, -1, -1], 0.0), ([1, 1, 1], 1.0), ([5, 5, 5], 1.0), ([0, 0, 0], 0.5)]:
        _, _, _, _, info = env.step((np.zeros(8), np.array(x, float)))
        np.testing.assert_allclose(info["u"], np.full(3, u), atol=1e-7)
        assert space.contains(info["psi"])


def test_truncation_is_not_termination():
    env = make_env("Pendulum-v1", max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(1, np.float32))[2:4] for _ in range(5)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def _episode(env, seed, actions):
    obs, info = env.reset(seed=seed)
    observations, psis = [obs], [info["psi"]]
    for a in actions:
        obs, _, terminated, truncated, info = env.step(a)
        observations.append(obs)
        psis.append(info["psi"])
        if terminated or truncated:
            break
    return np.array(observations), np.array(psis)


@pytest.mark.parametrize(
    ("nature", "kwargs"),
    [
        ("none", {}),
        ("schedule", {"schedule": "random"}),
        ("schedule", {"schedule": "cosine"}),
        ("tc", {}),
        ("rarl", {}),
    ],
)
def test_same_seed_same_psi_path_and_observations(nature, kwargs):
    make = lambda: make_env("Hopper-v5", nature=nature, variant="oracle", **kwargs)  # noqa: E731
    env_a, env_b = make(), make()
    rng = np.random.default_rng(0)
    agent = rng.uniform(-0.3, 0.3, (30, 3))
    adversary = rng.uniform(-1, 1, (30, 3))
    actions = [(a, x) for a, x in zip(agent, adversary)] if nature in ("tc", "rarl") else list(agent)
    obs_a, psi_a = _episode(env_a, 5, actions)
    obs_b, psi_b = _episode(env_b, 5, actions)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(psi_a, psi_b)
    # And the seed matters: same env, another seed, another start.
    obs_c, psi_c = _episode(env_a, 6, actions)
    assert not np.array_equal(obs_c[0], obs_a[0])
    assert not np.array_equal(psi_c[0], psi_a[0])
    # Reseeding the used env reproduces the first run.
    obs_d, psi_d = _episode(env_a, 5, actions)
    np.testing.assert_array_equal(obs_d, obs_a)
    np.testing.assert_array_equal(psi_d, psi_a)


def test_wrong_shaped_agent_action_is_refused():
    env = make_env("HalfCheetah-v5", nature="tc")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"agent action must have shape \(6,\)"):
        env.step((np.zeros(5), np.zeros(3)))
    assert isinstance(env.action_space, gym.spaces.Tuple)
