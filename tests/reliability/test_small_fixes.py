"""Silent misbehaviour that became errors: points outside Psi, boolean radii, misspelt reset options, NaN
actions."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tcmdp import PARAM_SPACES, Ball
from tcmdp.deep.envs import make_env

HOPPER = PARAM_SPACES["Hopper-v5"]


def test_normalize_refuses_a_point_outside_psi_unless_clipped():
    outside = HOPPER.high * 2  # u would be 2.07, 2.07, 2.03 silently
    with pytest.raises(ValueError, match=r"psi\[0\] \(world_friction\) = 6.0 is outside its bounds \[0.1, 3.0\]"):
        HOPPER.normalize(outside)
    with pytest.raises(ValueError, match=r"psi\[2\] \(thigh_mass\) = -1.0 is outside"):
        HOPPER.normalize(np.stack([HOPPER.low, [1.0, 1.0, -1.0]]))
    np.testing.assert_array_equal(HOPPER.normalize(outside, clip=True), np.ones(3))


@given(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3))
def test_normalize_accepts_every_point_denormalize_makes(u):
    np.testing.assert_allclose(HOPPER.normalize(HOPPER.denormalize(u)), u, atol=1e-12)


@pytest.mark.parametrize("radius", [True, False, np.bool_(True)])
def test_ball_refuses_a_boolean_radius(radius):
    with pytest.raises(ValueError, match="radius must be a number, got the boolean"):
        Ball(radius)


@pytest.mark.parametrize("nature", ["none", "tc"])
def test_reset_refuses_unknown_options(nature):
    env = make_env("Hopper-v5", nature=nature)
    with pytest.raises(ValueError, match=r"reset options must be among \['psi'\], got unknown \['psii'\]"):
        env.reset(seed=0, options={"psii": HOPPER.nominal})
    _, info = env.reset(seed=0, options={"psi": HOPPER.nominal})
    np.testing.assert_array_equal(info["psi"], HOPPER.nominal)


def test_reset_keeps_the_base_envs_own_options():
    env = make_env("Pendulum-v1")
    obs, _ = env.reset(seed=0, options={"x_init": 0.0, "y_init": 0.0})
    np.testing.assert_allclose(obs, [1.0, 0.0, 0.0])  # theta = 0, thdot = 0
    with pytest.raises(ValueError, match=r"\['psi', 'x_init', 'y_init'\], got unknown \['x_int'\]"):
        env.reset(seed=0, options={"x_int": 0.0})


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("nature", ["none", "tc", "rarl"])
def test_non_finite_agent_actions_stop_at_the_env(bad, nature):
    env = make_env("Hopper-v5", nature=nature)
    env.reset(seed=0)
    a = np.array([0.0, bad, 0.0])
    with pytest.raises(ValueError, match="action must be finite, got .*the policy produced NaN/inf"):
        env.step(a if nature == "none" else (a, np.zeros(3)))


@pytest.mark.parametrize("nature", ["tc", "rarl"])
def test_a_nan_nature_action_is_named_as_such(nature):
    env = make_env("Hopper-v5", nature=nature)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"nature action must be finite, got \[0.0, nan, 0.0\]"):
        env.step((np.zeros(3), np.array([0.0, np.nan, 0.0])))


@pytest.mark.parametrize("nature", ["none", "schedule", "tc", "rarl"])
@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((2, 2)), np.array([np.nan]), "up"])
def test_a_bad_agent_action_is_refused_before_anything_moves(nature, bad):
    env = make_env("Pendulum-v1", nature=nature, schedule="cosine" if nature == "schedule" else None)
    env.reset(seed=0)
    psi, state = env.get_wrapper_attr("get_psi")(), np.array(env.unwrapped.state)
    action = bad if nature in ("none", "schedule") else (bad, np.ones(2))
    with pytest.raises(ValueError, match=r"action must (have shape \(1,\)|be finite|be numbers of shape \(1,\))"):
        env.step(action)
    np.testing.assert_array_equal(env.get_wrapper_attr("get_psi")(), psi)  # psi did not move
    np.testing.assert_array_equal(env.unwrapped.state, state)
    env.step(np.zeros(1) if nature in ("none", "schedule") else (np.zeros(1), np.zeros(2)))  # and the env goes on
