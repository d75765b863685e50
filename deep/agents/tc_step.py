"""The TC step rule on batches of normalised psi, in torch, so that gradients reach nature's actor.

``tcmdp.Ball`` is the one definition of ``b = action_to_b(x)`` and ``psi' = proj_Psi(psi + b)`` (numpy). The
TC-M2TD3 adversary is trained through the critic, which needs the same map differentiable on ``(B, d)``
tensors of ``u = normalize(psi)``; in those coordinates it is

    u' = clip(u + action_to_b(x) * scale / width, 0, 1)

(``scale``: the ball's unit per dimension, ``width = high - low``; clipping to [0, 1]^d is the projection onto
Psi). The constants come from the ``Ball`` itself, and a test checks this map against ``Ball.step``.
"""

from __future__ import annotations

import torch

from tcmdp import Ball, ParamSpace


class TorchStep:
    """``u' = clip(u + action_to_b(x) * scale / width, 0, 1)`` for tensors ``u, x`` of shape ``(B, d)``."""

    def __init__(self, ball: Ball, space: ParamSpace, device: torch.device) -> None:
        per_unit = ball.radius * ball.scale(space) / space.width
        self.per_unit = torch.as_tensor(per_unit, dtype=torch.float32, device=device)
        self.l2 = ball.norm == "2"

    def __call__(self, u: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        x = x.clamp(-1.0, 1.0)
        if self.l2:
            x = x / x.norm(dim=-1, keepdim=True).clamp(min=1.0)
        return torch.addcmul(u, x, self.per_unit).clamp(0.0, 1.0)
