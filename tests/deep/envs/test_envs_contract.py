"""The make_env contract the trainer builds on: spaces, info keys, step order, observation variants, errors."""

import gymnasium as gym
import numpy as np
import pytest

from tcmdp import PARAM_SPACES, Ball
from tcmdp.deep.envs import ENV_NAMES, make_env

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def _attr(env, name):
    return env.get_wrapper_attr(name)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_param_space_and_psi_roundtrip(name):
    env = make_env(name, psi0="nominal")
    space = _attr(env, "param_space")
    assert space is PARAM_SPACES[name]
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(info["psi"], space.nominal)
    np.testing.assert_allclose(info["u"], space.normalize(space.nominal), rtol=1e-6)
    assert info["u"].dtype == np.float32
    psi = space.low + 0.25 * space.width
    _attr(env, "set_psi")(psi)
    np.testing.assert_array_equal(_attr(env, "get_psi")(), psi)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_reset_options_psi_overrides_rule_and_seed_fixes_uniform_draw(name):
    env = make_env(name, psi0="uniform")
    space = _attr(env, "param_space")
    _, a = env.reset(seed=3)
    _, b = env.reset(seed=3)
    _, c = env.reset(seed=4)
    np.testing.assert_array_equal(a["psi"], b["psi"])
    assert not np.array_equal(a["psi"], c["psi"])
    assert space.contains(a["psi"])
    _, d = env.reset(seed=3, options={"psi": space.high})
    np.testing.assert_array_equal(d["psi"], space.high)


def test_tc_step_order_and_info_keys():
    ball = Ball(0.05)
    env = make_env("Hopper-v5", nature="tc", variant="vanilla", psi0="nominal", ball=ball)
    space = _attr(env, "param_space")
    assert isinstance(env.action_space, gym.spaces.Tuple)
    assert env.action_space[1] == gym.spaces.Box(-1, 1, (3,), np.float32)
    _, info = env.reset(seed=0)
    psi_t = info["psi"]
    x = np.array([1.0, -1.0, 0.5], dtype=np.float32)
    _, _, _, _, info = env.step((np.zeros(3), x))
    np.testing.assert_array_equal(info["psi_prev"], psi_t)
    expected = space.project(psi_t + 0.05 * x * space.width)
    np.testing.assert_allclose(info["psi"], expected)
    np.testing.assert_allclose(_attr(env, "get_psi")(), expected)
    # The model really holds psi_{t+1}: torso mass is body "torso".
    assert env.unwrapped.model.body_mass[1] == pytest.approx(expected[1])


def test_rarl_jumps_anywhere():
    env = make_env("Walker2d-v5", nature="rarl", psi0="nominal")
    space = _attr(env, "param_space")
    env.reset(seed=0)
    _, _, _, _, info = env.step((np.zeros(6), np.array([-1.0, 1.0, 0.0])))
    np.testing.assert_allclose(info["psi"], [space.low[0], space.high[1], (space.low[2] + space.high[2]) / 2])


@pytest.mark.parametrize("name", ["Hopper-v5", "Pendulum-v1"])
def test_observation_variants_layout(name):
    envs = {v: make_env(name, nature="tc", variant=v) for v in ("vanilla", "stacked", "oracle")}
    n = _attr(envs["vanilla"], "state_dim")
    d = PARAM_SPACES[name].d
    m = _attr(envs["vanilla"], "agent_action_space").shape[0]
    obs = {v: e.reset(seed=5)[0] for v, e in envs.items()}
    for o in obs.values():
        assert o.dtype == np.float32
        np.testing.assert_array_equal(o[:n], obs["vanilla"])
    assert obs["stacked"].shape == (2 * n + m,)
    np.testing.assert_array_equal(obs["stacked"][n : 2 * n], obs["vanilla"])
    np.testing.assert_array_equal(obs["stacked"][2 * n :], 0)
    assert obs["oracle"].shape == (n + d,)
    a = envs["vanilla"].action_space[0].high * 0.5
    x = np.full(d, 0.7)
    out = {v: e.step((a, x)) for v, e in envs.items()}
    s1 = out["vanilla"][0]
    np.testing.assert_array_equal(out["stacked"][0][:n], s1)
    np.testing.assert_array_equal(out["stacked"][0][n : 2 * n], obs["vanilla"])
    np.testing.assert_allclose(out["stacked"][0][2 * n :], a)
    np.testing.assert_allclose(out["oracle"][0][n:], out["oracle"][4]["u"])
    np.testing.assert_allclose(out["oracle"][0][n:], PARAM_SPACES[name].normalize(out["oracle"][4]["psi"]), rtol=1e-6)


def test_bad_inputs_name_the_field():
    with pytest.raises(ValueError, match="Ant-v5.*Pendulum-v1"):
        make_env("Swimmer-v5")
    with pytest.raises(ValueError, match="nature"):
        make_env("Hopper-v5", nature="adversarial")
    with pytest.raises(ValueError, match="variant"):
        make_env("Hopper-v5", variant="history")
    with pytest.raises(ValueError, match="schedule"):
        make_env("Hopper-v5", nature="schedule")
    for steps in ("abc", float("nan"), 0, 2.5):
        with pytest.raises(ValueError, match="max_episode_steps must be a positive integer or None"):
            make_env("Pendulum-v1", max_episode_steps=steps)
    env = make_env("Hopper-v5", nature="tc")
    env.reset(seed=0)
    set_psi = _attr(env, "set_psi")
    with pytest.raises(ValueError, match=r"psi\[1\] \(torso_mass\) = 3.5 is outside its bounds \[0.1, 3.0\]"):
        set_psi([1.0, 3.5, 1.0])
    with pytest.raises(ValueError, match=r"3 dimensions \(world_friction in \[0.1, 3.0\]"):
        set_psi([1.0, 1.0])
    with pytest.raises(ValueError, match=r"psi\[0\]"):
        env.reset(options={"psi": [0.0, 1.0, 1.0]})
    with pytest.raises(ValueError, match=r"nature action must have shape \(3,\)"):
        env.step((np.zeros(3), np.zeros(2)))
    with pytest.raises(ValueError, match="pair"):
        env.step(np.zeros(3))
