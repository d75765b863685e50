import gymnasium as gym
import numpy as np
import pytest

from tcmdp import Ball, param_space
from tcmdp.theory.formulations import TC, PsiRect
from tcmdp.theory.models import (
    PendulumConfig,
    machine_replacement,
    make_pendulum,
    pendulum_step,
    random_factor_mdp,
    river_swim,
    tabular_policy,
    vertex_weights,
)
from tcmdp.theory.models.pendulum import MAX_COST, angle_normalize
from tcmdp.theory.solvers import solve

SMALL = PendulumConfig(n_theta=15, n_thdot=11, n_torque=5, n_psi=3, gamma=0.9)


@pytest.fixture(scope="module")
def pendulum():
    return make_pendulum(SMALL)


def test_pendulum_step_and_reward_match_gymnasium():
    env = gym.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        th, thdot, u = rng.uniform(-np.pi, np.pi), rng.uniform(-8, 8), rng.uniform(-2, 2)
        m, l = rng.uniform(0.5, 2.0, size=2)
        env.m, env.l = m, l
        env.state = np.array([th, thdot])
        obs, reward, *_ = env.step(np.array([u], dtype=np.float32))
        new_th, new_thdot = pendulum_step(th, thdot, np.float32(u), m, l)
        np.testing.assert_allclose(obs, [np.cos(new_th), np.sin(new_th), new_thdot], rtol=1e-5, atol=1e-5)
        cost = angle_normalize(th) ** 2 + 0.1 * thdot**2 + 0.001 * np.float32(u) ** 2
        assert reward == pytest.approx(-cost, abs=1e-4)


def test_pendulum_grid_kernel_interpolates_the_dynamics(pendulum):
    grid = pendulum.info["grid"]
    assert pendulum.space is param_space("Pendulum-v1")
    assert pendulum.S == 15 * 11 and pendulum.A == 5 and pendulum.G == 9
    assert pendulum.reward.min() >= 0 and pendulum.reward.max() <= 1
    th, w = grid.coords()
    for g in (0, 4, 8):
        m, l = pendulum.points[g]
        P = pendulum.kernel_at(g)
        assert np.all((P > 0).sum(axis=2) <= 4)
        new_th, new_w = pendulum_step(th[:, None], w[:, None], grid.torque[None, :], m, l)
        np.testing.assert_allclose(P @ w, new_w, atol=1e-12)  # the expected speed is the true next speed
        dth = angle_normalize(th[None, None, :] - new_th[:, :, None])
        np.testing.assert_allclose((P * dth).sum(axis=2), 0.0, atol=1e-12)  # and so is the wrapped angle
    s = grid.state_index(np.pi - 1e-9, 8.2)  # wraps to -pi, clips to +8
    assert grid.coords(s)[0] == pytest.approx(-np.pi) and grid.coords(s)[1] == pytest.approx(8.0)
    r = pendulum.reward[s, 2]
    assert r == pytest.approx(1 - (np.pi**2 + 6.4) / MAX_COST)
    assert pendulum.start[np.abs(w) > 1].sum() == 0 and pendulum.start.sum() == pytest.approx(1)


def test_pendulum_robust_values_are_ordered(pendulum):
    rect = solve(PsiRect(pendulum), tol=1e-6).v
    tc = solve(TC(pendulum, Ball(0.5)), tol=1e-6).v
    static = solve(TC(pendulum, Ball(0.0)), tol=1e-6).v
    assert np.all(rect[None] <= tc + 2e-6) and np.all(tc <= static + 2e-6)
    # A heavier pendulum gets less from the same torque (3 / (m l^2)): the worst static psi has the largest mass.
    assert pendulum.points[int(np.argmin(static @ pendulum.start)), 0] == 2.0


def test_tabular_policy_from_a_callable(pendulum):
    grid = pendulum.info["grid"]
    const = tabular_policy(pendulum, lambda obs: np.full(len(obs), 0.5))
    assert const.shape == (pendulum.S, 5)
    np.testing.assert_allclose(const @ grid.torque, 0.5)  # interpolation keeps the mean torque
    near = tabular_policy(pendulum, lambda obs: np.full(len(obs), 0.6), mode="nearest")
    assert np.all(near[:, 3] == 1.0)  # torque grid -2, -1, 0, 1, 2
    seen = []

    def oracle(obs):
        seen.append(obs)
        return -2 * obs[:, 2] / 8 + obs[:, 3]  # uses thdot and the normalised mass

    pi = tabular_policy(pendulum, oracle, oracle=True)
    assert pi.shape == (pendulum.G, pendulum.S, 5)
    obs = seen[0].reshape(pendulum.G, pendulum.S, 5)
    np.testing.assert_allclose(obs[..., :3], np.broadcast_to(grid.observations(), (pendulum.G, pendulum.S, 3)))
    np.testing.assert_allclose(obs[:, 0, 3:], pendulum.space.normalize(pendulum.points))
    np.testing.assert_allclose(pi @ grid.torque, np.clip(oracle(seen[0]).reshape(pendulum.G, pendulum.S), -2, 2))
    with pytest.raises(ValueError, match="one torque per observation"):
        tabular_policy(pendulum, lambda obs: np.zeros(3))
    with pytest.raises(ValueError, match="mode must be"):
        tabular_policy(pendulum, lambda obs: np.zeros(len(obs)), mode="round")


def test_small_models_are_valid_and_psi_matters():
    rng = np.random.default_rng(0)
    for mdp in (river_swim(), machine_replacement(), random_factor_mdp(rng, 3, 2, 2, 3)):
        values = solve(TC(mdp, Ball(0.0)), tol=1e-8).v @ mdp.start
        assert np.ptp(values) > 1e-3, mdp.info["model"]
    w = vertex_weights(np.array([[0.25, 1.0]]))
    np.testing.assert_allclose(w, [[0.0, 0.75, 0.0, 0.25]])
    with pytest.raises(ValueError, match="n_states must be >= 2"):
        river_swim(n_states=1)
    with pytest.raises(ValueError, match="n_torque must be >= 2"):
        make_pendulum(PendulumConfig(n_torque=1))


@pytest.mark.parametrize(
    ("n_psi", "nominal"), [(11, (0.95, 0.95)), (10, (1.0, 1.0)), (13, (1.0, 1.0)), (4, (1.0, 1.0))]
)
def test_pendulum_nominal_grid_point(n_psi, nominal):
    # Pendulum-v1's (1, 1) lies on linspace(0.5, 2, n) only when n - 1 is a multiple of 3; otherwise the nearest
    # grid point stands for it (with the default 11: 0.05 below in each dimension).
    assert ((n_psi - 1) % 3 == 0) == (nominal == (1.0, 1.0))
    mdp = make_pendulum(PendulumConfig(n_theta=3, n_thdot=3, n_torque=2, n_psi=n_psi))
    assert np.allclose(mdp.points[mdp.nominal_index()], nominal, rtol=0, atol=1e-12)
    assert np.allclose(mdp.space.nominal, (1.0, 1.0))
    assert PendulumConfig().n_psi == 11  # the default the benchmarks, notebooks and sweep are measured on
