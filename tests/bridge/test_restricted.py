"""The exact nature restricted to one psi dimension: a grid that resolves the radius, an exact induction, and a
nature that moves only its dimension, one grid step at most."""

import numpy as np
import pytest

from tcmdp import Ball, param_space
from tcmdp.bridge.restricted import RestrictedExactNature, grid_points, state_grid
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.horizon import HorizonNature
from tcmdp.deep.evaluation.natures import ZeroNature, nature_episodes
from tcmdp.theory import PendulumConfig
from tcmdp.theory.models.pendulum import pendulum_step

SMALL = PendulumConfig(n_theta=9, n_thdot=7)


def bang(obs: np.ndarray) -> np.ndarray:
    """A deterministic torque that depends on the state (and for oracle observations on psi too)."""
    return np.clip(2.0 * obs[:, 1:2] - 0.5 * obs[:, 2:3] + obs[:, -1:], -2.0, 2.0).astype(np.float32)


def test_the_grid_step_is_at_most_the_radius():
    assert grid_points(0.1) == 11 and grid_points(0.00128) == 783 and grid_points(1.0) == 2
    assert 1 / (grid_points(0.00128) - 1) <= 0.00128 < 1 / (grid_points(0.00128) - 2)
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="radius must be in \\(0, 1\\] normalised"):
            grid_points(bad)


@pytest.mark.parametrize("variant", ["vanilla", "oracle"])
@pytest.mark.parametrize("dim", [0, 1])
def test_two_steps_of_the_induction_are_the_one_step_minimum_by_hand(variant, dim):
    nature = RestrictedExactNature(bang, variant, dim, 1.25, 0.25, SMALL, horizon=2)
    grid = state_grid(SMALL)
    th, thdot = grid.coords()
    space = param_space("Pendulum-v1")
    u = np.linspace(0, 1, nature.n)
    for g in (0, 2, nature.n - 1):
        for s in (0, 17, len(th) - 1):
            psi = np.empty(2)
            psi[dim], psi[1 - dim] = space.low[dim] + u[g] * space.width[dim], 1.25
            obs = np.array([[np.cos(th[s]), np.sin(th[s]), thdot[s], *space.normalize(psi)]], dtype=np.float32)
            a = float(bang(obs if variant == "oracle" else obs[:, :3])[0, 0])
            reward = lambda t, w, torque: -((((t + np.pi) % (2 * np.pi)) - np.pi) ** 2 + 0.1 * w**2 + 0.001 * torque**2)  # noqa: E731
            best = np.inf
            for g2 in {max(g - 1, 0), g, min(g + 1, nature.n - 1)}:
                q = psi.copy()
                q[dim] = space.low[dim] + u[g2] * space.width[dim]
                nt, nw = pendulum_step(th[s], thdot[s], a, q[0], q[1])
                states, weights = grid.spread(np.array(nt), np.array(nw))
                obs2 = np.stack([np.cos(th[states]), np.sin(th[states]), thdot[states]], axis=-1)
                obs2 = np.concatenate([obs2, np.repeat(space.normalize(q)[None], 4, axis=0)], axis=1)
                a2 = bang(obs2.astype(np.float32) if variant == "oracle" else obs2[:, :3].astype(np.float32))[:, 0]
                best = min(best, float((weights * reward(th[states], thdot[states], a2)).sum()))
            want = reward(th[s], thdot[s], a) + best
            assert nature.values[0, g, s] == pytest.approx(want, rel=1e-5, abs=1e-4)


def test_it_moves_only_its_dimension_and_at_most_one_grid_step():
    nature = RestrictedExactNature(bang, "vanilla", 1, 1.0, 0.1, SMALL, horizon=40)
    env = make_env("Pendulum-v1", nature="tc", ball=nature.ball, max_episode_steps=40)
    psis = []
    start = nature.start(np.array([1.7, 1.33]))
    assert start[0] == 1.0 and start[1] in nature.values_k
    obs, info = env.reset(seed=0, options={"psi": start})
    nature.reset(env, 0)
    for _ in range(40):
        psis.append(info["psi"])
        x = nature.act(env, obs, bang(obs[None])[0], info)
        assert x[0] == 0.0 and x[1] in (-1.0, 0.0, 1.0)
        obs, _, _, truncated, info = env.step((bang(obs[None])[0], x))
    steps = np.abs(np.diff(np.array(psis), axis=0))
    assert np.all(steps[:, 0] == 0) and np.all(steps[:, 1] <= 0.15 * (1 + 1e-9))
    assert truncated


def test_it_is_at_least_as_harmful_as_zero_and_our_restricted_nature_plays_the_same_episodes():
    nature = RestrictedExactNature(bang, "vanilla", 0, 1.25, 0.1, PendulumConfig(n_theta=25, n_thdot=25))
    env = make_env("Pendulum-v1", nature="tc", ball=nature.ball)
    starts = np.array([nature.start(np.array([m, 1.25])) for m in (0.5, 1.0, 2.0)])
    zero = nature_episodes(env, bang, ZeroNature(2), 0, 3, starts)
    exact = nature_episodes(env, bang, nature, 0, 3, starts)
    ours = nature_episodes(env, bang, HorizonNature(bang, dims=(0,)), 0, 3, starts)
    assert exact.mean() < zero.mean() and ours.mean() < zero.mean()


def test_bad_input_is_refused_by_name():
    with pytest.raises(ValueError, match="vanilla or oracle agent, got variant 'stacked'"):
        RestrictedExactNature(bang, "stacked", 0, 1.0, 0.1, SMALL)
    with pytest.raises(ValueError, match="dim must be 0 \\(mass\\) or 1 \\(length\\), got 2"):
        RestrictedExactNature(bang, "vanilla", 2, 1.0, 0.1, SMALL)
    nature = RestrictedExactNature(bang, "vanilla", 0, 1.0, 0.1, SMALL, horizon=5)
    env = make_env("Pendulum-v1", nature="tc", ball=Ball(0.05))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="is not the restricted exact nature's"):
        nature.reset(env, 0)
