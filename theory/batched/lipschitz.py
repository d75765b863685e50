"""Theorem 2's robust check (:func:`tcmdp.theory.robust_theorem2_check`) on every model of a batch, in jax.

For a vanilla policy ``pi`` and nature's one-step reach ``B(0, L)``, on each model: ``J(pi, M_g) = mu . v^pi_g``
at every grid point (one linear solve per psi), the robust objective ``J^R(pi, t0 + t)[g0] = min_{g in N^t(g0)}
J(pi, M_g)`` by ``t`` min-filters over the neighbour table, its drift ``max_{g0, t1} |J^R[t1] - J^R[t1 + t]|``
per gap ``t``, and the bound ``L' t`` with ``L' = gamma / (1 - gamma)^2 L_P(L) + L_r(L) / (1 - gamma)``
(Theorem 2 of "Time-Constrained Robust MDPs", arXiv:2406.08395; appendix Eqs. (28) and (33) for the chaining),
``L_P(L)``, ``L_r(L)`` the exact constants of :func:`tcmdp.theory.lipschitz_constants`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from tcmdp import Ball
from tcmdp.theory.batched.ensembles import ModelBatch
from tcmdp.theory.batched.operators import neighbour_table
from tcmdp.theory.lipschitz import bound_ratio


@dataclass(frozen=True)
class BatchTheorem2:
    """Theorem 2's robust check on every model (:class:`tcmdp.theory.lipschitz.RobustTheorem2Check` per row).

    Attributes
    ----------
    J_R : ndarray, shape ``(B, T + 1, G)``
        ``J^R(pi, t0 + t)`` from each start grid point.
    drift : ndarray, shape ``(B, T)``
        ``max_{g0, t1} |J_R[t1, g0] - J_R[t1 + t, g0]|`` per gap ``t = 1 .. T``.
    L_P, L_r, L_prime : ndarray, shape ``(B,)``
        The model's exact constants and Theorem 2's ``L'``.
    tol : ndarray, shape ``(B,)``
        Round-off allowance of :attr:`holds` (``1e-9`` of the values' size, as the single-model check).
    """

    J_R: np.ndarray
    drift: np.ndarray
    L_P: np.ndarray
    L_r: np.ndarray
    L_prime: np.ndarray
    tol: np.ndarray

    @property
    def bound(self) -> np.ndarray:
        """``L' t`` per model and gap, shape ``(B, T)``."""
        return self.L_prime[:, None] * np.arange(1, self.drift.shape[1] + 1)[None]

    @property
    def holds(self) -> np.ndarray:
        """Per model, whether ``drift <= L' t`` at every gap (within :attr:`tol`)."""
        return np.all(self.drift <= self.bound + self.tol[:, None], axis=1)

    @property
    def ratio(self) -> np.ndarray:
        """``drift / (L' t)`` (0 where the bound is 0), shape ``(B, T)``."""
        return bound_ratio(self.drift, self.bound)

    @property
    def tightness(self) -> np.ndarray:
        """Per model, the largest ``drift / (L' t)`` over the gaps (1: the bound is attained)."""
        return self.ratio.max(axis=1)

    @property
    def tightest_gap(self) -> np.ndarray:
        """Per model, the first gap ``t`` attaining :attr:`tightness`."""
        return np.argmax(self.ratio, axis=1) + 1


def lipschitz_constants_batch(batch: ModelBatch, ball: Ball) -> tuple[np.ndarray, np.ndarray]:
    """``(L_P(L), L_r(L))`` of every model, exactly as :func:`tcmdp.theory.lipschitz_constants`.

    ``L_P(L) = max_{g, g' in N_L(g)} max_{s,a} ||P_g(.|s,a) - P_g'(.|s,a)||_1``, ``L_r(L)`` likewise for rewards.

    Parameters
    ----------
    batch : ModelBatch
        The models.
    ball : Ball
        Nature's one-step reach.

    Returns
    -------
    tuple of ndarray
        ``L_P`` and ``L_r``, shape ``(B,)`` each.
    """
    table = neighbour_table(batch, ball)
    with jax.enable_x64(True):
        L_P, L_r = _constants(jnp.asarray(batch.kernel), jnp.asarray(batch.reward), jnp.asarray(table))
        return np.asarray(L_P), np.asarray(L_r)


@jax.jit
@partial(jax.vmap, in_axes=(0, 0, None))
def _constants(P, r, table):
    def one(idx):
        dP = jnp.max(jnp.sum(jnp.abs(P[idx] - P), axis=-1))
        return dP, jnp.max(jnp.abs(r[idx] - r))

    dP, dr = jax.lax.map(one, table)
    return jnp.max(dP), jnp.max(dr)


def robust_theorem2_batch(batch: ModelBatch, ball: Ball, policy: np.ndarray, horizon: int) -> BatchTheorem2:
    """Theorem 2 for the robust objective on every model (module docstring).

    Parameters
    ----------
    batch : ModelBatch
        The models; rewards must lie in [0, 1] (Theorem 2's assumption).
    ball : Ball
        Nature's one-step reach ``B(0, L)``.
    policy : ndarray
        One vanilla policy per model: actions ``(B, S)`` or probabilities ``(B, S, A)``.
    horizon : int
        The largest gap ``T >= 1``.

    Returns
    -------
    BatchTheorem2
        ``J^R``, the drift per gap, the constants and ``L'``.
    """
    B, G, S, A = batch.shape
    if np.any((batch.reward < 0) | (batch.reward > 1)):
        b = int(np.flatnonzero(((batch.reward < 0) | (batch.reward > 1)).any(axis=(1, 2, 3)))[0])
        raise ValueError(f"Theorem 2 needs rewards in [0, 1]: model {b} has rewards outside")
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
    pi = np.asarray(policy)
    if pi.shape == (B, S) and np.issubdtype(pi.dtype, np.integer):
        if np.any((pi < 0) | (pi >= A)):
            raise ValueError(f"policy actions must lie in [0, {A}), got {pi.min()}..{pi.max()}")
        pi = np.eye(A)[pi]
    if pi.shape != (B, S, A) or np.any(np.abs(pi.sum(axis=2) - 1) > 1e-9) or np.any(pi < 0):
        raise ValueError(f"policy must be actions ({B}, {S}) or probabilities ({B}, {S}, {A}), got {pi.shape}")
    L_P, L_r = lipschitz_constants_batch(batch, ball)
    g = batch.gamma
    L_prime = g / (1 - g) ** 2 * L_P + L_r / (1 - g)
    table = neighbour_table(batch, ball)
    with jax.enable_x64(True):
        args = (batch.kernel, batch.reward, g, batch.start, pi)
        J_R, drift = _robust(*(jnp.asarray(x, dtype=jnp.float64) for x in args), jnp.asarray(table), int(horizon))
        J_R, drift = np.asarray(J_R), np.asarray(drift)
    tol = 1e-9 * np.maximum(1.0, np.abs(J_R[:, 0]).max(axis=1))
    return BatchTheorem2(J_R, drift, L_P, L_r, L_prime, tol)


@partial(jax.jit, static_argnums=6)
@partial(jax.vmap, in_axes=(0, 0, 0, 0, 0, None, None))
def _robust(P, r, gamma, mu, pi, table, horizon):
    P_pi = jnp.einsum("sa,gsat->gst", pi, P)
    r_pi = jnp.einsum("sa,gsa->gs", pi, r)
    eye = jnp.eye(P.shape[1])
    v = jnp.linalg.solve(eye[None] - gamma * P_pi, r_pi[..., None])[..., 0]
    J_R = [v @ mu]
    for _ in range(horizon):
        J_R.append(jnp.min(J_R[-1][table], axis=0))
    J_R = jnp.stack(J_R)
    drift = jnp.stack([jnp.max(jnp.abs(J_R[:-t] - J_R[t:])) for t in range(1, horizon + 1)])
    return J_R, drift
