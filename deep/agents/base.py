"""The agent interface the trainer drives, and the plain TD3 agent (methods TD3 and DR).

An agent turns observations into env actions (the agent's ``a_t``, plus nature's ``x_t`` when nature learns),
may choose each episode's psi (M2TD3), and runs one gradient step per env step on a replay mini-batch.
Losses come back as device tensors so the trainer can average them without a host sync per step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from tcmdp import Ball, ParamSpace
from tcmdp.deep.agents.buffer import Batch
from tcmdp.deep.agents.td3 import TD3Config, TD3Core
from tcmdp.deep.methods import Method


@dataclass(frozen=True)
class EnvInfo:
    """What an agent needs to know about its env."""

    obs_dim: int
    act_dim: int
    state_dim: int  # the first state_dim entries of an observation are the raw state s_t
    act_low: np.ndarray
    act_high: np.ndarray
    space: ParamSpace
    ball: Ball

    @classmethod
    def from_env(cls, env: Any, ball: Ball) -> EnvInfo:
        """What an agent needs to know about an env built by ``tcmdp.deep.envs.make_env``.

        Parameters
        ----------
        env
            An env of ``make_env`` (any nature and observation variant).
        ball
            The TC ball the run is configured with.

        Returns
        -------
        EnvInfo
        """
        agent_space = env.get_wrapper_attr("agent_action_space")
        return cls(
            obs_dim=int(env.observation_space.shape[0]),
            act_dim=int(agent_space.shape[0]),
            state_dim=int(env.get_wrapper_attr("state_dim")),
            act_low=agent_space.low.astype(np.float32),
            act_high=agent_space.high.astype(np.float32),
            space=env.get_wrapper_attr("param_space"),
            ball=ball,
        )


class Agent:
    """The agent of the methods TD3 and DR (family ``td3``), and the base class of every other agent.

    It holds the protagonist's :class:`~tcmdp.deep.agents.td3.TD3Core` as ``core``, explores, and saves and loads
    its state; the subclasses add nature's side of the game (RARL, TC-M2TD3) or the candidate omegas (M2TD3).

    Parameters
    ----------
    method
        The method's entry of ``tcmdp.deep.methods.METHODS``.
    info
        What the agent needs to know about its env.
    cfg
        The TD3 hyper-parameters.
    device
        Where the networks live.
    rng
        The run's generator (exploration noise, random actions).
    """

    adversarial = False  # whether the env action is the pair (a_t, x_t)

    def __init__(
        self, method: Method, info: EnvInfo, cfg: TD3Config, device: torch.device, rng: np.random.Generator
    ) -> None:
        self.method, self.info, self.cfg, self.device, self.rng = method, info, cfg, torch.device(device), rng
        self.low = torch.as_tensor(info.act_low, dtype=torch.float32)
        self.high = torch.as_tensor(info.act_high, dtype=torch.float32)
        self._act_std = cfg.exploration_noise * (info.act_high - info.act_low) / 2
        self.core = TD3Core(info.obs_dim, info.act_dim, self.low, self.high, cfg, self.device, self.cond_dim())

    def cond_dim(self) -> int:
        """Size of the critic's extra input (0: ``Q(o, a)``)."""
        return 0

    # --- acting -------------------------------------------------------------------------------------------
    def _infer(self, net: torch.nn.Module, x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return net(torch.from_numpy(x).to(self.device).unsqueeze(0))[0].cpu().numpy()

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy ``mu(o)`` (evaluation)."""
        return self._infer(self.core.actor, np.asarray(obs, dtype=np.float32))

    def act(self, obs: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Behaviour actions ``(a_t, x_t)``: ``mu(o) + N(0, (0.1 scale)^2)`` clipped; ``x_t`` is None here."""
        a = self.policy(obs) + self.rng.normal(0.0, self._act_std)
        return np.clip(a, self.info.act_low, self.info.act_high).astype(np.float32), None

    def random_action(self) -> tuple[np.ndarray, np.ndarray | None]:
        """Uniform actions, used before ``learning_starts``."""
        return self.rng.uniform(self.info.act_low, self.info.act_high).astype(np.float32), None

    def episode_psi(self, step: int, total_steps: int) -> np.ndarray | None:
        """psi_0 the agent chooses for the next episode (None: the env's psi_0 rule)."""
        return None

    def end_episode(self, length: int) -> None:
        """Called when an episode ends, with its length."""

    # --- learning -----------------------------------------------------------------------------------------
    def update(self, b: Batch, n: int) -> dict[str, torch.Tensor]:
        """Gradient step number ``n`` (0-based) on mini-batch ``b``; returns detached losses."""
        return self.td3_step(b, n)[0]

    def td3_step(self, b: Batch, n: int) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """The plain TD3 step of the protagonist; also returns the smoothed target action ``a'``."""
        core = self.core
        na = core.target_action(b.next_obs)
        y = core.td_target(b.rew, b.not_done, torch.cat([b.next_obs, na], 1))
        out = {"critic_loss": core.critic_step(torch.cat([b.obs, b.act], 1), y)}
        if n % self.cfg.policy_frequency == 0:
            loss = -core.critic.q1(torch.cat([b.obs, core.actor(b.obs)], 1)).mean()
            core.actor_step(loss)
            core.soft_update()
            out["actor_loss"] = loss.detach()
        return out, na

    def stats(self) -> dict[str, float]:
        """Method-specific scalars for the metrics (read at log time, so host syncs are fine here)."""
        return {}

    # --- checkpoints --------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"core": self.core.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.core.load_state_dict(state["core"])


class NatureAgent(Agent):
    """An agent whose nature is a learner too: the env action is ``(a_t, x_t)``, ``x_t = nature(s_t, a_t, u_t)``.

    The nature actor observes ``z_t = [s_t, a_t, u_t]`` (docs/design.md#observations) whatever the agent's variant, and
    explores with the agent's noise, ``N(0, 0.1^2)`` on ``x in [-1, 1]^d``; before ``learning_starts``
    ``x_t ~ U[-1, 1]^d``.
    """

    adversarial = True

    def nature_actor(self) -> torch.nn.Module:
        raise NotImplementedError

    def act(self, obs: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, _ = super().act(obs, u)
        z = np.concatenate([obs[: self.info.state_dim], a, u]).astype(np.float32)
        x = self._infer(self.nature_actor(), z) + self.rng.normal(0.0, self.cfg.exploration_noise, u.shape)
        return a, np.clip(x, -1.0, 1.0).astype(np.float32)

    def random_action(self) -> tuple[np.ndarray, np.ndarray]:
        a, _ = super().random_action()
        return a, self.rng.uniform(-1.0, 1.0, self.info.space.d).astype(np.float32)
