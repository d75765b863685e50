"""Worst-case values of the paper's three agents against the optimal time-constrained adversary.

- **Oracle** ``pi(a | s, psi)``: its worst case is the fixed point of ``T^pi_B`` (the adversary's MDP on
  ``(s, g)``, :class:`tcmdp.theory.formulations.TC` with a policy); its optimum is ``T*_B``'s fixed point (Theorem 1).
- **Vanilla** ``pi(a | s)``: the agent ignores psi, but nature's problem against it is still an MDP on
  ``(s, g)``, so its worst case is exact: the oracle evaluation of ``pi`` broadcast over psi.
- **Stacked** ``pi(a | s, s_prev, a_prev)`` (with ``s_prev = s_0`` and ``a_prev = first_action`` at t = 0, as in
  docs/design.md#observations):
  nature's MDP lives on ``(g, s, s_prev, a_prev)``; its backup is

      V[g, s, s_p, a_p] = sum_a pi(a | s, s_p, a_p) min_{g' in N(g)} W[g', s, a],
      W[g', s, a] = r[g', s, a] + gamma sum_s' P_g'(s' | s, a) V[g', s', s, a]

  (``"sa"`` timing), which needs one sparse mat-vec and one min-filter per sweep. Memory is ``G S^2 A``
  numbers, so keep the model small (a 11x11-state pendulum with 5 torques and 5x5 psi is fine).

The search for the best vanilla / stacked policies is in :mod:`tcmdp.theory.policy_search`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from tcmdp import Ball
from tcmdp.theory.formulations import TC, Formulation
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.neighbourhood import PsiNeighbourhood
from tcmdp.theory.operators import TIMINGS, as_policy
from tcmdp.theory.solvers import SolveResult, solve, value_iteration


def start_value(mdp: ParametricMDP, v: np.ndarray, start_psi: str | np.ndarray = "worst") -> float:
    """The value at the start distribution: ``J = agg_g sum_s mu(s) v[g, s]``.

    ``start_psi="worst"``: nature also picks the initial psi (min over g); ``"mean"``: psi_0 uniform on the grid
    (a uniform reset); or a weight vector over the G grid points. A psi-independent ``v`` (shape ``(S,)``) is
    simply ``mu . v``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model (its start distribution ``mu``).
    v : ndarray, shape ``(S,)`` or ``(G, S)``
        A value.
    start_psi : str or ndarray
        ``"worst"``, ``"mean"`` or weights over the grid.

    Returns
    -------
    float
        ``J``.
    """
    v = np.asarray(v)
    if v.shape not in ((mdp.S,), (mdp.G, mdp.S)):
        raise ValueError(f"v must have shape ({mdp.S},) or ({mdp.G}, {mdp.S}), got {v.shape}")
    if v.ndim == 1:
        return float(mdp.start @ v)
    per_g = v @ mdp.start
    if isinstance(start_psi, str):
        if start_psi == "worst":
            return float(per_g.min())
        if start_psi == "mean":
            return float(per_g.mean())
        raise ValueError(f"start_psi must be 'worst', 'mean' or a weight vector, got {start_psi!r}")
    w = np.asarray(start_psi, dtype=float)
    if w.shape != (mdp.G,) or np.any(w < 0) or abs(w.sum() - 1) > 1e-9:
        raise ValueError(f"start_psi weights must be a distribution over the {mdp.G} grid points, got {w!r}")
    return float(per_g @ w)


def worst_case_oracle(
    mdp: ParametricMDP, ball: Ball, policy: np.ndarray, timing: str = "sa", tol: float = 1e-6, method: str = "auto"
) -> SolveResult:
    """Worst-case value ``v^pi_B[g, s]`` of an oracle policy ``pi(a | g, s)``: the fixed point of ``T^pi_B``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    ball : Ball
        Nature's one-step reach ``B(0, L)``.
    policy : ndarray
        Probabilities ``(G, S, A)`` or actions ``(G, S)`` (see :func:`tcmdp.theory.operators.as_policy`).
    timing : str
        ``"sa"`` (nature sees the action) or ``"s"``.
    tol : float
        Guaranteed sup-norm error.
    method : str
        Solver (:func:`tcmdp.theory.solvers.solve`).

    Returns
    -------
    SolveResult
        ``v[g, s]`` (g is the previous psi) and nature's decisions.
    """
    return solve(TC(mdp, ball, timing, policy=policy), tol=tol, method=method)


def worst_case_vanilla(
    mdp: ParametricMDP, ball: Ball, policy: np.ndarray, timing: str = "sa", tol: float = 1e-6, method: str = "auto"
) -> SolveResult:
    """Worst-case value ``v[g, s]`` of a vanilla policy ``pi(a | s)``; g is psi_{-1}.

    Parameters
    ----------
    mdp, ball, timing, tol, method :
        As for :func:`worst_case_oracle`.
    policy : ndarray
        Probabilities ``(S, A)`` or actions ``(S,)``.

    Returns
    -------
    SolveResult
        The oracle evaluation of ``pi`` broadcast over psi.
    """
    pi = np.asarray(policy)
    if pi.shape not in ((mdp.S,), (mdp.S, mdp.A)):
        raise ValueError(f"a vanilla policy must have shape ({mdp.S},) or ({mdp.S}, {mdp.A}), got {pi.shape}")
    return worst_case_oracle(mdp, ball, pi, timing, tol, method)


def as_stacked_policy(policy: np.ndarray, S: int, A: int) -> np.ndarray:
    """Normalise a stacked policy to probabilities ``pi[s, s_prev, a_prev, a]``.

    Parameters
    ----------
    policy : ndarray
        Actions ``(S, S, A)`` (integers) or probabilities ``(S, S, A, A)``.
    S, A : int
        States and actions of the model.

    Returns
    -------
    ndarray, shape ``(S, S, A, A)``
        ``pi(a | s, s_prev, a_prev)``.

    Raises
    ------
    ValueError
        On a shape mismatch, an action outside ``[0, A)`` or a row that is not a distribution.
    """
    pi = np.asarray(policy)
    if pi.shape == (S, S, A) and np.issubdtype(pi.dtype, np.integer):
        if np.any((pi < 0) | (pi >= A)):
            raise ValueError(f"stacked policy actions must lie in [0, {A}), got {pi.min()}..{pi.max()}")
        return np.eye(A)[pi]
    if pi.shape != (S, S, A, A):
        raise ValueError(f"a stacked policy must have shape ({S}, {S}, {A}) or ({S}, {S}, {A}, {A}), got {pi.shape}")
    return as_policy(pi.reshape(S * S, A, A), S * S, A, A).reshape(S, S, A, A)


class StackedWorstCase(Formulation):
    """Nature's MDP against a stacked policy, on ``V[g, s, s_prev, a_prev]`` (module docstring for the backup).

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    ball : Ball
        Nature's one-step reach ``B(0, L)``.
    policy : ndarray
        The stacked policy (:func:`as_stacked_policy`).
    timing : str
        ``"sa"`` (nature sees the action) or ``"s"``.
    """

    name = "stacked worst case"

    def __init__(self, mdp: ParametricMDP, ball: Ball, policy: np.ndarray, timing: str = "sa") -> None:
        if timing not in TIMINGS:
            raise ValueError(f"timing must be one of {list(TIMINGS)}, got {timing!r}")
        self.mdp, self.gamma, self.timing = mdp, mdp.gamma, timing
        G, S, A = mdp.G, mdp.S, mdp.A
        self.shape = (G, S, S, A)
        self.nbhd = PsiNeighbourhood(mdp, ball)
        self.policy = as_stacked_policy(policy, S, A)
        K = mdp.csr
        rows = np.repeat(np.arange(K.shape[0]), np.diff(K.indptr))
        a_of, s_of = np.divmod(rows % (A * S), S)
        # Row (g', s, a) reads V[g', s', s, a]: the CSR with the same rows and remapped columns.
        self.next_value = sp.csr_matrix(
            (K.data, K.indices.astype(np.int64) * (S * A) + s_of * A + a_of, K.indptr),
            shape=(K.shape[0], G * S * S * A),
        )

    def q_values(self, v: np.ndarray) -> np.ndarray:
        """``W[g', s, a] = r[g', s, a] + gamma sum_s' P_g'(s'|s, a) V[g', s', s, a]``.

        Parameters
        ----------
        v : ndarray, shape ``(G, S, S, A)``
            ``V[g, s, s_prev, a_prev]``.

        Returns
        -------
        ndarray, shape ``(G, S, A)``
            ``W``.
        """
        m = self.mdp
        u = (self.next_value @ (self.gamma * v.ravel())).reshape(m.G, m.A, m.S).transpose(0, 2, 1)
        return u + m.reward

    def backup(self, v, decisions=False):
        w = self.q_values(v)
        if self.timing == "sa":
            e = self.nbhd.erode(w)
            return np.einsum("spqa,gsa->gspq", self.policy, e), e
        best = None
        for idx in self.nbhd.shifted:
            cand = np.einsum("spqa,gsa->gspq", self.policy, w[idx])
            best = cand if best is None else np.minimum(best, cand)
        return best, None


@dataclass
class StackedValue:
    """Worst-case value of a stacked policy.

    Attributes
    ----------
    v : ndarray, shape ``(G, S, S, A)``
        ``v[g, s, s_prev, a_prev]``, g the previous psi.
    start : ndarray, shape ``(G, S)``
        The value at ``t = 0``: ``start[g, s] = v[g, s, s, a0]`` (``s_prev = s_0``, ``a_prev = first_action``).
    result : SolveResult
        The value iteration's answer.
    """

    v: np.ndarray
    start: np.ndarray
    result: SolveResult


def worst_case_stacked(
    mdp: ParametricMDP, ball: Ball, policy: np.ndarray, timing: str = "sa", tol: float = 1e-6, first_action: int = 0
) -> StackedValue:
    """Worst-case value of a stacked policy ``pi(a | s, s_prev, a_prev)`` (value iteration, guaranteed ``tol``).

    Parameters
    ----------
    mdp, ball, timing, tol :
        As for :func:`worst_case_oracle`.
    policy : ndarray
        Probabilities ``(S, S, A, A)`` or actions ``(S, S, A)``.
    first_action : int
        ``a_prev`` at t = 0.

    Returns
    -------
    StackedValue
        ``v[g, s, s_prev, a_prev]`` and its start slice ``v[g, s, s, first_action]``.
    """
    problem = StackedWorstCase(mdp, ball, policy, timing)
    res = value_iteration(problem, tol=tol)
    s = np.arange(mdp.S)
    return StackedValue(res.v, res.v[:, s, s, first_action], res)
