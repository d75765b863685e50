"""Markov chains: ``(I - gamma P) x = r`` by BiCGSTAB or a sparse LU, and the exact value of a fixed policy.

Every robust solver ends in chains: freezing the decisions ``d`` of a backup leaves the Markov reward process
``(r_d, P_d)``, whose residual ``||(I - gamma P_d) x - r_d||_inf`` is exactly ``||T^d x - x||``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import blas

from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.operators import as_policy
from tcmdp.theory.solvers.stopping import sup_norm


class ChainSolver:
    """Solves ``(I - gamma P) x = r`` for a sequence of chains that change little from one to the next.

    Each solve runs BiCGSTAB (:func:`bicgstab_sup`) from the caller's start, typically the last solution, until the
    sup-norm residual ``||(I - gamma P) x - r||_inf`` is at most ``atol``: a residual of the frozen chain is exactly
    ``||T^d x - x||``, the quantity the robust solvers test, so nothing more exact is needed. A Krylov step costs
    two mat-vecs with the chain's G*S rows, a fraction of a TC backup's G*S*A, where a sparse LU of a large chain
    fills in far beyond its non-zeros (docs/theory.md gives the measurements). A small system, or one where
    BiCGSTAB falls short (it can stall on a non-symmetric matrix), is solved by a sparse LU instead.

    Parameters
    ----------
    gamma : float
        Discount factor.
    n : int
        Unknowns (``P``'s columns may be a psi-tiled multiple of ``n``).
    direct_below : int
        Systems with fewer unknowns are solved by a sparse LU (exact, and cheap at that size).
    max_iter : int
        BiCGSTAB steps per solve; short of ``atol`` after them (or stalled) the LU is used.
    direct_fallback : bool
        Solve by a sparse LU where BiCGSTAB falls short; else return BiCGSTAB's best iterate (or ``x0``), for
        callers that test the answer themselves.
    """

    def __init__(
        self,
        gamma: float,
        n: int,
        direct_below: int = 20_000,
        max_iter: int = 4000,
        direct_fallback: bool = True,
    ) -> None:
        self.gamma, self.n = gamma, n
        self.direct_below, self.max_iter, self.direct_fallback = direct_below, max_iter, direct_fallback
        self.work = {"evaluations": 0, "krylov_iterations": 0, "factorisations": 0}

    def matrix(self, P_d: sp.spmatrix) -> sp.csr_matrix:
        """The chain's matrix ``I - gamma P`` on the ``n`` unknowns.

        Parameters
        ----------
        P_d : sparse matrix, shape ``(n, n)`` or ``(n, G n)``
            Transition rows; a psi-tiled ``P_d`` has its column blocks folded onto the ``n`` unknowns.

        Returns
        -------
        scipy.sparse.csr_matrix, shape ``(n, n)``
            ``I - gamma P``.
        """
        P = sp.csr_matrix(P_d)
        if P.shape[1] != self.n:  # the columns of a tiled value: fold block g of columns onto the same n unknowns
            P = sp.csr_matrix((P.data, P.indices % self.n, P.indptr), shape=(P.shape[0], self.n))
        return sp.identity(self.n, format="csr") - self.gamma * P

    def solve(self, r_d: np.ndarray, P_d: sp.spmatrix, x0: np.ndarray, atol: float) -> np.ndarray:
        """``x`` with ``||(I - gamma P) x - r||_inf <= atol`` (or as exact as a sparse LU gives), from ``x0``.

        Parameters
        ----------
        r_d : ndarray, shape ``(n,)``
            Rewards of the chain.
        P_d : sparse matrix
            Transition rows (as for :meth:`matrix`).
        x0 : ndarray, shape ``(n,)``
            Start of the iteration (the last solution, typically).
        atol : float
            Sup-norm residual at which the iteration stops.

        Returns
        -------
        ndarray, shape ``(n,)``
            ``x``.
        """
        M, r = self.matrix(P_d), np.asarray(r_d, dtype=float)
        self.work["evaluations"] += 1
        if self.n >= self.direct_below:
            x, steps, residual = bicgstab_sup(M, r, np.asarray(x0, dtype=float).ravel(), atol, self.max_iter)
            self.work["krylov_iterations"] += steps
            if residual <= atol or not self.direct_fallback:
                return x
        self.work["factorisations"] += 1
        return spla.spsolve(M.tocsc(), r)


STALL_STEPS = 50  # BiCGSTAB steps without a new lowest residual after which bicgstab_sup restarts
RESTART_GAIN = 0.9  # ... and another cycle follows only one that took the true residual below this share of it


def bicgstab_sup(
    M: sp.csr_matrix, b: np.ndarray, x0: np.ndarray, atol: float, max_iter: int
) -> tuple[np.ndarray, int, float]:
    """BiCGSTAB (van der Vorst 1992) until the sup-norm residual ``||b - M x||_inf <= atol``.

    The textbook recurrences (``rho = <r0, r>``, ``p = r + (rho / rho_old) (alpha / omega) (p - omega v)``,
    ``v = M p``, ``s = r - alpha v``, ``t = M s``, ``omega = <t, s> / <t, t>``, ``x += alpha p + omega s``,
    ``r = s - omega t``), the vectors updated in place by BLAS and the recursive residual's sup norm tested after
    each half step. A cycle ends where that test passes, where the recurrence breaks down, or after
    ``STALL_STEPS`` steps without a new lowest residual (near gamma = 1 a cycle can wander for thousands of steps
    that a restart finishes in a few). The true residual ``b - M x`` is then computed, since the recursive one
    drifts from it by round-off (it can go on falling long after the true one has reached the round-off of the
    values). A cycle that leaves the true residual above ``atol`` is followed by another from it, unless it lowered
    it by less than ``1 - RESTART_GAIN``: the residual has then reached round-off, or BiCGSTAB stalls, and the best
    iterate is returned. scipy's ``bicgstab`` stops on the 2-norm, which a sup-norm target can only bound by
    ``sqrt(n)`` (so it over-solves in rounds), and allocates a temporary per vector operation; this one takes fewer
    and cheaper steps (docs/theory.md gives the measurements).

    Parameters
    ----------
    M : scipy.sparse.csr_matrix, shape ``(n, n)``
        The system's matrix.
    b : ndarray, shape ``(n,)``
        The right-hand side.
    x0 : ndarray, shape ``(n,)``
        The start (not modified).
    atol : float
        Sup-norm residual at which to stop.
    max_iter : int
        Most steps (each two mat-vecs).

    Returns
    -------
    tuple
        ``(x, steps, residual)``: the iterate with the smallest true residual found, the steps taken, and that
        residual ``||b - M x||_inf`` (above ``atol`` when BiCGSTAB fell short).
    """
    x = np.array(x0, dtype=float)
    r = b - M @ x
    residual, best, steps = sup_norm(r), x.copy(), 0
    while residual > atol and steps < max_iter:
        r0, p, v = r.copy(), np.zeros_like(r), np.zeros_like(r)
        rho = alpha = omega = 1.0
        low, since_low = np.inf, 0
        while steps < max_iter and since_low < STALL_STEPS:
            steps += 1
            rho_new = float(blas.ddot(r0, r))
            if rho_new == 0.0 or omega == 0.0:
                break
            p = blas.daxpy(v, p, a=-omega)
            p = blas.dscal((rho_new / rho) * (alpha / omega), p)
            p = blas.daxpy(r, p)
            v = M @ p
            r0v = float(blas.ddot(r0, v))
            if r0v == 0.0:
                break
            alpha = rho_new / r0v
            r = blas.daxpy(v, r, a=-alpha)  # r is now s
            x = blas.daxpy(p, x, a=alpha)
            if abs(r[blas.idamax(r)]) <= atol:
                break
            t = M @ r
            tt = float(blas.ddot(t, t))
            omega = float(blas.ddot(t, r)) / tt if tt > 0.0 else 0.0
            x = blas.daxpy(r, x, a=omega)
            r = blas.daxpy(t, r, a=-omega)
            now = abs(r[blas.idamax(r)])
            if now <= atol:
                break
            low, since_low = (now, 0) if now < low else (low, since_low + 1)
            rho = rho_new
        if not np.all(np.isfinite(x)):
            break
        r = b - M @ x  # the true residual
        now = sup_norm(r)
        if not now < RESTART_GAIN * residual:
            if now < residual:
                best, residual = x, now
            break
        best, residual = x.copy(), now
    return best, steps, residual


def evaluate_chain(r_d: np.ndarray, P_d: sp.spmatrix, gamma: float, n: int | None = None) -> np.ndarray:
    """Exact value of a Markov reward process: ``v = (I - gamma P)^{-1} r`` by a sparse direct solve.

    Parameters
    ----------
    r_d : ndarray, shape ``(n,)``
        Rewards of the chain.
    P_d : sparse matrix, shape ``(n, n)`` or ``(n, m)``
        Transition rows; when ``m != n``, ``P_d`` reads ``lift(v)`` (a psi-tiled value: ``m = G n``).
    gamma : float
        Discount factor.
    n : int, optional
        Unknowns, for a ``P_d`` that reads a psi-tiled value (``np.tile(x, G)``): its columns are folded onto them.

    Returns
    -------
    ndarray, shape ``(n,)``
        The chain's value.
    """
    M = ChainSolver(gamma, P_d.shape[0] if n is None else n).matrix(P_d)
    return spla.spsolve(M.tocsc(), np.asarray(r_d, dtype=float))


def policy_value(mdp: ParametricMDP, policy: np.ndarray) -> np.ndarray:
    """Exact policy evaluation: ``v^pi_g = (I - gamma P_g^pi)^{-1} r_g^pi`` at every grid psi (psi fixed all episode).

    The system is block-diagonal in g, so one sparse LU solves all psi at once.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    policy : ndarray
        A vanilla ``pi(s)`` or a psi-dependent ``pi(g, s)`` (see :func:`tcmdp.theory.operators.as_policy`).

    Returns
    -------
    ndarray, shape ``(G, S)``
        ``v^pi_g(s)``.
    """
    pi = as_policy(policy, mdp.G, mdp.S, mdp.A)
    G, S, A = mdp.G, mdp.S, mdp.A
    g, s, a = np.unravel_index(np.arange(G * S * A), (G, S, A))
    D = sp.csr_matrix((np.ascontiguousarray(pi).ravel(), (g * S + s, mdp.row_index(g, s, a))), shape=(G * S, G * S * A))
    r_pi = D @ mdp.reward_rows
    return evaluate_chain(r_pi, D @ mdp.csr, mdp.gamma).reshape(G, S)
