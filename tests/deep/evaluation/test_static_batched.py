"""The static grid with a TD3 actor: batched, threaded evaluation equals one episode at a time, bit for bit."""

import numpy as np
import pytest
import torch

from tcmdp import Ball, param_space
from tcmdp.deep.agents import METHODS, EnvInfo, make_agent
from tcmdp.deep.agents.td3 import TD3Config
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.policy import rowwise_policy
from tcmdp.deep.evaluation.static import evaluate_static

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def td3_agent(name, variant="vanilla", seed=0):
    torch.manual_seed(seed)
    env = make_env(name, variant=variant)
    method = METHODS["TD3" if variant == "vanilla" else f"{variant.capitalize()}-TC-RARL"]
    return make_agent(
        method, EnvInfo.from_env(env, Ball(0.1)), TD3Config(), torch.device("cpu"), np.random.default_rng(0)
    )


@pytest.mark.floatpath
@pytest.mark.parametrize(
    ("name", "variant"), [("Hopper-v5", "vanilla"), ("Hopper-v5", "stacked"), ("Pendulum-v1", "oracle")]
)
def test_rowwise_policy_rows_equal_single_observation_forwards(name, variant):
    agent = td3_agent(name, variant)
    obs = np.random.default_rng(1).normal(size=(64, agent.info.obs_dim)).astype(np.float32)
    single = np.stack([agent.policy(o) for o in obs])
    policy = rowwise_policy(agent.core.actor)
    for n in (1, 2, 7, 64):
        np.testing.assert_array_equal(policy(obs[:n]), single[:n])


def one_at_a_time(agent, name, variant, grid, seed, episodes, steps):
    env = make_env(name, variant=variant, max_episode_steps=steps)
    returns = np.zeros((len(grid), episodes))
    for j, psi in enumerate(grid):
        for e in range(episodes):
            obs, _ = env.reset(seed=seed + e * len(grid) + j, options={"psi": psi})
            done = False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(agent.policy(obs))
                returns[j, e] += reward
                done = terminated or truncated
    return returns


@pytest.mark.floatpath
@pytest.mark.parametrize("variant", ["vanilla", "stacked", "oracle"])
def test_static_grid_equals_one_episode_at_a_time_whatever_the_batching(tmp_path, variant):
    agent = td3_agent("Hopper-v5", variant)
    grid = param_space("Hopper-v5").grid(2)
    expected = one_at_a_time(agent, "Hopper-v5", variant, grid, 4, 2, 40)
    assert len(np.unique(expected)) == expected.size  # every episode its own
    for n_envs, threads in ((3, 2), (8, 1)):
        result = evaluate_static(
            "Hopper-v5",
            variant,
            rowwise_policy(agent.core.actor),
            tmp_path / f"{n_envs}.json",
            grid_size=2,
            episodes=2,
            n_envs=n_envs,
            seed=4,
            max_episode_steps=40,
            progress=False,
            threads=threads,
        )
        np.testing.assert_array_equal(result["returns"], expected)


def test_static_runs_torch_on_torch_threads_and_restores_it(tmp_path):
    seen = []

    def policy(obs):
        seen.append(torch.get_num_threads())
        return np.zeros((len(obs), 1), np.float32)

    torch.set_num_threads(2)  # the conftest fixture restores the thread count afterwards
    kw = dict(grid_size=2, episodes=1, n_envs=4, max_episode_steps=5, progress=False)
    evaluate_static("Pendulum-v1", "vanilla", policy, tmp_path / "a.json", **kw)
    assert set(seen) == {1} and torch.get_num_threads() == 2
    seen.clear()
    evaluate_static("Pendulum-v1", "vanilla", policy, tmp_path / "b.json", torch_threads=None, **kw)
    assert set(seen) == {2}
