"""Exact inner problems of the robust backups, vectorised over many kernel rows.

- sa-rectangular L1 ball: ``min { p . v : p in simplex, ||p - p0||_1 <= delta }``, solved exactly by sorting
  (Iyengar 2005; Ho, Petrik & Yu 2021): move ``eps = min(delta / 2, 1 - p0[i*])`` of mass onto ``i* = argmin v``,
  taking it from the successors with the largest ``v`` first. Cost ``O(k log k)`` per row of ``k`` successors.
- sa-rectangular KL ball: ``min { p . v : KL(p || p0) <= delta }`` through its 1-D dual (Nilim & El Ghaoui 2005)
  ``sup_{beta > 0}  -beta log E_{p0}[exp(-v / beta)] - beta delta``: its optimality condition
  ``KL(p_beta || p0) = delta`` for the tilted ``p_beta ∝ p0 exp(-v / beta)`` is monotone in beta and solved by a
  vectorised bisection in ``log beta`` (with the corner ``beta -> 0``, value ``min_{supp p0} v``).
- the ``"s"``-timing matrix game ``max_{x in simplex} min_j (M x)_j``, solved exactly as an LP by HiGHS.

Kernel rows are passed as :class:`PaddedRows`: the successors of each row as fixed-width arrays, padded with
zero-probability copies of a real successor so that gathers stay rectangular.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog


@dataclass(frozen=True)
class PaddedRows:
    """Rows of a stochastic matrix as ``idx[r, j]`` (column) and ``prob[r, j]``, zero-padded to a common width.

    Row ``r`` is the distribution ``sum_j prob[r, j] e_{idx[r, j]}``; padding entries repeat a real successor with
    probability 0, so a gather ``v[idx]`` stays rectangular and changes no sum.

    Attributes
    ----------
    idx : ndarray of int, shape ``(R, k)``
        Successor columns.
    prob : ndarray, shape ``(R, k)``
        Their probabilities (0 on padding).
    n_cols : int
        Number of columns of the matrix (states).
    """

    idx: np.ndarray
    prob: np.ndarray
    n_cols: int

    @classmethod
    def from_csr(cls, matrix: sp.csr_matrix) -> PaddedRows:
        """The rows of a sparse matrix, padded to its widest row.

        Parameters
        ----------
        matrix : sparse matrix, shape ``(R, n)``
            Stochastic rows.

        Returns
        -------
        PaddedRows
            Width ``k = max`` non-zeros per row (at least 1); an empty row pads with column 0.
        """
        m = sp.csr_matrix(matrix)
        counts = np.diff(m.indptr)
        width = max(1, int(counts.max(initial=1)))
        rows = np.repeat(np.arange(m.shape[0]), counts)
        pos = np.arange(m.nnz) - m.indptr[rows]
        first = m.indices[m.indptr[:-1].clip(max=max(m.nnz - 1, 0))] if m.nnz else np.zeros(m.shape[0], int)
        idx = np.repeat(first[:, None], width, axis=1)
        prob = np.zeros((m.shape[0], width))
        idx[rows, pos] = m.indices
        prob[rows, pos] = m.data
        return cls(idx, prob, m.shape[1])

    def to_csr(self) -> sp.csr_matrix:
        """The rows as a CSR matrix (padding kept as explicit zeros).

        Returns
        -------
        scipy.sparse.csr_matrix, shape ``(R, n_cols)``
            The same distributions.
        """
        R, k = self.idx.shape
        return sp.csr_matrix((self.prob.ravel(), self.idx.ravel(), np.arange(0, R * k + 1, k)), (R, self.n_cols))


def l1_worst(rows: PaddedRows, v: np.ndarray, budget: float | np.ndarray) -> tuple[np.ndarray, PaddedRows]:
    """Exact ``min { p . v : p in simplex(S), ||p - p0||_1 <= budget }`` for every row ``p0``.

    The minimiser moves ``eps = min(budget / 2, 1 - p0[i*])`` of mass onto ``i* = argmin v``, taking it from the
    successors with the largest ``v`` first (module docstring).

    Parameters
    ----------
    rows : PaddedRows
        The nominal rows ``p0``.
    v : ndarray, shape ``(n_cols,)``
        The value the rows average.
    budget : float or ndarray, shape ``(R,)``
        The L1 budget (largest L1 distance from ``p0``), one scalar or one per row, finite and ``>= 0``.

    Returns
    -------
    tuple
        ``(values, worst)``: the minima, shape ``(R,)``, and the minimising distributions as
        :class:`PaddedRows` of width ``k + 1`` (the row's successors and ``i*``).
    """
    v = np.asarray(v, dtype=float)
    delta = np.broadcast_to(np.asarray(budget, dtype=float), (rows.idx.shape[0],))
    if np.any(~np.isfinite(delta)) or np.any(delta < 0):
        raise ValueError(f"budget must be finite and >= 0, got {np.asarray(budget)!r}")
    i_star = int(np.argmin(v))
    vv = v[rows.idx]
    on_star = np.where(rows.idx == i_star, rows.prob, 0.0).sum(axis=1)
    eps = np.minimum(delta / 2.0, 1.0 - on_star)
    order = np.argsort(-vv, axis=1, kind="stable")
    p_sorted = np.take_along_axis(rows.prob, order, axis=1)
    before = np.cumsum(p_sorted, axis=1) - p_sorted
    removed_sorted = np.clip(eps[:, None] - before, 0.0, p_sorted)
    removed = np.empty_like(removed_sorted)
    np.put_along_axis(removed, order, removed_sorted, axis=1)
    values = np.einsum("rk,rk->r", rows.prob - removed, vv) + eps * v[i_star]
    worst = PaddedRows(
        np.concatenate([rows.idx, np.full((len(eps), 1), i_star)], axis=1),
        np.concatenate([rows.prob - removed, eps[:, None]], axis=1),
        rows.n_cols,
    )
    return values, worst


def kl_worst(
    rows: PaddedRows, v: np.ndarray, budget: float | np.ndarray, iters: int = 80
) -> tuple[np.ndarray, PaddedRows]:
    """``min { p . v : KL(p || p0) <= budget }`` for every row, through the 1-D dual in ``beta``.

    The dual ``sup_{beta > 0} -beta log E_{p0}[exp(-v / beta)] - beta budget`` is attained where the tilted
    distribution ``p_beta ∝ p0 exp(-v / beta)`` has ``KL(p_beta || p0) = budget``, and the minimum is then
    ``p_beta . v``. ``KL(p_beta || p0)`` decreases from ``-log p0(argmin v)`` (beta -> 0) to 0 (beta -> inf), so
    bisection on ``t = log beta`` over ``[log span - 40, log span + 40 + |log budget| / 2]`` (``span`` = range of
    v on the row's support; ``iters`` halvings) finds it. Solving the optimality condition rather than
    maximising the flat dual keeps ``beta`` accurate to rounding, so value and distribution agree exactly.
    A budget at or above ``-log p0(argmin v)`` gives ``min_{supp p0} v``.

    Parameters
    ----------
    rows : PaddedRows
        The nominal rows ``p0``.
    v : ndarray, shape ``(n_cols,)``
        The value the rows average.
    budget : float or ndarray, shape ``(R,)``
        The KL budget (largest divergence from ``p0``), one scalar or one per row, finite and ``>= 0``.
    iters : int
        Bisection halvings.

    Returns
    -------
    tuple
        ``(values, worst)``: the minima, shape ``(R,)``, and the minimising distributions ``p_beta`` as
        :class:`PaddedRows` on the rows' own successors.
    """
    v = np.asarray(v, dtype=float)
    R = rows.idx.shape[0]
    delta = np.broadcast_to(np.asarray(budget, dtype=float), (R,))
    if np.any(~np.isfinite(delta)) or np.any(delta < 0):
        raise ValueError(f"budget must be finite and >= 0, got {np.asarray(budget)!r}")
    support = rows.prob > 0
    vv = v[rows.idx]
    vmin = np.where(support, vv, np.inf).min(axis=1)
    span = np.where(support, vv, -np.inf).max(axis=1) - vmin
    shifted = np.where(support, vv - vmin[:, None], 0.0)
    logp = np.log(np.where(support, rows.prob, 1.0))
    at_min = support & (shifted <= 1e-12 * np.maximum(span, 1e-300)[:, None])
    kl_max = -np.log(np.where(at_min, rows.prob, 0.0).sum(axis=1))

    def tilt(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        z = np.where(support, logp - shifted / np.exp(t)[:, None], -np.inf)
        z -= z.max(axis=1, keepdims=True)
        logq = z - np.log(np.exp(z).sum(axis=1, keepdims=True))
        q = np.where(support, np.exp(logq), 0.0)
        return q, (q * np.where(q > 0, logq - logp, 0.0)).sum(axis=1)

    scale = np.log(np.maximum(span, 1e-300))
    lo = scale - 40.0
    hi = scale + 40.0 + 0.5 * np.abs(np.log(np.maximum(delta, 1e-300)))
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        _, kl = tilt(mid)
        too_far = kl > delta  # beta too small: move right
        lo = np.where(too_far, mid, lo)
        hi = np.where(too_far, hi, mid)
    worst, _ = tilt(hi)  # the feasible side of the bracket
    corner = (delta >= kl_max) | (span <= 0)
    worst = np.where(corner[:, None], np.where(at_min, rows.prob, 0.0), worst)
    worst = np.where((delta == 0)[:, None], rows.prob, worst)
    worst /= worst.sum(axis=1, keepdims=True)
    values = np.einsum("rk,rk->r", worst, vv)
    return values, PaddedRows(rows.idx, worst, rows.n_cols)


def matrix_game(payoff: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Value and optimal mixed strategies of ``max_{x in simplex(A)} min_{y in simplex(J)} y^T M x``.

    ``payoff[j, a]`` is the agent's payoff when nature plays row j and the agent column a. A pure saddle point
    is returned directly; otherwise the LP ``max t  s.t.  M x >= t 1, sum x = 1, x >= 0`` is solved by HiGHS and
    nature's strategy is read from its duals.

    Parameters
    ----------
    payoff : ndarray, shape ``(J, A)``
        ``M[j, a]``.

    Returns
    -------
    tuple
        ``(value, x, y)``: the game's value, the agent's mixed strategy (shape ``(A,)``) and nature's
        (shape ``(J,)``).

    Raises
    ------
    RuntimeError
        If HiGHS does not solve the LP.
    """
    M = np.asarray(payoff, dtype=float)
    J, A = M.shape
    lower = M.min(axis=0)  # agent's guaranteed payoff for each pure action
    upper = M.max(axis=1)  # nature's worst loss for each pure row
    a, j = int(np.argmax(lower)), int(np.argmin(upper))
    if lower[a] >= upper[j]:
        return float(lower[a]), np.eye(A)[a], np.eye(J)[j]
    c = np.zeros(A + 1)
    c[-1] = -1.0
    A_ub = np.hstack([-M, np.ones((J, 1))])
    A_eq = np.hstack([np.ones((1, A)), np.zeros((1, 1))])
    res = linprog(
        c,
        A_ub=A_ub,
        b_ub=np.zeros(J),
        A_eq=A_eq,
        b_eq=[1.0],
        bounds=[(0, None)] * A + [(None, None)],
        method="highs",
    )
    if res.status != 0:
        raise RuntimeError(f"HiGHS failed on a {J}x{A} matrix game: {res.message}")
    x = np.clip(res.x[:A], 0, None)
    y = np.clip(-res.ineqlin.marginals, 0, None)
    return float(res.x[-1]), x / x.sum(), y / max(y.sum(), 1e-300)
