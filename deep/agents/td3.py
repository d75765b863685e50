"""The one TD3 core (Fujimoto et al. 2018) every method builds on, with the paper's hyper-parameters.

Same algorithm as CleanRL's ``td3_continuous_action.py``; the defaults are the paper's appendix tables
("Hyperparameters for the TD3 Agent" and "... for the M2TD3 Agent"). Per gradient step:

    a'  = clip(mu_targ(o') + clip(eps, -c, c) * scale, low, high),   eps ~ N(0, sigma^2)     (target smoothing)
    y   = r + gamma * (1 - terminated) * min_j Q_targ_j(o', a', cond')                           (clipped double Q)
    L_Q = sum_j mean((Q_j(o, a, cond) - y)^2)
    every ``policy_frequency`` steps:  L_mu = -mean(Q_1(o, mu(o), cond)),
                                       then Polyak  theta' <- theta' + tau (theta - theta')

``cond`` is an optional extra critic input (M2TD3's omega, TC-M2TD3's psi); plain TD3 has none.
Speed without changing the arithmetic: both critics are one batched network
(:class:`~tcmdp.deep.agents.nets.TwinCritic`), Adam is the fused kernel called directly (:class:`FusedAdam`;
:class:`PublicAdam` where the private op is missing), the Polyak update is one ``_foreach_lerp_``, the actor's
backward pass skips the critic's weight gradients (``backward(inputs=...)``), and no loss is read back to the host
inside the loop.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from tcmdp.deep.agents.nets import Actor, TwinCritic
from tcmdp.memory import require_memory


@dataclass
class TD3Config:
    """Hyper-parameters. TD3 table (CleanRL defaults) first, then the M2TD3 table's extra entries.

    Each field's docstring is also its ``tcmdp train`` option's help (:mod:`tcmdp.options`).
    """

    learning_rate: float = 3e-4
    """Adam's step size, actor and critics."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target networks."""
    policy_noise: float = 0.2
    """Target smoothing std, in units of the action half-range."""
    exploration_noise: float = 0.1
    """Behaviour noise std, in units of the action half-range."""
    learning_starts: int = 25_000
    """Uniform random actions (and nature actions) before this step."""
    policy_frequency: int = 2
    """Critic updates per actor update."""
    batch_size: int | None = None
    """Minibatch size; unset takes the method's table (256 TD3 table, 100 M2TD3 table)."""
    noise_clip: float = 0.5
    """Clip of the target smoothing noise, in units of the action half-range."""
    hidden: int = 256
    """Units per hidden layer."""
    buffer_size: int = 1_000_000
    """Replay capacity."""
    # M2TD3 table (Tanabe et al. 2022; used by M2TD3 and Oracle-M2TD3).
    hatomega_num: int = 5
    """M2TD3: candidates of nature's parameter omega."""
    hatomega_lr: float = 3e-4
    """M2TD3: step size of the omega candidates."""
    omega_std_rate: float = 1.0
    """M2TD3: behaviour noise on omega, std = rate * (high - low) / 2, decayed linearly to
    ``min_omega_std_rate`` over the run."""
    min_omega_std_rate: float = 0.1
    """M2TD3: the rate the behaviour noise on omega decays to."""
    omega_noise_rate: float = 0.2
    """M2TD3: target smoothing on omega, in the units of ``omega_std_rate``."""
    noise_clip_omega_rate: float = 0.5
    """M2TD3: clip of the target smoothing on omega, same units."""
    hatomega_distance: float = 0.1
    """M2TD3: restart one of two candidates closer than this (L1, normalised units)."""
    minimum_prob: float = 0.05
    """M2TD3: restart a candidate whose selection probability falls below this."""

    def __post_init__(self) -> None:
        positive = ("learning_rate", "tau", "policy_frequency", "hidden", "buffer_size", "hatomega_num", "hatomega_lr")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        # An infinite step size or noise trains nothing but NaN; a negative std or clip is no noise at all.
        for name in ("learning_rate", "hatomega_lr"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not self.tau <= 1:
            raise ValueError(f"tau must be in (0, 1] (the target's share of the online weights), got {self.tau!r}")
        scales = ("policy_noise", "exploration_noise", "noise_clip", "omega_std_rate", "min_omega_std_rate")
        for name in (*scales, "omega_noise_rate", "noise_clip_omega_rate", "hatomega_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not 0 <= self.minimum_prob < 1:
            raise ValueError(f"minimum_prob must be in [0, 1) (a selection probability), got {self.minimum_prob!r}")
        if self.batch_size is not None and not self.batch_size > 0:
            raise ValueError(f"batch_size must be > 0, got {self.batch_size!r}")
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma!r}")
        if isinstance(self.learning_starts, bool) or not isinstance(self.learning_starts, int):
            raise ValueError(f"learning_starts must be an integer, got {self.learning_starts!r}")
        if self.learning_starts < 0:
            raise ValueError(f"learning_starts must be >= 0, got {self.learning_starts!r}")

    def require_memory(self, inputs: int = 0) -> None:
        """``ValueError`` naming ``hidden`` when the networks it makes would not fit in the memory available
        (:func:`tcmdp.memory.require_memory`): the weights, targets, gradients and Adam's two moments of the actor
        and both critics, in float32. Checked before anything is written or allocated, not by the allocator's
        traceback.

        Parameters
        ----------
        inputs
            The widest network input (observation, action and condition); 0 counts the hidden layers alone.
        """
        h = self.hidden
        require_memory(4 * 16 * (h * h + h * (inputs + 1)), f"hidden={h}", "lower hidden")


class _AdamState:
    """Adam's state (first and second moments, step counts) held as lists of tensors, one per parameter, in the
    format both optimisers below save and load (a checkpoint written with one loads into the other)."""

    def __init__(self, params: list[torch.nn.Parameter], lr: float, maximize: bool = False) -> None:
        self.params, self.lr, self.maximize = list(params), lr, maximize
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]
        self.steps = [torch.zeros((), dtype=torch.float32, device=p.device) for p in self.params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    def state_dict(self) -> dict:
        return {"exp_avg": self.exp_avg, "exp_avg_sq": self.exp_avg_sq, "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        for name in ("exp_avg", "exp_avg_sq", "steps"):
            torch._foreach_copy_(getattr(self, name), state[name])


class FusedAdam(_AdamState):
    """Adam (betas 0.9/0.999, eps 1e-8, no weight decay): the kernel ``torch.optim.Adam(fused=True)`` runs, called
    directly through the private op ``torch._fused_adam_``. ``torch.optim``'s per-step Python bookkeeping costs
    about as much as the kernel itself at these sizes, and it runs up to three times per env step
    (``benchmarks/bench_td3.py --optimiser`` compares the two; docs/training.md has the numbers)."""

    def step(self) -> None:
        torch._foreach_add_(self.steps, 1.0)
        grads = [p.grad for p in self.params]
        torch._fused_adam_(
            self.params,
            grads,
            self.exp_avg,
            self.exp_avg_sq,
            [],
            self.steps,
            lr=self.lr,
            beta1=0.9,
            beta2=0.999,
            weight_decay=0.0,
            eps=1e-8,
            amsgrad=False,
            maximize=self.maximize,
        )


class PublicAdam(_AdamState):
    """The same Adam through the public ``torch.optim.Adam`` (its multi-tensor "foreach" implementation), over
    :class:`FusedAdam`'s state tensors: the fallback for a torch build without the private op.
    ``torch.optim.Adam(fused=True)`` is no fallback: it calls that same op."""

    def __init__(self, params: list[torch.nn.Parameter], lr: float, maximize: bool = False) -> None:
        super().__init__(params, lr, maximize)
        self._adam = torch.optim.Adam(self.params, lr=lr, maximize=maximize, foreach=True)
        # torch.optim.Adam creates a parameter's state on its first step unless it is there already.
        for p, m, v, t in zip(self.params, self.exp_avg, self.exp_avg_sq, self.steps):
            self._adam.state[p] = {"step": t, "exp_avg": m, "exp_avg_sq": v}

    def step(self) -> None:
        self._adam.step()


def make_adam(params: list[torch.nn.Parameter], lr: float, maximize: bool = False) -> FusedAdam | PublicAdam:
    """The optimiser of every network here: :class:`FusedAdam` where this torch has ``torch._fused_adam_``,
    else :class:`PublicAdam` (the same update and state)."""
    if hasattr(torch, "_fused_adam_"):
        return FusedAdam(params, lr, maximize)
    return PublicAdam(params, lr, maximize)


def frozen_copy(module: torch.nn.Module) -> torch.nn.Module:
    """A target network: a deep copy that autograd never tracks."""
    target = copy.deepcopy(module)
    for p in target.parameters():
        p.requires_grad_(False)
    return target


class TD3Core:
    """The TD3 networks and their gradient steps: actor ``mu(o)`` on ``[low, high]`` and twin critic
    ``Q_j(o, a, cond)`` with targets and optimisers.

    Not a method: the method TD3 is :class:`~tcmdp.deep.agents.Agent`, and every method's agent holds one core
    as ``agent.core`` (RARL's adversary a second one).

    Parameters
    ----------
    obs_dim, act_dim
        The actor's input and output sizes.
    low, high
        The action bounds.
    cfg
        The hyper-parameters.
    device
        Where the networks live.
    cond_dim
        The size of the critic's extra input (0: ``Q(o, a)``).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        low: torch.Tensor,
        high: torch.Tensor,
        cfg: TD3Config,
        device: torch.device,
        cond_dim: int = 0,
    ) -> None:
        self.cfg = cfg
        cfg.require_memory(obs_dim + act_dim + cond_dim)
        self.low, self.high = low.to(device), high.to(device)
        self.actor = Actor(obs_dim, act_dim, low, high, cfg.hidden).to(device)
        self.critic = TwinCritic(obs_dim + act_dim + cond_dim, cfg.hidden).to(device)
        self.actor_target = frozen_copy(self.actor)
        self.critic_target = frozen_copy(self.critic)
        self.actor_params = list(self.actor.parameters())
        self.actor_opt = make_adam(self.actor_params, cfg.learning_rate)
        self.critic_opt = make_adam(list(self.critic.parameters()), cfg.learning_rate)
        self._online = self.actor_params + list(self.critic.parameters())
        self._target = list(self.actor_target.parameters()) + list(self.critic_target.parameters())
        self.noise_scale = (cfg.policy_noise * self.actor.scale, cfg.noise_clip * self.actor.scale)

    @torch.no_grad()
    def target_action(self, next_obs: torch.Tensor) -> torch.Tensor:
        """``a' = clip(mu_targ(o') + clip(eps, -c, c) scale, low, high)`` (TD3 target policy smoothing)."""
        std, clip = self.noise_scale
        noise = torch.randn(next_obs.shape[0], self.low.shape[0], device=next_obs.device).mul_(std)
        noise = torch.clamp(noise, -clip, clip)
        return torch.clamp(self.actor_target(next_obs).add_(noise), self.low, self.high)

    @torch.no_grad()
    def td_target(self, rew: torch.Tensor, not_done: torch.Tensor, next_x: torch.Tensor) -> torch.Tensor:
        """``y = r + gamma (1 - terminated) min_j Q_targ_j(next_x)``, shape ``(B, 1)``."""
        return torch.addcmul(rew, not_done, self.critic_target(next_x).amin(0), value=self.cfg.gamma)

    def critic_step(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """One Adam step on ``sum_j mean((Q_j(x) - y)^2)``; returns the loss (detached, on device)."""
        q = self.critic(x)
        loss = F.mse_loss(q, y.expand_as(q), reduction="sum") / y.shape[0]
        self.critic_opt.zero_grad()
        loss.backward()
        self.critic_opt.step()
        return loss.detach()

    def actor_step(self, loss: torch.Tensor, extra: list[torch.nn.Parameter] | None = None) -> None:
        """Backpropagate ``loss`` into the actor (and ``extra`` parameters) only, then step the actor's Adam."""
        self.actor_opt.zero_grad()
        loss.backward(inputs=self.actor_params + (extra or []))
        self.actor_opt.step()

    def soft_update(self) -> None:
        """Polyak averaging of both targets: ``theta' <- theta' + tau (theta - theta')``."""
        torch._foreach_lerp_(self._target, self._online, self.cfg.tau)

    def state_dict(self) -> dict:
        return {
            name: getattr(self, name).state_dict()
            for name in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt")
        }

    def load_state_dict(self, state: dict) -> None:
        for name, value in state.items():
            getattr(self, name).load_state_dict(value)
