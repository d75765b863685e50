"""Vectorised evaluation: sub-envs pinned to their own psi, batched grids equal to one-env-at-a-time runs."""

import numpy as np
import pytest

from deep.envs import make_env
from deep.envs.vector import evaluate_psis, make_vector_env, pin_psis
from tcmdp import PARAM_SPACES

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
SPACE = PARAM_SPACES["Pendulum-v1"]


def _policy(obs):
    # A fixed damping controller: deterministic, and its return depends on (mass, length).
    return np.clip(-1.5 * obs[:, 2:3], -2.0, 2.0).astype(np.float32)


def test_pinned_psis_hold_across_resets_and_autoresets():
    vec = make_vector_env("Hopper-v5", 3, variant="oracle", max_episode_steps=4)
    psis = PARAM_SPACES["Hopper-v5"].grid(2)[[0, 3, 7]]
    pin_psis(vec, psis)
    obs, info = vec.reset(seed=0)
    np.testing.assert_array_equal(info["psi"], psis)
    n = vec.get_attr("state_dim")[0]
    np.testing.assert_allclose(obs[:, n:], PARAM_SPACES["Hopper-v5"].normalize(psis), rtol=1e-6)
    for _ in range(10):  # two and a half episodes: autoresets keep each sub-env's psi
        _, _, _, _, info = vec.step(np.zeros((3, 3), np.float32))
        np.testing.assert_array_equal(info["psi"], psis)
    vec.close()


def test_evaluate_psis_matches_one_env_at_a_time():
    grid = SPACE.grid(3)  # 9 points, run in batches of 4 with a padded last batch
    vec = make_vector_env("Pendulum-v1", 4, max_episode_steps=50)
    returns = evaluate_psis(vec, _policy, grid, episodes=2, seed=7)
    env = make_env("Pendulum-v1", max_episode_steps=50)
    for j, psi in enumerate(grid):
        for e in range(2):
            obs, _ = env.reset(seed=7 + e * len(grid) + j, options={"psi": psi})
            total, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(_policy(obs[None])[0])
                total += reward
                done = terminated or truncated
            assert returns[j, e] == pytest.approx(total, rel=1e-12)
    assert len(np.unique(returns[:, 0])) == len(grid)  # psi matters, and each point got its own


def test_async_equals_sync():
    grid = SPACE.grid(2)
    sync = evaluate_psis(make_vector_env("Pendulum-v1", 3, max_episode_steps=20), _policy, grid, seed=1)
    vec = make_vector_env("Pendulum-v1", 2, mode="async", max_episode_steps=20)
    np.testing.assert_array_equal(evaluate_psis(vec, _policy, grid, seed=1), sync)
    vec.close()


def test_bad_inputs():
    vec = make_vector_env("Pendulum-v1", 2)
    with pytest.raises(ValueError, match=r"psis must have shape \(2, d\)"):
        pin_psis(vec, SPACE.grid(2))
    with pytest.raises(ValueError, match=r"psi\[1\] \(length\) = 9.0 is outside"):
        pin_psis(vec, [[1.0, 1.0], [1.0, 9.0]])
    with pytest.raises(ValueError, match="episodes"):
        evaluate_psis(vec, _policy, SPACE.grid(2), episodes=0)
    with pytest.raises(ValueError, match="mode"):
        make_vector_env("Pendulum-v1", 2, mode="threads")
    with pytest.raises(ValueError, match="Ant-v5"):
        make_vector_env("Acrobot-v1", 2)


def test_natures_pass_through_and_schedules_refuse_pins():
    vec = make_vector_env("Pendulum-v1", 2, nature="tc", variant="stacked")
    pin_psis(vec, [[0.5, 0.5], [2.0, 2.0]])
    _, info = vec.reset(seed=0)
    np.testing.assert_array_equal(info["psi"], [[0.5, 0.5], [2.0, 2.0]])
    _, _, _, _, info = vec.step((np.zeros((2, 1), np.float32), np.ones((2, 2), np.float32)))
    np.testing.assert_allclose(info["psi"], [[0.65, 0.65], [2.0, 2.0]])  # L = 0.1 of the width 1.5, projected
    scheduled = make_vector_env("Pendulum-v1", 2, nature="schedule", schedule="cosine")
    with pytest.raises(ValueError, match="'cosine' schedule sets psi_0"):
        pin_psis(scheduled, [[1.0, 1.0], [1.0, 1.0]])
