"""M2TD3 (Tanabe et al. 2022, NeurIPS): max-min TD3 over a fixed-per-episode uncertainty parameter omega.

Everything is in normalised coordinates ``u = normalize(psi)``; the env receives physical psi.

- Critic ``Q(o, a, omega)`` with omega the episode's psi (the buffer's psi_t = psi_{t+1} under nature "none").
  TD target smooths omega too: ``omega' = clip(omega + clip(N(0, s^2), -c, c), 0, 1)`` with
  ``s = omega_noise_rate / 2``, ``c = noise_clip_omega_rate / 2`` (the paper's "rate * (high - low) / 2").
- ``hatomega_num`` candidates ``omega_hat_k = sigmoid(w_k)`` (logits, initialised at ``u ~ U[0, 1]^d``).
  Every delayed step the worst candidate ``k* = argmin_k mean_B Q_1(o, mu(o), omega_hat_k)`` is found on the
  batch; the actor ascends and ``w_k*`` descends ``mean_B Q_1(o, mu(o), omega_hat_k*)`` (one backward pass;
  each candidate has its own Adam state, lr ``hatomega_lr``, as the official code's per-candidate optimisers),
  and the selection probabilities move to ``p <- (1 - 1/T) p + (1/T) e_k*``, T = the last episode's length.
- Each episode (after ``learning_starts``; before it omega ~ U(Psi)): restart every candidate whose probability
  is below ``minimum_prob`` or which lies within L1 distance ``hatomega_distance`` (normalised units; the
  official code measures it in physical units) of a later candidate -- a restarted candidate gets new random
  logits, fresh Adam state and the mean probability of the others; then draw ``k ~ p`` and play
  ``omega = clip(omega_hat_k + N(0, sigma^2), 0, 1)`` with ``sigma`` decaying linearly from
  ``omega_std_rate / 2`` to ``min_omega_std_rate / 2`` over the run.
"""

from __future__ import annotations

import numpy as np
import torch

from tcmdp.deep.agents.base import Agent
from tcmdp.deep.agents.buffer import Batch

_BETAS, _EPS = (0.9, 0.999), 1e-8  # torch.optim.Adam's defaults


class M2TD3Agent(Agent):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        k, d = self.cfg.hatomega_num, self.info.space.d
        self.logits = torch.zeros(k, d, device=self.device, requires_grad=True)
        self._m = torch.zeros(k, d, device=self.device)
        self._v = torch.zeros(k, d, device=self.device)
        self._t = torch.zeros(k, 1, device=self.device)
        self.prob = torch.full((k,), 1.0 / k, device=self.device)
        for i in range(k):
            self._restart(i, set_prob=False)
        self.last_length = 1
        self.omega: np.ndarray | None = None
        self.restarts = 0

    def cond_dim(self) -> int:
        return self.info.space.d

    def _restart(self, i: int, set_prob: bool = True) -> None:
        u = np.clip(self.rng.uniform(0.0, 1.0, self.info.space.d), 1e-5, 1 - 1e-5)
        with torch.no_grad():
            self.logits[i] = torch.as_tensor(np.log(u / (1 - u)), dtype=torch.float32)
            self._m[i], self._v[i], self._t[i] = 0.0, 0.0, 0.0
            if set_prob:
                others = torch.cat([self.prob[:i], self.prob[i + 1 :]])
                self.prob[i] = others.mean()

    def candidates(self) -> np.ndarray:
        """The candidates omega_hat_k in normalised units, shape ``(hatomega_num, d)``."""
        return torch.sigmoid(self.logits).detach().cpu().numpy()

    def episode_psi(self, step: int, total_steps: int) -> np.ndarray:
        space, cfg = self.info.space, self.cfg
        if step < cfg.learning_starts:
            self.omega = space.sample_uniform(self.rng)
            return self.omega
        hat, prob = self.candidates(), self.prob.cpu().numpy()
        restart = set(np.flatnonzero(prob < cfg.minimum_prob).tolist())
        for i in range(len(hat)):
            if any(np.abs(hat[i] - hat[j]).sum() <= cfg.hatomega_distance for j in range(i + 1, len(hat))):
                restart.add(i)
        for i in sorted(restart):
            self._restart(i)
        self.restarts += len(restart)
        with torch.no_grad():
            self.prob.div_(self.prob.sum())
        hat, prob = self.candidates(), self.prob.cpu().numpy().astype(float)
        k = self.rng.choice(len(prob), p=prob / prob.sum())
        frac = min(1.0, step / max(1, total_steps))
        sigma = (cfg.omega_std_rate + frac * (cfg.min_omega_std_rate - cfg.omega_std_rate)) / 2
        u = np.clip(hat[k] + self.rng.normal(0.0, sigma, space.d), 0.0, 1.0)
        self.omega = space.project(space.denormalize(u))
        return self.omega

    def end_episode(self, length: int) -> None:
        self.last_length = max(1, length)

    def update(self, b: Batch, n: int) -> dict[str, torch.Tensor]:
        core, cfg = self.core, self.cfg
        na = core.target_action(b.next_obs)
        with torch.no_grad():
            clip = cfg.noise_clip_omega_rate / 2
            noise = torch.randn_like(b.u).mul_(cfg.omega_noise_rate / 2).clamp_(-clip, clip)
            u2 = (b.u + noise).clamp_(0.0, 1.0)
        y = core.td_target(b.rew, b.not_done, torch.cat([b.next_obs, na, u2], 1))
        out = {"critic_loss": core.critic_step(torch.cat([b.obs, b.act, b.u], 1), y)}
        if n % cfg.policy_frequency == 0:
            out["actor_loss"] = self._actor_and_hatomega_step(b.obs)
            core.soft_update()
        return out

    def _actor_and_hatomega_step(self, obs: torch.Tensor) -> torch.Tensor:
        core, k, bsz = self.core, self.cfg.hatomega_num, obs.shape[0]
        a = core.actor(obs)
        with torch.no_grad():  # worst candidate on this batch, all candidates in one forward pass
            hat = torch.sigmoid(self.logits)
            x = torch.cat([obs.repeat(k, 1), a.detach().repeat(k, 1), hat.repeat_interleave(bsz, 0)], 1)
            worst = core.critic.q1(x).view(k, bsz).mean(1).argmin().view(1)
        omega = torch.sigmoid(self.logits.index_select(0, worst)).expand(bsz, -1)
        loss = -core.critic.q1(torch.cat([obs, a, omega], 1)).mean()
        self.logits.grad = None
        core.actor_step(loss, extra=[self.logits])
        with torch.no_grad():
            # Adam on row k* only; the candidate descends Q, i.e. ascends the actor's loss -Q.
            grad = self.logits.grad.neg()
            mask = torch.zeros(k, 1, device=self.device).index_fill_(0, worst, 1.0)
            self._t.add_(mask)
            self._m.lerp_(grad, mask * (1 - _BETAS[0]))
            self._v.lerp_(grad * grad, mask * (1 - _BETAS[1]))
            t = self._t.clamp(min=1.0)
            m_hat = self._m / (1 - _BETAS[0] ** t)
            v_hat = self._v / (1 - _BETAS[1] ** t)
            self.logits.sub_(mask * self.cfg.hatomega_lr * m_hat / (v_hat.sqrt() + _EPS))
            c = 1.0 / self.last_length
            self.prob.mul_(1 - c).add_(mask.view(-1), alpha=c)
        return loss.detach()

    def stats(self) -> dict[str, float]:
        prob = self.prob.cpu().numpy()
        out = {"m2td3/restarts": float(self.restarts), "m2td3/prob_max": float(prob.max())}
        for j, value in enumerate(self.candidates()[int(prob.argmax())]):
            out[f"m2td3/best_hat_u{j}"] = float(value)
        return out

    def state_dict(self) -> dict:
        extra = {name: getattr(self, name).detach().clone() for name in ("logits", "_m", "_v", "_t", "prob")}
        return {**super().state_dict(), **extra, "last_length": self.last_length, "restarts": self.restarts}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            for name in ("logits", "_m", "_v", "_t", "prob"):
                getattr(self, name).copy_(state[name])
        self.last_length, self.restarts = int(state["last_length"]), int(state["restarts"])
