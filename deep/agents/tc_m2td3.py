"""TC-M2TD3: a psi-conditioned critic and an adversary actor trained through it (the paper's Table of losses).

- Critic ``Q(o_t, a_t, u_{t+1})``: the value of acting in ``o_t`` when the transition runs under psi_{t+1}
  (docs/design.md#the-game: nature moves psi, then the physics steps). TD target::

      a' = smoothed mu_targ(o_{t+1}),   x' = clip(pi_bar_targ(s_{t+1}, a', u_{t+1}) + clip(eps, -c, c), -1, 1)
      y  = r + gamma (1 - terminated) min_j Q_targ_j(o_{t+1}, a', step(u_{t+1}, x'))

- Adversary ``pi_bar(s, a, u) -> x``, ``b = ball.action_to_b(x)``: minimises ``Q_1(o, mu(o), step(u_t, x))``
  with ``x = pi_bar(s_t, mu(o_t), u_t)``, where ``step`` is the TC step rule (:class:`TorchStep`).
  The paper's released code never updates it; here it is trained. Actor: maximises the same quantity with
  the adversary's output held fixed (simultaneous max-min gradients, as M2TD3 does with its omega-hat).
  Both use one forward and one backward pass; the adversary's Adam runs with ``maximize=True`` on the
  actor's loss ``-Q``. Both are delayed by ``policy_frequency``; the adversary's target follows by Polyak.
  Target smoothing and exploration noise on ``x`` use the TD3 values (0.2 clipped at 0.5, and 0.1), in
  units of x (the ball's radius).
"""

from __future__ import annotations

import torch

from tcmdp.deep.agents.base import NatureAgent
from tcmdp.deep.agents.buffer import Batch
from tcmdp.deep.agents.nets import Actor
from tcmdp.deep.agents.tc_step import TorchStep
from tcmdp.deep.agents.td3 import frozen_copy, make_adam


class TCM2TD3Agent(NatureAgent):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        info, d = self.info, self.info.space.d
        ones = torch.ones(d)
        self.adversary = Actor(info.state_dim + info.act_dim + d, d, -ones, ones, self.cfg.hidden).to(self.device)
        self.adversary_target = frozen_copy(self.adversary)
        self.adv_params = list(self.adversary.parameters())
        self.adv_opt = make_adam(self.adv_params, self.cfg.learning_rate, maximize=True)
        self.step_u = TorchStep(info.ball, info.space, self.device)

    def cond_dim(self) -> int:
        return self.info.space.d

    def nature_actor(self) -> torch.nn.Module:
        return self.adversary

    def adversary_x(self, obs: torch.Tensor, a: torch.Tensor, u: torch.Tensor, target: bool = False) -> torch.Tensor:
        """``x = pi_bar(s, a, u)`` for a batch (``s`` = the first ``state_dim`` entries of ``obs``)."""
        net = self.adversary_target if target else self.adversary
        return net(torch.cat([obs[:, : self.info.state_dim], a, u], 1))

    def update(self, b: Batch, n: int) -> dict[str, torch.Tensor]:
        core, cfg = self.core, self.cfg
        na = core.target_action(b.next_obs)
        with torch.no_grad():
            nx = self.adversary_x(b.next_obs, na, b.u_next, target=True)
            noise = torch.randn_like(nx).mul_(cfg.policy_noise).clamp_(-cfg.noise_clip, cfg.noise_clip)
            u2 = self.step_u(b.u_next, nx.add_(noise))
        y = core.td_target(b.rew, b.not_done, torch.cat([b.next_obs, na, u2], 1))
        out = {"critic_loss": core.critic_step(torch.cat([b.obs, b.act, b.u_next], 1), y)}
        if n % cfg.policy_frequency == 0:
            a = core.actor(b.obs)
            x = self.adversary_x(b.obs, a.detach(), b.u)
            loss = -core.critic.q1(torch.cat([b.obs, a, self.step_u(b.u, x)], 1)).mean()
            self.adv_opt.zero_grad()
            core.actor_step(loss, extra=self.adv_params)
            self.adv_opt.step()
            core.soft_update()
            torch._foreach_lerp_(list(self.adversary_target.parameters()), self.adv_params, cfg.tau)
            out["actor_loss"] = loss.detach()
        return out

    def state_dict(self) -> dict:
        return {
            **super().state_dict(),
            "adversary": self.adversary.state_dict(),
            "adversary_target": self.adversary_target.state_dict(),
            "adv_opt": self.adv_opt.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        for name in ("adversary", "adversary_target", "adv_opt"):
            getattr(self, name).load_state_dict(state[name])
