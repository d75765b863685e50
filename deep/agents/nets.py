"""The networks of the TD3 core: a deterministic tanh actor and a twin critic run as one batched network.

Both are the paper's architecture (appendix "Neural network architecture"): input -> 256 -> 256 -> output,
ReLU in between. The twin critic stacks the weights of its two Q-networks on a leading axis of size 2, so each
layer of both critics is a single ``torch.baddbmm`` (half the kernel launches and autograd nodes of two separate
``nn.Sequential`` critics, same arithmetic). Initialisation matches ``nn.Linear``'s default,
``U(-1/sqrt(fan_in), 1/sqrt(fan_in))`` for weights and biases, independently per critic.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def _uniform(shape: tuple[int, ...], fan_in: int) -> nn.Parameter:
    bound = 1.0 / math.sqrt(fan_in)
    return nn.Parameter(torch.empty(shape).uniform_(-bound, bound))


class Actor(nn.Module):
    """``mu(o) = bias + scale * tanh(f(o))``: a deterministic policy onto the box ``[low, high]``."""

    def __init__(self, obs_dim: int, act_dim: int, low: torch.Tensor, high: torch.Tensor, hidden: int = 256) -> None:
        super().__init__()
        self.l1 = nn.Linear(obs_dim, hidden)
        self.l2 = nn.Linear(hidden, hidden)
        self.l3 = nn.Linear(hidden, act_dim)
        self.register_buffer("scale", ((high - low) / 2).float())
        self.register_buffer("bias", ((high + low) / 2).float())

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.l1(obs))
        h = torch.relu(self.l2(h))
        return torch.addcmul(self.bias, torch.tanh(self.l3(h)), self.scale)


class TwinCritic(nn.Module):
    """``n`` independent Q-networks ``Q_j(x)``, ``x = [obs, action, cond]``, evaluated together.

    ``forward(x)`` returns shape ``(n, B, 1)``; ``q1(x)`` evaluates only the first network (the actor's loss
    uses ``Q_1``, as in TD3).
    """

    def __init__(self, in_dim: int, hidden: int = 256, n: int = 2) -> None:
        super().__init__()
        self.w1, self.b1 = _uniform((n, in_dim, hidden), in_dim), _uniform((n, 1, hidden), in_dim)
        self.w2, self.b2 = _uniform((n, hidden, hidden), hidden), _uniform((n, 1, hidden), hidden)
        self.w3, self.b3 = _uniform((n, hidden, 1), hidden), _uniform((n, 1, 1), hidden)
        self.n = n

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.baddbmm(self.b1, x.expand(self.n, *x.shape), self.w1).relu_()
        h = torch.baddbmm(self.b2, h, self.w2).relu_()
        return torch.baddbmm(self.b3, h, self.w3)

    def q1(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.addmm(self.b1[0], x, self.w1[0]).relu_()
        h = torch.addmm(self.b2[0], h, self.w2[0]).relu_()
        return torch.addmm(self.b3[0], h, self.w3[0])
