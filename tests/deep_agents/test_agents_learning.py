"""Learning checks (slow): TD3 learns Pendulum-v1, and every learned nature lowers that agent's return.

Each takes its seed from ``learning_seed`` and passes for every seed (``benchmarks/learning_seeds.py``).

The natures play against the TD3 agent this module trains, frozen: an agent that swings the pendulum up at the
nominal psi. Against it, what nature does to psi has a large, consistent effect (a heavier, longer pendulum
leaves the torque too weak to swing it up), so an adversary that learns at all finds it. Against a zero-torque
pendulum, the setting these checks had before, the effect of psi is small and flips sign with the swing's phase:
a TD3 adversary then settled in the harmless corner of Psi for about half of the seeds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from agents_helpers import LEARNED, tiny_config, train_until_learned

from tcmdp import Ball
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.tc_worst import AdversaryConfig, TCWorstCase
from tcmdp.deep.train import Trainer, prepare_run_dir

pytestmark = pytest.mark.slow

EVAL_EPISODES = range(100, 106)  # the seeds of the held-out episodes every comparison plays


@pytest.fixture(scope="module")
def learned(tmp_path_factory, learning_seed):
    """TD3 on Pendulum-v1, trained until learned (at most 15k steps)."""
    return train_until_learned(tmp_path_factory.mktemp("td3"), "TD3", 15_000, learning_seed)


def test_td3_learns_pendulum(learned, record_property):
    _, means = learned
    record_property("margin", float(means[-1] - LEARNED))
    # The first window is the random actions before learning starts (about -1200 on Pendulum-v1).
    assert means[0] < -900 and means[-1] > LEARNED, means


def actor_policy(actor: torch.nn.Module):
    """``obs (n, 3) -> mu(obs) (n, 1)``: the frozen agent, batched."""

    def policy(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return actor(torch.as_tensor(np.asarray(obs, dtype=np.float32))).numpy()

    return policy


def returns(policy, nature: str, radius: float, nature_policy) -> np.ndarray:
    """The agent's returns on the held-out episodes, nature played by ``nature_policy(z) -> x``."""
    env = make_env("Pendulum-v1", nature=nature, variant="vanilla", ball=Ball(radius))
    out = []
    for seed in EVAL_EPISODES:
        obs, info = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            a = policy(obs[None])[0]
            x = nature_policy(np.concatenate([obs, a, info["u"]]).astype(np.float32))
            obs, r, terminated, truncated, info = env.step((a, x))
            total += r
            done = terminated or truncated
        out.append(total)
    return np.array(out)


def zero(z: np.ndarray) -> np.ndarray:
    """``x = 0``: TC nature leaves psi at psi_0; RARL nature holds psi at the centre of Psi."""
    return np.zeros(2, dtype=np.float32)


@pytest.mark.parametrize("method", ["RARL", "TC-RARL"])
def test_the_adversary_lowers_the_learned_agents_return(tmp_path, learned, method, learning_seed, record_property):
    # The protagonist is the learned TD3 actor, held fixed (its actor step is a no-op), so the test sees the
    # adversary's half of the game alone. 2000 steps with a short horizon (gamma 0.9).
    agent = learned[0].agent
    cfg = tiny_config(
        method=method,
        steps=2000,
        learning_starts=400,
        radius=0.1,
        radius_units="normalized",
        checkpoint_every=2000,
        seed=learning_seed,
    )
    cfg.td3 = dataclasses.replace(cfg.td3, learning_rate=1e-3, gamma=0.9, hidden=64, batch_size=64)
    trainer = Trainer(cfg, prepare_run_dir(tmp_path, cfg), progress=False)
    core = trainer.agent.core
    core.actor.load_state_dict(agent.core.actor.state_dict())
    core.actor_target.load_state_dict(agent.core.actor.state_dict())
    core.actor_step = lambda loss, extra=None: None
    trainer.run()
    nature = "rarl" if method == "RARL" else "tc"
    policy = actor_policy(agent.core.actor)
    adversary = actor_policy(trainer.agent.nature_actor())
    against_adversary = returns(policy, nature, 0.1, lambda z: adversary(z[None])[0])
    against_zero = returns(policy, nature, 0.1, zero)
    record_property("margin", float(against_zero.mean() - against_adversary.mean() - 150))
    assert against_adversary.mean() < against_zero.mean() - 150, (against_adversary, against_zero)


def test_the_tc_worst_case_adversary_lowers_the_learned_agents_return(
    tmp_path, learned, learning_seed, record_property
):
    # The evaluation protocol's adversary, 2000 steps (10 episodes) with a short horizon (gamma 0.9).
    policy = actor_policy(learned[0].agent.core.actor)
    cfg = AdversaryConfig(
        steps=2000, radius=0.1, units="normalized", eval_episodes=6, checkpoint_every=10**6, seed=learning_seed
    )
    cfg.td3 = dataclasses.replace(cfg.td3, batch_size=64, hidden=64, learning_rate=1e-3, gamma=0.9)
    trained = TCWorstCase("Pendulum-v1", "vanilla", policy, cfg, tmp_path / "trained.pt")
    trained.train(progress=False)
    against_adversary = trained.evaluate()
    zero_case = TCWorstCase("Pendulum-v1", "vanilla", policy, cfg, tmp_path / "zero.pt")
    zero_case.adversary.policy = zero  # b = 0: psi stays at psi_0
    against_zero = zero_case.evaluate()  # the same episodes (seeds, psi_0, initial states)
    record_property("margin", float(against_zero.mean() - against_adversary.mean() - 150))
    assert against_adversary.mean() < against_zero.mean() - 150, (against_adversary, against_zero)
