"""The gymnasium ids ``tcmdp/<name>``: make, make_vec, the ``module:id`` form, spec round-trips, check_env."""

import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from tcmdp import Ball
from tcmdp.deep.envs import ENV_IDS, ENV_NAMES, make_env

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

GYM_KWARGS = {"nature": "schedule", "schedule": "cosine", "radius": 0.1, "variant": "oracle"}


def _rollout(env, seed, steps=30):
    """Observations and rewards of ``steps`` steps with actions drawn from a seeded action space."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out, rewards = [obs], []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        out.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(out), np.array(rewards)


def test_every_env_name_has_an_id_in_the_registry():
    assert ENV_IDS == tuple(f"tcmdp/{name}" for name in ENV_NAMES)
    for env_id in ENV_IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env_passes_on_every_id(env_id):
    # Rendering is skipped: check_env opens a "human" window for MuJoCo, and this machine has no display.
    check_env(gym.make(env_id), skip_render_check=True)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"nature": "tc", "variant": "stacked", "radius": 0.05},
        {"nature": "rarl", "variant": "oracle"},
        {"nature": "schedule", "schedule": "logarithmic", "variant": "stacked", "psi0": "nominal"},
        {"psi0": "nominal", "variant": "oracle", "norm": "2", "units": "raw"},
    ],
)
@pytest.mark.parametrize("env_id", ["tcmdp/Pendulum-v1", "tcmdp/Hopper-v5"])
def test_check_env_passes_under_every_nature_and_variant(env_id, kwargs):
    check_env(gym.make(env_id, **kwargs), skip_render_check=True)


def test_gym_make_with_keywords_is_make_env_with_the_same_arguments():
    env = gym.make("tcmdp/Hopper-v5", **GYM_KWARGS)
    ref = make_env("Hopper-v5", nature="schedule", schedule="cosine", ball=Ball(0.1), variant="oracle")
    assert env.observation_space == ref.observation_space
    assert env.action_space == ref.action_space
    a, ra = _rollout(env, seed=5)
    b, rb = _rollout(ref, seed=5)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)
    assert env.get_wrapper_attr("schedule").name == "cosine"


def test_spec_kwargs_round_trip_through_env_spec_and_pickle():
    env = gym.make("tcmdp/Hopper-v5", **GYM_KWARGS)
    assert env.spec.id == "tcmdp/Hopper-v5"
    assert env.spec.kwargs == GYM_KWARGS
    for spec in (env.spec, pickle.loads(pickle.dumps(env.spec))):
        again = gym.make(spec)
        assert again.spec.id == env.spec.id
        assert again.spec.kwargs == GYM_KWARGS
        np.testing.assert_array_equal(_rollout(again, seed=2)[0], _rollout(env, seed=2)[0])
    # The inner layers' own specs (gym.make("Hopper-v5"), a Schedule object in a wrapper's kwargs) stay out.
    assert all(w.name in ("PassiveEnvChecker", "OrderEnforcing") for w in env.spec.additional_wrappers)


def test_module_colon_id_form_imports_the_package_in_a_fresh_interpreter():
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'tcmdp.deep' not in sys.modules\n"
        "env = gym.make('tcmdp.deep.envs:tcmdp/Pendulum-v1', nature='tc', radius=0.2)\n"
        "print(env.spec.id, env.spec.kwargs['radius'], env.reset(seed=0)[0].shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["tcmdp/Pendulum-v1", "0.2", "(3,)"]


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_builds_sub_envs_with_the_kwargs(mode):
    vec = gym.make_vec("tcmdp/Pendulum-v1", num_envs=3, vectorization_mode=mode, nature="tc", variant="oracle")
    try:
        obs, info = vec.reset(seed=0)
        assert obs.shape == (3, 3 + 2)
        assert info["psi"].shape == (3, 2)
        single = gym.make("tcmdp/Pendulum-v1", nature="tc", variant="oracle")
        for i in range(3):
            np.testing.assert_array_equal(obs[i], single.reset(seed=i)[0])
        assert vec.spec.kwargs["nature"] == "tc" and vec.spec.kwargs["variant"] == "oracle"
        obs, *_ = vec.step(vec.action_space.sample())
        assert obs.shape == (3, 5)
    finally:
        vec.close()


def test_horizon_sets_the_episode_length_and_the_schedule_horizon():
    env = gym.make("tcmdp/Pendulum-v1", nature="schedule", schedule="linear", horizon=7)
    assert env.get_wrapper_attr("schedule").horizon == 7
    _, rewards = _rollout(env, seed=0, steps=20)
    assert len(rewards) == 7


@pytest.mark.parametrize("env_id", ["tcmdp/Pendulum-v1", "tcmdp/Hopper-v5"])
def test_render_mode_reaches_the_simulator(env_id):
    # Drawing a frame needs pygame or an OpenGL context, which this machine lacks: the mode is what is checked.
    env = gym.make(env_id, render_mode="rgb_array")
    assert env.unwrapped.render_mode == "rgb_array" and env.render_mode == "rgb_array"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"nature": "bogus"}, "nature must be one of"),
        ({"variant": "Oracle"}, "variant must be one of"),
        ({"nature": "schedule"}, "schedule must be given exactly when"),
        ({"nature": "schedule", "schedule": "sine"}, "sine"),
        ({"radius": -1.0}, "radius must be finite and >= 0"),
        ({"norm": "1"}, "norm must be one of"),
        ({"horizon": 0}, "horizon must be a positive integer"),
        ({"horizon": 7.5}, "horizon must be a positive integer"),
    ],
)
def test_bad_kwargs_raise_value_errors_naming_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("tcmdp/Pendulum-v1", **kwargs)


def test_a_schedule_object_is_refused_with_a_plain_name_asked_for():
    from tcmdp.env_registry import param_space
    from tcmdp.schedules import make_schedule

    schedule = make_schedule("cosine", param_space("Pendulum-v1"), ball=Ball(0.1))
    with pytest.raises(ValueError, match="schedule must be a name of tcmdp.SCHEDULES"):
        gym.make("tcmdp/Pendulum-v1", nature="schedule", schedule=schedule)
