"""RARL and TC-RARL: the protagonist's TD3 and an adversary TD3 that plays nature's action.

The adversary (Pinto et al. 2017, here on TD3 as in the paper) is a full TD3 agent on its own MDP:
observation ``z_t = [s_t, a_t, u_t]`` (the raw state, the protagonist's action, ``u_t = normalize(psi_t)``;
docs/design.md#the-game), action ``x_t in [-1, 1]^d``, reward ``-r_t``, critic ``Qbar(z_t, x_t)``.
Its TD target uses the protagonist's smoothed target action at ``s_{t+1}``:
``z_{t+1} = [s_{t+1}, a'_{t+1}, u_{t+1}]``, ``ybar = -r + gamma (1 - terminated) min_j Qbar_targ_j(z_{t+1}, x')``.

Alternation (the paper leaves it open for an off-policy learner): every env step takes one protagonist
gradient step with the adversary fixed, then one adversary gradient step against the just-updated
protagonist (RARL's N_pro = N_adv = 1). Both actors are delayed by ``policy_frequency`` as in TD3.
What x_t does is the env's business: nature "rarl" jumps to ``psi_{t+1} = denormalize((x_t + 1) / 2)``,
nature "tc" moves ``psi_{t+1} = proj(psi_t + b(x_t))`` with ``||b|| <= L`` (TC-RARL).
"""

from __future__ import annotations

import torch

from tcmdp.deep.agents.base import NatureAgent
from tcmdp.deep.agents.buffer import Batch
from tcmdp.deep.agents.td3 import TD3Core


class RARLAgent(NatureAgent):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        info, d = self.info, self.info.space.d
        ones = torch.ones(d)
        self.adversary = TD3Core(info.state_dim + info.act_dim + d, d, -ones, ones, self.cfg, self.device)

    def nature_actor(self) -> torch.nn.Module:
        return self.adversary.actor

    def update(self, b: Batch, n: int) -> dict[str, torch.Tensor]:
        adv, sd = self.adversary, self.info.state_dim
        delayed = n % self.cfg.policy_frequency == 0
        out, na = self.td3_step(b, n)  # protagonist first, adversary fixed
        # Adversary step on reward -r.
        z = torch.cat([b.obs[:, :sd], b.act, b.u], 1)
        z_next = torch.cat([b.next_obs[:, :sd], na, b.u_next], 1)
        nx = adv.target_action(z_next)
        y_adv = adv.td_target(b.rew.neg(), b.not_done, torch.cat([z_next, nx], 1))
        out["adv_critic_loss"] = adv.critic_step(torch.cat([z, b.nature], 1), y_adv)
        if delayed:
            loss = -adv.critic.q1(torch.cat([z, adv.actor(z)], 1)).mean()
            adv.actor_step(loss)
            adv.soft_update()
            out["adv_actor_loss"] = loss.detach()
        return out

    def state_dict(self) -> dict:
        return {**super().state_dict(), "adversary": self.adversary.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.adversary.load_state_dict(state["adversary"])
