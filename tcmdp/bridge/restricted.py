"""An exact TC nature at a small radius: nature restricted to one psi dimension, on a 1-D psi grid whose step is L.

The 2-D psi grid of :mod:`tcmdp.bridge.exact_nature` resolves L = 0.1 normalised (11 points a dimension); at the
Pendulum study's L = 0.00128 it would need 783 points a dimension, 613,089 psi points. Restricted to one psi
dimension ``k`` (the other held at its psi_0), nature's problem needs only a 1-D grid: ``n`` points
``u_j = j / (n - 1)`` in dimension ``k``, with ``n - 1 = ceil(1 / L)`` so that one grid step ``L_g = 1 / (n - 1)``
is at most L (at L = 0.1 it is L itself; at 0.00128 it is 0.99904 L). Nature moves at most one grid step a time
step, so its exact optimum is an adversary of the ball of radius ``L_g <= L``: achievable, and so an upper bound on
the unrestricted TC worst case at L as well.

The solve. Against the agent's deterministic actor on the grid (its torque ``a(g, s)`` at grid state ``s`` of the
discretised pendulum, :class:`tcmdp.theory.models.pendulum.PendulumGrid`, and psi grid point ``g``, as the
oracle agent observes it; a vanilla agent's does not depend on ``g``), the undiscounted ``T``-step worst case by
backward induction from ``V_T = 0``:

    V_t[g, s] = r(s, a(g, s)) + min_{g' in {g - 1, g, g + 1}} sum_i w_i V_{t+1}[g', s_i],

``(s_i, w_i)`` the bilinear spread of Pendulum-v1's successor of ``(s, a(g, s))`` under psi ``g'``, ``r``
gymnasium's reward ``-(angle^2 + 0.1 thdot^2 + 0.001 u^2)`` (so ``V`` is in gym units). Timing as in
:mod:`tcmdp.bridge.exact_nature`: the agent acts on psi_t, nature picks psi_{t+1}, the physics steps under it.

The play. In the gym env, from its true continuous state ``(th, thdot)``, its psi (on the grid) and the agent's
actual torque, each of the three moves is scored by one model step valued by ``V_{t+1}``, and nature moves to the
lowest: ``x = +-1`` or 0 in dimension ``k`` of an env whose ball has radius ``L_g`` (normalised, L-inf), 0 in the
others. Every restricted nature of the comparison (``horizon`` and ``search`` with ``dims=(k,)``, and ``zero``)
plays the same episodes in that env: the static protocol's episodes at the points of its grid whose held
coordinate is the chosen one, psi_0's dimension ``k`` rounded to the 1-D grid.

Cost: the tabular actor (one batched forward over the ``n S`` grid points for an oracle agent), three sparse
matrices of ``4 n S`` entries, ``3 T`` sparse products; ``V`` kept in float32, ``(T + 1) n S`` numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import scipy.sparse as sp

from tcmdp import Ball, param_space
from tcmdp.theory import PendulumConfig
from tcmdp.theory.models.pendulum import MAX_TORQUE, PendulumGrid, pendulum_step

HORIZON = 200  # Pendulum-v1's episode length


def grid_points(radius: float) -> int:
    """``n``: the fewest points of a 1-D grid over [0, 1] whose step is at most ``radius`` (normalised)."""
    if not 0 < radius <= 1:
        raise ValueError(f"radius must be in (0, 1] normalised, got {radius!r}")
    return int(np.ceil(1.0 / radius - 1e-9)) + 1


def state_grid(cfg: PendulumConfig) -> PendulumGrid:
    """The discretised pendulum's state grid (:func:`tcmdp.theory.make_pendulum`'s)."""
    return PendulumGrid(
        theta=-np.pi + 2 * np.pi * np.arange(cfg.n_theta) / cfg.n_theta,
        thdot=np.linspace(-8.0, 8.0, cfg.n_thdot),
        torque=np.linspace(-MAX_TORQUE, MAX_TORQUE, cfg.n_torque),
    )


def _gym_cost(th: np.ndarray, thdot: np.ndarray, u: np.ndarray) -> np.ndarray:
    angle = ((th + np.pi) % (2 * np.pi)) - np.pi
    return angle**2 + 0.1 * thdot**2 + 0.001 * u**2


class RestrictedExactNature:
    """The exact nature restricted to psi dimension ``dim`` (module docstring), as a nature policy.

    Parameters
    ----------
    actor
        The agent's deterministic policy, batched ``obs (n, obs_dim) -> torque (n, 1)`` (any batching: it only
        builds the table).
    variant
        ``"vanilla"`` or ``"oracle"`` (a stacked agent has no policy on ``(s, psi)``).
    dim
        The psi dimension nature moves (0 mass, 1 length).
    held
        The other dimension's value (physical units), the episodes' psi_0 there.
    radius
        The study's L (normalised, L-inf); nature moves one step of the grid of :func:`grid_points` at most.
    cfg
        The state grid (``n_theta``, ``n_thdot``; torques are the agent's own).
    horizon
        T, the episode length.
    """

    name = "exact-1d"

    def __init__(
        self,
        actor: Callable[[np.ndarray], np.ndarray],
        variant: str,
        dim: int,
        held: float,
        radius: float,
        cfg: PendulumConfig | None = None,
        horizon: int = HORIZON,
    ) -> None:
        if variant not in ("vanilla", "oracle"):
            raise ValueError(f"the exact nature needs a vanilla or oracle agent, got variant {variant!r}")
        if dim not in (0, 1):
            raise ValueError(f"dim must be 0 (mass) or 1 (length), got {dim!r}")
        start = time.perf_counter()
        self.space = param_space("Pendulum-v1")
        self.dim, self.held, self.horizon = dim, float(held), horizon
        self.n = grid_points(radius)
        self.ball = Ball(1.0 / (self.n - 1))  # one grid step, normalised L-inf
        self.u = np.linspace(0.0, 1.0, self.n)
        self.values_k = self.space.low[dim] + self.u * self.space.width[dim]  # dimension k's grid, physical
        self.grid = state_grid(cfg or PendulumConfig(n_theta=25, n_thdot=25))
        th, thdot = self.grid.coords()
        S = len(th)
        torque = self._table(actor, variant, th, thdot)  # (n, S)
        self.reward = -_gym_cost(th[None, :], thdot[None, :], torque).astype(np.float32)
        rows = np.arange(self.n * S)
        self.moves = []
        for delta in (-1, 0, 1):
            target = np.clip(np.arange(self.n) + delta, 0, self.n - 1)
            mass, length = self._psi(target)
            new_th, new_w = pendulum_step(th[None, :], thdot[None, :], torque, mass[:, None], length[:, None])
            states, weights = self.grid.spread(new_th, new_w)  # (n, S, 4)
            cols = target[:, None, None] * S + states
            m = sp.csr_matrix((weights.ravel(), (np.repeat(rows, 4), cols.ravel())), shape=(self.n * S, self.n * S))
            self.moves.append(m)
        values = np.zeros((horizon + 1, self.n * S), dtype=np.float32)
        nxt = np.zeros(self.n * S)
        for t in range(horizon - 1, -1, -1):
            best = np.minimum(np.minimum(self.moves[0] @ nxt, self.moves[1] @ nxt), self.moves[2] @ nxt)
            nxt = self.reward.ravel() + best
            values[t] = nxt
        self.values = values.reshape(horizon + 1, self.n, S)
        self.solve_seconds = time.perf_counter() - start
        self._t = self._steps = 0

    def _psi(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mass, length) at 1-D grid points ``g``."""
        moving, fixed = self.values_k[g], np.full(len(g), self.held)
        return (moving, fixed) if self.dim == 0 else (fixed, moving)

    def _table(self, actor, variant: str, th: np.ndarray, thdot: np.ndarray) -> np.ndarray:
        """The agent's torque at every (psi grid point, state), clipped as the env clips it."""
        obs = np.stack([np.cos(th), np.sin(th), thdot], axis=1).astype(np.float32)
        if variant == "vanilla":
            return np.repeat(np.clip(actor(obs)[:, 0], -MAX_TORQUE, MAX_TORQUE)[None], self.n, axis=0)
        held_u = (self.held - self.space.low[1 - self.dim]) / self.space.width[1 - self.dim]
        out = np.empty((self.n, len(th)))
        for g in range(self.n):
            u = np.empty((len(th), 2), dtype=np.float32)
            u[:, self.dim], u[:, 1 - self.dim] = self.u[g], held_u
            out[g] = np.clip(actor(np.concatenate([obs, u], axis=1))[:, 0], -MAX_TORQUE, MAX_TORQUE)
        return out

    def index(self, psi: np.ndarray) -> int:
        """The 1-D grid point nearest psi's dimension ``dim``."""
        u = (psi[self.dim] - self.space.low[self.dim]) / self.space.width[self.dim]
        return int(np.clip(np.rint(u * (self.n - 1)), 0, self.n - 1))

    def start(self, psi: np.ndarray) -> np.ndarray:
        """An episode's psi_0 for this nature: dimension ``dim`` on the 1-D grid, the other at ``held``."""
        out = np.array(psi, dtype=float)
        out[self.dim] = self.values_k[self.index(out)]
        out[1 - self.dim] = self.held
        return out

    def reset(self, env: gym.Env, seed: int) -> None:
        ball = env.get_wrapper_attr("ball")
        if ball != self.ball:
            raise ValueError(f"the env's ball {ball!r} is not the restricted exact nature's {self.ball!r}")
        self._t = 0

    def act(self, env: gym.Env, obs: np.ndarray, a: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        th, thdot = env.unwrapped.state
        g = self.index(np.asarray(info["psi"]))
        targets = np.clip(np.array([g - 1, g, g + 1]), 0, self.n - 1)
        mass, length = self._psi(targets)
        u = float(np.clip(np.asarray(a).reshape(-1)[0], -MAX_TORQUE, MAX_TORQUE))
        new_th, new_w = pendulum_step(th, thdot, u, mass, length)
        states, weights = self.grid.spread(new_th, new_w)
        nxt = self.values[min(self._t + 1, self.horizon)]
        score = (nxt[targets[:, None], states] * weights).sum(axis=1)
        self._t += 1
        self._steps += 1
        x = np.zeros(2, dtype=np.float32)
        x[self.dim] = float(targets[int(np.argmin(score))] - g)  # one grid step: the ball's full move, or none
        return x

    def model_value(self, psi0: np.ndarray, th: float, thdot: float) -> float:
        """``V_0`` at an episode's start (bilinear in the state), the model's exact restricted worst case."""
        states, weights = self.grid.spread(np.array(th), np.array(thdot))
        return float((self.values[0, self.index(psi0)][states] * weights).sum())

    def cost(self) -> dict[str, float]:
        return {"sim_steps_per_step": 0.0, "solve_seconds": self.solve_seconds, "grid_points": float(self.n)}
