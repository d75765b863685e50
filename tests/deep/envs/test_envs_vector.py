"""Vectorised evaluation: sub-envs pinned to their own psi, batched grids equal to one-env-at-a-time runs."""

from concurrent.futures import ThreadPoolExecutor

import gymnasium as gym
import numpy as np
import pytest

from tcmdp import PARAM_SPACES
from tcmdp.deep.envs import ENV_NAMES, VARIANTS, make_env
from tcmdp.deep.envs.vector import evaluate_psis, make_vector_env, pin_psis, run_episodes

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


def _squash(act_dim):
    # Element-wise, so each row's action is the one a single observation gets (a matmul's rows need not be).
    return lambda obs: (0.4 * np.tanh(np.sin(3.0 * obs[:, :act_dim]))).astype(np.float32)


def one_at_a_time(name, psis, seed, steps, policy, **make_kwargs):
    """Returns and lengths of one episode per psi, seeded as evaluate_psis seeds episode 0."""
    env = make_env(name, max_episode_steps=steps, **make_kwargs)
    returns, lengths = np.zeros(len(psis)), np.zeros(len(psis), dtype=int)
    for j, psi in enumerate(psis):
        obs, _ = env.reset(seed=seed + j, options={"psi": psi})
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs[None])[0])
            returns[j] += reward
            lengths[j] += 1
            done = terminated or truncated
    return returns, lengths


class GymStepped(gym.vector.VectorWrapper):
    """Not a SyncVectorEnv: evaluate_psis falls back to the vector env's own reset/step."""

    def set_attr(self, name, values):
        self.env.set_attr(name, values)


def test_async_threads_and_gym_stepping_equal_sync():
    grid = SPACE.grid(3)
    sync = evaluate_psis(make_vector_env("Pendulum-v1", 3, max_episode_steps=20), _policy, grid, 2, seed=1, threads=1)
    assert len(np.unique(sync)) == sync.size
    for threads in (2, 3):
        vec = make_vector_env("Pendulum-v1", 4, max_episode_steps=20)
        np.testing.assert_array_equal(evaluate_psis(vec, _policy, grid, 2, seed=1, threads=threads), sync)
    stepped = GymStepped(make_vector_env("Pendulum-v1", 4, max_episode_steps=20))
    np.testing.assert_array_equal(evaluate_psis(stepped, _policy, grid, 2, seed=1), sync)
    vec = make_vector_env("Pendulum-v1", 2, mode="async", max_episode_steps=20)
    np.testing.assert_array_equal(evaluate_psis(vec, _policy, grid, 2, seed=1), sync)
    vec.close()


@pytest.mark.parametrize("name", ENV_NAMES)
def test_every_env_evaluates_as_one_at_a_time(name):
    psis = PARAM_SPACES[name].grid(2)[[0, -1]]
    vec = make_vector_env(name, 2, max_episode_steps=15)
    policy = _squash(vec.single_action_space.shape[0])
    returns = evaluate_psis(vec, policy, psis, seed=3, threads=2)[:, 0]
    np.testing.assert_array_equal(returns, one_at_a_time(name, psis, 3, 15, policy)[0])


@pytest.mark.parametrize("variant", VARIANTS)
def test_threads_step_only_running_episodes(variant):
    # Hopper under a constant push falls at a psi-dependent step: the episodes end at different times.
    psis = PARAM_SPACES["Hopper-v5"].grid(2)
    vec = make_vector_env("Hopper-v5", 8, variant=variant, max_episode_steps=60)
    pin_psis(vec, psis)
    seeds = list(range(10, 18))
    with ThreadPoolExecutor(1) as pool:
        returns, lengths = run_episodes(vec, _squash(3), seeds, pool, threads=2)
    expected, expected_lengths = one_at_a_time("Hopper-v5", psis, 10, 60, _squash(3), variant=variant)
    np.testing.assert_array_equal(returns, expected)
    np.testing.assert_array_equal(lengths, expected_lengths)
    assert len(np.unique(lengths)) > 2 and lengths.min() < 60
    # A finished episode is not stepped on: no autoreset, each sub-env's step count is its episode length.
    np.testing.assert_array_equal(vec.get_attr("_elapsed_steps"), lengths)


def test_bad_inputs():
    vec = make_vector_env("Pendulum-v1", 2)
    with pytest.raises(ValueError, match=r"psis must have shape \(2, d\)"):
        pin_psis(vec, SPACE.grid(2))
    with pytest.raises(ValueError, match=r"psi\[1\] \(length\) = 9.0 is outside"):
        pin_psis(vec, [[1.0, 1.0], [1.0, 9.0]])
    with pytest.raises(ValueError, match="episodes"):
        evaluate_psis(vec, _policy, SPACE.grid(2), episodes=0)
    with pytest.raises(ValueError, match="threads must be a positive integer, got 0"):
        evaluate_psis(vec, _policy, SPACE.grid(2), threads=0)
    with pytest.raises(ValueError, match="threads=2 needs a pool of 1 worker threads"):
        run_episodes(vec, _policy, [0, 1], threads=2)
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
