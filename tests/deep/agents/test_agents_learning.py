"""Learning checks (slow): TD3 learns Pendulum-v1, and the RARL and TC-RARL adversaries learn what harms the agent.

Each takes its seed from ``learning_seed`` and passes for every seed (``benchmarks/learning_seeds.py``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from tcmdp.deep.train import Trainer, prepare_run_dir
from tests.agents_helpers import LEARNED, tiny_config, train_until_learned

pytestmark = pytest.mark.slow


def test_td3_learns_pendulum(tmp_path, learning_seed, record_property):
    _, means = train_until_learned(tmp_path, "TD3", 15_000, learning_seed)
    record_property("margin", float(means[-1] - LEARNED))
    # The first window is the random actions before learning starts (about -1200 on Pendulum-v1).
    assert means[0] < -900 and means[-1] > LEARNED, means


def one_step_game(tmp_path, method: str, seed: int, reward, updates: int = 400, **td3):
    """The agent of ``method`` after ``updates`` updates on a one-step game whose harm is known: 1000 random
    transitions, each ending its episode, with the agent's reward ``reward(x, u)`` of nature's action ``x`` and the
    normalised psi ``u``. Returns the agent."""
    cfg = tiny_config(method=method, steps=1000, seed=seed, radius=0.1, radius_units="normalized")
    cfg.td3 = dataclasses.replace(cfg.td3, learning_rate=1e-3, hidden=64, batch_size=64, **td3)
    trainer = Trainer(cfg, prepare_run_dir(tmp_path, cfg), progress=False)
    agent, buf, space = trainer.agent, trainer.buffer, trainer.info.space
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        obs, psi, x = rng.normal(size=3), space.sample_uniform(rng), rng.uniform(-1, 1, 2)
        r = float(reward(x, space.normalize(psi)))
        buf.add(obs, rng.uniform(-2, 2, 1), x, r, True, psi, space.project(psi + 0.05 * x), rng.normal(size=3))
    for n in range(updates):
        agent.update(buf.sample(cfg.td3.batch_size), n)
    return agent


@pytest.mark.parametrize("method", ["RARL", "TC-RARL"])
def test_the_adversary_learns_the_harmful_direction(tmp_path, method, learning_seed, record_property):
    # A game whose harm is immediate and monotone in x (the agent's reward is nature's length action), so every
    # seed's adversary must find it: this checks that the adversary's update minimises the agent's reward (sign,
    # observation, its critic's target). In the pendulum itself, the harm of a psi is delayed and flips with the
    # swing's phase, and at a few thousand steps a TD3 adversary settles in a harmless corner for many seeds
    # (docs/evaluation.md).
    agent = one_step_game(tmp_path, method, learning_seed, lambda x, u: x[1])
    rng = np.random.default_rng(learning_seed + 1)
    z = np.concatenate([rng.normal(size=(512, 3)), rng.uniform(-2, 2, (512, 1)), rng.uniform(0, 1, (512, 2))], 1)
    with torch.no_grad():
        x = agent.nature_actor()(torch.as_tensor(z, dtype=torch.float32)).numpy()
    record_property("margin", float(-0.9 - x[:, 1].max()))
    assert x[:, 1].max() < -0.9, x[:, 1].max()


def test_m2td3_candidates_find_the_worst_omega(tmp_path, learning_seed, record_property):
    # M2TD3's own learner is its search for the worst omega: here the agent's reward falls with omega's length
    # coordinate, so the candidate it plays against must climb to the longest pendulum (a larger candidate step
    # than the paper's, so that 200 candidate steps get there from any start).
    agent = one_step_game(tmp_path, "M2TD3", learning_seed, lambda x, u: -u[1], updates=1000, hatomega_lr=1e-2)
    worst = agent.candidates()[int(agent.prob.argmax())]
    record_property("margin", float(worst[1] - 0.9))
    assert worst[1] > 0.9, agent.candidates()
