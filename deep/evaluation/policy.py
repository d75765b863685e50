"""The frozen agent as a batched deterministic policy: :func:`rowwise_policy` (what the protocols evaluate) and
:func:`batched_policy` (a plain batched forward).

A float32 matrix product over a batch sums in another order than over one row, so a plain batched forward gives
actions a few ulp away from one-observation forwards, and Hopper's contacts amplify that into different returns.
Every row of :func:`rowwise_policy` equals its one-observation forward bit for bit, so the protocols' numbers do
not depend on how many observations go through the actor at once.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch.overrides import TorchFunctionMode


def batched_policy(actor: torch.nn.Module, device: torch.device | str = "cpu") -> Callable[[np.ndarray], np.ndarray]:
    """``obs (n, obs_dim) -> mu(obs) (n, act_dim)``: one forward pass for a batch, no autograd."""
    device = torch.device(device)

    def policy(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device)
            return actor(x).cpu().numpy()

    return policy


# Below this many multiply-adds per row ATen's bmm takes a naive loop instead of BLAS (aten/src/ATen/native/
# LinearAlgebra.cpp, baddbmm_with_gemm_), which sums in yet another order; such layers go row by row.
_BMM_NAIVE_BELOW = 400


class _RowwiseLinear(TorchFunctionMode):
    """``F.linear`` on a batch ``(n, k)`` as n one-row products (a batched matmul with one row per matrix),
    which BLAS computes exactly as it computes the product of a single ``(1, k)`` row."""

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func is not F.linear:
            return func(*args, **kwargs)
        x, weight = args[0], args[1]
        bias = args[2] if len(args) > 2 else kwargs.get("bias")
        if x.ndim != 2 or len(x) == 1:
            return func(*args, **kwargs)
        if weight.shape[0] * weight.shape[1] < _BMM_NAIVE_BELOW:
            return torch.cat([func(row, weight, bias) for row in x.split(1)])
        rows, w = x[:, None, :], weight.T.expand(len(x), -1, -1)
        out = torch.bmm(rows, w) if bias is None else torch.baddbmm(bias.expand(len(x), 1, -1), rows, w)
        return out[:, 0]


def rowwise_policy(actor: torch.nn.Module, device: torch.device | str = "cpu") -> Callable[[np.ndarray], np.ndarray]:
    """``obs (n, obs_dim) -> mu(obs) (n, act_dim)`` in one forward whose row ``i`` is bit-identical to
    ``actor(obs[i:i+1])`` (``Agent.policy``) for an actor made of ``nn.Linear`` layers and element-wise maps."""
    device = torch.device(device)

    def policy(obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode(), _RowwiseLinear():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device)
            return actor(x).cpu().numpy()

    return policy
