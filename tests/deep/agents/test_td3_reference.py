"""TD3's update is the eager CleanRL-shaped reference's update: same weights and batch in, same weights out.

``benchmarks/bench_td3.py`` times the two; this checks they compute the same thing. The core batches both critics
into one network, calls the fused Adam kernel directly, takes the Polyak step as one lerp and scales the target
noise in another order, so the two agree to float32 rounding, not bit for bit: after a few Adam steps the weights
(of order 0.1) differ by a few ulps, well inside rtol 1e-5 / atol 1e-6, while one step moves a weight by about the
learning rate, 3e-4, and a target weight by tau times that, so a changed hyper-parameter or a missing term shows.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from benchmarks.eager_td3 import EagerTD3
from tcmdp import Ball
from tcmdp.deep.agents import METHODS, TD3Config
from tcmdp.deep.agents.base import Agent, EnvInfo
from tcmdp.deep.agents.buffer import Batch
from tcmdp.deep.envs import make_env

ENV = "Pendulum-v1"  # action scale 2: the target noise's scaling is exercised
BATCH, UPDATES = 256, 4  # four updates: two actor steps and two Polyak steps (policy_frequency 2)


def core_from_reference(ref: EagerTD3, cfg: TD3Config) -> Agent:
    """A TD3 agent whose actor, critics and targets hold the reference's weights."""
    agent = Agent(
        METHODS["TD3"], EnvInfo.from_env(make_env(ENV), Ball(0)), cfg, torch.device("cpu"), np.random.default_rng(0)
    )
    core = agent.core
    with torch.no_grad():
        for actor, ref_actor in ((core.actor, ref.actor), (core.actor_target, ref.target_actor)):
            for ours, theirs in zip((actor.l1, actor.l2, actor.l3), (ref_actor.fc1, ref_actor.fc2, ref_actor.fc_mu)):
                ours.weight.copy_(theirs.weight)
                ours.bias.copy_(theirs.bias)
        for critic, qfs in ((core.critic, (ref.qf1, ref.qf2)), (core.critic_target, (ref.qf1_target, ref.qf2_target))):
            for j, qf in enumerate(qfs):
                for w, b, layer in ((critic.w1, critic.b1, qf.fc1), (critic.w2, critic.b2, qf.fc2)):
                    w[j].copy_(layer.weight.T)
                    b[j, 0].copy_(layer.bias)
                critic.w3[j].copy_(qf.fc3.weight.T)
                critic.b3[j, 0].copy_(qf.fc3.bias)
    return agent


def reference_weights(ref: EagerTD3) -> dict[str, torch.Tensor]:
    """The reference's networks in the core's layout (twin critics stacked, weights as ``x @ w``)."""

    def critic(qf1, qf2) -> dict[str, torch.Tensor]:
        out = {}
        for n, name in enumerate(("fc1", "fc2", "fc3"), 1):
            layers = (getattr(qf1, name), getattr(qf2, name))
            out[f"w{n}"] = torch.stack([layer.weight.T for layer in layers])
            out[f"b{n}"] = torch.stack([layer.bias[None] for layer in layers])
        return out

    def actor(a) -> dict[str, torch.Tensor]:
        layers = {"l1": a.fc1, "l2": a.fc2, "l3": a.fc_mu}
        return {f"{n}.{k}": getattr(layer, k) for n, layer in layers.items() for k in ("weight", "bias")}

    return {
        **{f"actor.{k}": v for k, v in actor(ref.actor).items()},
        **{f"actor_target.{k}": v for k, v in actor(ref.target_actor).items()},
        **{f"critic.{k}": v for k, v in critic(ref.qf1, ref.qf2).items()},
        **{f"critic_target.{k}": v for k, v in critic(ref.qf1_target, ref.qf2_target).items()},
    }


def core_weights(agent: Agent) -> dict[str, torch.Tensor]:
    core = agent.core
    return {
        f"{name}.{k}": v
        for name in ("actor", "actor_target", "critic", "critic_target")
        for k, v in getattr(core, name).named_parameters()
    }


def updated_weights(cfg: TD3Config, seed: int = 0) -> tuple[dict, dict, dict]:
    """(initial, reference's, core's) weights after UPDATES updates on the same random batches and noise."""
    torch.set_num_threads(1)
    ref = EagerTD3(ENV, learning_starts=0, capacity=1, seed=seed)
    agent = core_from_reference(ref, cfg)
    initial = {k: v.detach().clone() for k, v in reference_weights(ref).items()}
    rng = np.random.default_rng(seed)
    space = agent.info.space
    for n in range(UPDATES):
        obs, next_obs = (torch.tensor(rng.uniform(-1, 1, (BATCH, 3)), dtype=torch.float32) for _ in range(2))
        act = torch.tensor(rng.uniform(-2, 2, (BATCH, 1)), dtype=torch.float32)
        rew = torch.tensor(rng.uniform(-16, 0, BATCH), dtype=torch.float32)
        done = torch.tensor(rng.random(BATCH) < 0.1, dtype=torch.float32)
        psi = torch.zeros(BATCH, space.d)
        torch.manual_seed(1000 + n)  # the target-smoothing noise: both draw one (BATCH, act_dim) normal first
        ref.update(obs, next_obs, act, rew, done, global_step=n)
        torch.manual_seed(1000 + n)
        batch = Batch(obs, act, psi, rew[:, None], 1 - done[:, None], psi, psi, psi, psi, next_obs)
        agent.update(batch, n)
    return initial, reference_weights(ref), core_weights(agent)


@pytest.mark.floatpath
def test_td3_core_update_is_the_eager_reference_update():
    initial, ref, ours = updated_weights(TD3Config(batch_size=BATCH))
    assert ref.keys() == ours.keys()
    for name in ref:
        assert not torch.equal(ref[name], initial[name]), f"{name} did not move"  # every network was updated
        torch.testing.assert_close(ours[name], ref[name], rtol=1e-5, atol=1e-6, msg=lambda m, k=name: f"{k}: {m}")


@pytest.mark.floatpath
@pytest.mark.parametrize(
    "change", [{"gamma": 0.9}, {"tau": 0.02}, {"learning_rate": 3.3e-4}, {"policy_noise": 0.3}, {"noise_clip": 0.1}]
)
def test_a_changed_hyper_parameter_breaks_the_match(change):
    """The tolerance is tight enough to see each hyper-parameter: the equality above can fail."""
    _, ref, ours = updated_weights(TD3Config(batch_size=BATCH, **change))
    assert any(not torch.allclose(ours[k], ref[k], rtol=1e-5, atol=1e-6) for k in ref)
