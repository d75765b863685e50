"""The eager TD3 reference: a plain torch loop of the same shape as CleanRL's ``td3_continuous_action.py``.

``gymnasium.make(env_id)``, two separate ``nn.Sequential``-style Q-networks, default Adam, a numpy replay buffer
sampled into fresh tensors every step, one update per env step, the actor every second step,
parameter-by-parameter Polyak copies, and a loss read back every 100 steps for logging.
``benchmarks/bench_td3.py`` times ``tcmdp.deep.train.Trainer`` against it, and a test checks that one update of
``tcmdp.deep.agents.td3.TD3Core`` gives the same weights as :meth:`EagerTD3.update`.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

# CleanRL's defaults, which are the paper's TD3 table.
GAMMA, TAU, POLICY_NOISE, NOISE_CLIP, EXPLORATION_NOISE, BATCH, POLICY_FREQUENCY = 0.99, 0.005, 0.2, 0.5, 0.1, 256, 2


class QNetwork(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc3 = nn.Linear(256, 1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        x = torch.cat([x, a], 1)
        return self.fc3(F.relu(self.fc2(F.relu(self.fc1(x)))))


class RefActor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc_mu = nn.Linear(256, act_dim)
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.fc2(F.relu(self.fc1(x))))
        return torch.tanh(self.fc_mu(x)) * self.action_scale + self.action_bias


class EagerTD3:
    """The reference loop; ``run(n)`` continues it for ``n`` env steps (the first ``learning_starts`` are random)."""

    def __init__(self, env_id: str, learning_starts: int, capacity: int, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        self.env = env = gym.make(env_id)
        self.low, self.high = env.action_space.low, env.action_space.high
        obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
        self.actor = RefActor(obs_dim, act_dim, self.low, self.high)
        self.qf1, self.qf2 = QNetwork(obs_dim, act_dim), QNetwork(obs_dim, act_dim)
        self.qf1_target, self.qf2_target = copy.deepcopy(self.qf1), copy.deepcopy(self.qf2)
        self.target_actor = copy.deepcopy(self.actor)
        self.q_optimizer = torch.optim.Adam(list(self.qf1.parameters()) + list(self.qf2.parameters()), lr=3e-4)
        self.actor_optimizer = torch.optim.Adam(list(self.actor.parameters()), lr=3e-4)
        self.buf = {
            "obs": np.zeros((capacity, obs_dim), np.float32),
            "next_obs": np.zeros((capacity, obs_dim), np.float32),
            "actions": np.zeros((capacity, act_dim), np.float32),
            "rewards": np.zeros(capacity, np.float32),
            "dones": np.zeros(capacity, np.float32),
        }
        self.learning_starts, self.global_step = learning_starts, 0
        self.obs, _ = env.reset(seed=seed)

    def run(self, n: int) -> None:
        env, actor, buf, low, high = self.env, self.actor, self.buf, self.low, self.high
        for global_step in range(self.global_step, self.global_step + n):
            if global_step < self.learning_starts:
                actions = env.action_space.sample()
            else:
                with torch.no_grad():
                    actions = actor(torch.Tensor(self.obs).unsqueeze(0))[0]
                    actions += torch.normal(0, actor.action_scale * EXPLORATION_NOISE)
                    actions = actions.cpu().numpy().clip(low, high)
            next_obs, reward, terminated, truncated, _ = env.step(actions)
            for key, value in zip(buf, (self.obs, next_obs, actions, reward, terminated)):
                buf[key][global_step] = value
            self.obs = next_obs if not (terminated or truncated) else env.reset()[0]
            if global_step > self.learning_starts:
                idx = self.rng.integers(0, global_step + 1, BATCH)
                batch = (torch.tensor(buf[k][idx]) for k in ("obs", "next_obs", "actions", "rewards", "dones"))
                qf_loss = self.update(*batch, global_step)
                if global_step % 100 == 0:
                    qf_loss.item()  # CleanRL logs losses every 100 steps
        self.global_step += n

    def update(
        self,
        data_obs: torch.Tensor,
        data_next: torch.Tensor,
        data_act: torch.Tensor,
        data_rew: torch.Tensor,
        data_done: torch.Tensor,
        global_step: int,
    ) -> torch.Tensor:
        """One gradient step on a mini-batch (rewards and dones of shape ``(B,)``); returns the critic loss."""
        qf1, qf2, qf1_target, qf2_target, actor, target_actor = (
            self.qf1,
            self.qf2,
            self.qf1_target,
            self.qf2_target,
            self.actor,
            self.target_actor,
        )
        with torch.no_grad():
            clipped_noise = (torch.randn_like(data_act) * POLICY_NOISE).clamp(-NOISE_CLIP, NOISE_CLIP)
            next_state_actions = (target_actor(data_next) + clipped_noise * target_actor.action_scale).clamp(
                torch.tensor(self.low), torch.tensor(self.high)
            )
            qf1_next_target = qf1_target(data_next, next_state_actions)
            qf2_next_target = qf2_target(data_next, next_state_actions)
            min_qf_next_target = torch.min(qf1_next_target, qf2_next_target)
            next_q_value = data_rew + (1 - data_done) * GAMMA * min_qf_next_target.view(-1)
        qf1_a_values = qf1(data_obs, data_act).view(-1)
        qf2_a_values = qf2(data_obs, data_act).view(-1)
        qf_loss = F.mse_loss(qf1_a_values, next_q_value) + F.mse_loss(qf2_a_values, next_q_value)
        self.q_optimizer.zero_grad()
        qf_loss.backward()
        self.q_optimizer.step()
        if global_step % POLICY_FREQUENCY == 0:
            actor_loss = -qf1(data_obs, actor(data_obs)).mean()
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()
            for net, target in ((actor, target_actor), (qf1, qf1_target), (qf2, qf2_target)):
                for param, target_param in zip(net.parameters(), target.parameters()):
                    target_param.data.copy_(TAU * param.data + (1 - TAU) * target_param.data)
        return qf_loss
