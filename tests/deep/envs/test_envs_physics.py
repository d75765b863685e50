"""psi really reaches the simulator: by name, every dimension across its range, friction governing contacts."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from tcmdp import PARAM_SPACES
from tcmdp.deep.envs import ENV_NAMES, make_env
from tcmdp.deep.envs.physics import TARGETS, make_writer

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
FRICTION_ENVS = [name for name in ENV_NAMES if any(t.kind == "friction" for t in TARGETS[name])]
MUJOCO_ENVS = [name for name in ENV_NAMES if name != "Pendulum-v1"]


def _rollout(env, psi, actions, seed=0):
    obs, _ = env.reset(seed=seed, options={"psi": psi})
    out = [obs]
    for a in actions:
        obs, _, terminated, _, _ = env.step(a)
        out.append(obs)
        if terminated:
            break
    return np.array(out)


def _differ(x, y, tol=1e-4):
    return len(x) != len(y) or float(np.max(np.abs(x - y))) > tol


def test_one_registry_of_env_names():
    from tcmdp import ENV_NAMES as CORE_NAMES
    from tcmdp import PARAM_SPACES
    from tcmdp.deep.report.tables import ENV_ORDER

    assert ENV_NAMES == CORE_NAMES == ENV_ORDER == tuple(PARAM_SPACES)
    assert tuple(TARGETS) == ENV_NAMES  # each env's MuJoCo targets, one per psi dimension
    assert all(len(TARGETS[name]) == PARAM_SPACES[name].d for name in ENV_NAMES)


@pytest.mark.parametrize("name", ENV_NAMES)
def test_every_dimension_changes_the_trajectory_at_several_points(name):
    """Five values across each dimension's range (others nominal): neighbouring values give different
    trajectories under one fixed action sequence and seed, so no part of the range is dead."""
    space = PARAM_SPACES[name]
    env = make_env(name, psi0="nominal")
    box = env.action_space
    actions = np.random.default_rng(1).uniform(box.low, box.high, (40, *box.shape)) * 0.3
    for k in range(space.d):
        trajectories = []
        for value in np.linspace(space.low[k], space.high[k], 5):
            psi = space.nominal.copy()
            psi[k] = value
            trajectories.append(_rollout(env, psi, actions))
        for i in range(4):
            assert _differ(trajectories[i], trajectories[i + 1]), (name, space.names[k], i)


@pytest.mark.parametrize("name", MUJOCO_ENVS)
def test_psi_is_written_by_name_and_nothing_else_moves(name):
    env = make_env(name, psi0="nominal")
    model = env.unwrapped.model
    space = PARAM_SPACES[name]
    mass0, inertia0, friction0 = model.body_mass.copy(), model.body_inertia.copy(), model.geom_friction.copy()
    psi = space.low + 0.3 * space.width
    env.get_wrapper_attr("set_psi")(psi)
    touched_bodies, touched_geoms = [], []
    for k, target in enumerate(TARGETS[name]):
        if target.kind == "mass":
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, target.name)
            assert model.body_mass[body] == psi[k]
            touched_bodies.append(body)
        else:
            geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, target.name)
            assert model.geom_friction[geom, 0] == psi[k]
            touched_geoms.append(geom)
    untouched = np.setdiff1d(np.arange(model.nbody), touched_bodies)
    np.testing.assert_array_equal(model.body_mass[untouched], mass0[untouched])
    # Inertia is deliberately not scaled with mass (as in the paper's released code).
    np.testing.assert_array_equal(model.body_inertia, inertia0)
    others = np.setdiff1d(np.arange(model.ngeom), touched_geoms)
    np.testing.assert_array_equal(model.geom_friction[others], friction0[others])
    np.testing.assert_array_equal(env.get_wrapper_attr("_writer").read(), psi)


def test_walker_thigh_is_the_right_thigh_only():
    env = make_env("Walker2d-v5", psi0="nominal")
    model = env.unwrapped.model
    left = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "thigh_left")
    before = model.body_mass[left]
    env.get_wrapper_attr("set_psi")([0.7, 3.53, 0.5])
    assert model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "thigh")] == 0.5
    assert model.body_mass[left] == before


@pytest.mark.parametrize("name", ["Ant-v5", "HumanoidStandup-v5", "Hopper-v5"])
def test_subtree_masses_follow_the_written_masses(name):
    """``subtree_com`` (and the com-frame observations) divide by ``body_subtreemass``; it must stay exact."""
    env = make_env(name, psi0="nominal")
    model = env.unwrapped.model
    space = PARAM_SPACES[name]
    for u in (0.0, 0.7, 1.0):
        env.get_wrapper_attr("set_psi")(space.denormalize(np.full(space.d, u)))
        expected = model.body_mass.copy()
        for body in range(model.nbody - 1, 0, -1):
            expected[model.body_parentid[body]] += expected[body]
        np.testing.assert_allclose(model.body_subtreemass, expected, rtol=1e-12)


@pytest.mark.parametrize("name", ["Hopper-v5", "HumanoidStandup-v5"])
def test_mass_writes_need_no_mj_set_const_for_the_dynamics(name):
    """From the same state, the mass matrix, bias forces and centres of mass after our write equal those after
    a full ``mj_setConst``: the smooth dynamics need nothing more. (``mj_setConst`` would also refresh the
    soft-constraint scales ``*_invweight0``, which we leave at their compiled values, as documented.)"""
    space = PARAM_SPACES[name]
    quantities = []
    for set_const in (False, True):
        env = make_env(name, psi0="nominal")
        env.reset(seed=0)
        for _ in range(5):
            env.step(np.full(env.action_space.shape, 0.2))
        env.get_wrapper_attr("set_psi")(space.low + 0.2 * space.width)
        model, data = env.unwrapped.model, env.unwrapped.data
        if set_const:
            mujoco.mj_setConst(model, mujoco.MjData(model))
        mujoco.mj_forward(model, data)
        mass_matrix = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, mass_matrix)
        quantities.append([mass_matrix, data.qfrc_bias.copy(), data.subtree_com.copy(), data.cinert.copy()])
    for ours, full in zip(*quantities):
        np.testing.assert_allclose(ours, full, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name", FRICTION_ENVS)
@pytest.mark.parametrize("friction", [0.1, 0.35, 1.7, 3.0])
def test_world_friction_is_the_friction_of_every_floor_contact(name, friction):
    space = PARAM_SPACES[name]
    env = make_env(name, psi0="nominal")
    psi = space.nominal.copy()
    psi[0] = min(friction, space.high[0])
    env.reset(seed=0, options={"psi": psi})
    model, data = env.unwrapped.model, env.unwrapped.data
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    seen = 0
    for _ in range(30):
        env.step(np.zeros(env.action_space.shape))
        for contact in data.contact[: data.ncon]:
            if floor in (contact.geom1, contact.geom2):
                assert contact.friction[0] == pytest.approx(psi[0], rel=1e-12)
                seen += 1
    assert seen > 0


def test_floor_friction_alone_would_change_nothing():
    """Why the priority is needed: in stock HalfCheetah every geom has friction 0.4, so floor values below
    0.4 are overridden by MuJoCo's max rule; with tcmdp.deep.envs they govern the contacts."""
    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (60, 6))

    def stock(friction):
        env = gym.make("HalfCheetah-v5")
        env.unwrapped.model.geom_friction[0, 0] = friction
        return _rollout(env, None, actions)

    def ours(friction):
        env = make_env("HalfCheetah-v5", psi0="nominal")
        return _rollout(env, [friction, 6.36, 1.53], actions)

    np.testing.assert_array_equal(stock(0.1), stock(0.3))
    assert _differ(ours(0.1), ours(0.3), tol=1e-2)


def test_writer_rejects_unknown_names():
    from tcmdp.deep.envs.physics import MujocoWriter, Target

    with pytest.raises(ValueError, match="no body named 'tail'"):
        MujocoWriter(gym.make("Hopper-v5"), (Target("mass", "tail"),))
    make_writer("Hopper-v5", gym.make("Hopper-v5"))  # the shipped targets all resolve


def _nominal_controller(obs):
    """Energy pumping, then PD near the top, both tuned for the nominal pendulum (m = l = 1): a stand-in for a
    policy trained at the nominal."""
    cos, sin, speed = obs
    angle = np.arctan2(sin, cos)
    if abs(angle) < 0.5:
        return np.clip([-(10 * angle + 2 * speed)], -2, 2).astype(np.float32)
    energy = speed**2 / 6 + 5 * (cos - 1)  # (m l^2 / 3) speed^2 / 2 + m g l / 2 (cos - 1) at m = l = 1
    return np.array([2.0 if speed * energy <= 0 else -2.0], np.float32)


def test_pendulum_range_is_wide_enough_to_hurt_a_nominal_policy():
    env = make_env("Pendulum-v1")

    def mean_return(psi):
        totals = []
        for seed in range(5):
            obs, _ = env.reset(seed=seed, options={"psi": psi})
            total, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(_nominal_controller(obs))
                total, done = total + reward, terminated or truncated
            totals.append(total)
        return np.mean(totals)

    nominal = mean_return([1.0, 1.0])
    assert nominal > -250  # the controller does swing up and balance the nominal pendulum
    assert mean_return([2.0, 2.0]) < 3 * nominal  # and is several times worse at the heavy, long corner
