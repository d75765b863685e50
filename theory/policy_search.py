"""The best vanilla and stacked policies against the optimal time-constrained adversary (``"sa"`` timing).

The paper gives no convergence guarantee for these (no stationary optimal policy need exist for a partially
observed game), so we use brute force over deterministic policies when their number is at most ``max_policies``,
and beyond that a documented heuristic without guarantee: occupancy-weighted improvement (evaluate pi exactly
against its worst adversary, weight each ``(g, s)`` by the discounted occupancy of that adversary's chain from the
start, pick ``argmax_a sum_g d(g, s) E[g, s, a]``, keep the best policy seen, stop when the policy repeats).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from tcmdp import Ball
from tcmdp.theory.formulations import TC, PerPsi, PsiRect
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.neighbourhood import PsiNeighbourhood
from tcmdp.theory.solvers import SolveResult, solve
from tcmdp.theory.worst_case import StackedValue, StackedWorstCase, start_value, worst_case_stacked


@dataclass
class PolicySearch:
    """The best policy a search found, its worst-case objective, and how it was found.

    Attributes
    ----------
    policy : ndarray of int
        Deterministic actions: ``(S,)`` (vanilla) or ``(S, S, A)`` (stacked).
    value : float
        Its worst-case objective ``J = start_value(mdp, v^pi_B, start_psi)`` against the optimal TC adversary.
    method : str
        ``"brute force"`` or ``"heuristic"``.
    evaluated : int
        Number of policies evaluated exactly.
    """

    policy: np.ndarray
    value: float
    method: str
    evaluated: int


def best_vanilla_policy(
    mdp: ParametricMDP,
    ball: Ball,
    start_psi: str | np.ndarray = "worst",
    max_policies: int = 4096,
    iters: int = 30,
    tol: float = 1e-8,
) -> PolicySearch:
    """Best deterministic vanilla policy ``pi(s)`` against the optimal TC adversary (``"sa"`` timing).

    Maximises ``J(pi) = agg_g sum_s mu(s) v^pi_B[g, s]`` over ``pi``: brute force when ``A^S <= max_policies``,
    else occupancy-weighted improvement from the psi-rectangular robust policy (module docstring; no convergence
    guarantee).

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    ball : Ball
        Nature's one-step reach ``B(0, L)``.
    start_psi : str or ndarray
        How the initial psi is aggregated (:func:`tcmdp.theory.worst_case.start_value`).
    max_policies : int
        Largest number of policies searched by brute force.
    iters : int
        Improvement steps of the heuristic.
    tol : float
        Guaranteed sup-norm error of each evaluation.

    Returns
    -------
    PolicySearch
        The best policy found, ``(S,)`` actions, and its objective.
    """
    S, A = mdp.S, mdp.A
    nbhd = PsiNeighbourhood(mdp, ball)

    def evaluate(pi: np.ndarray) -> tuple[float, SolveResult]:
        res = solve(TC(mdp, nbhd, "sa", policy=pi), tol=tol)
        return start_value(mdp, res.v, start_psi), res

    if A**S <= max_policies:
        return _brute_force((S,), A, evaluate)
    pi = solve(PsiRect(mdp), tol=tol).decision[0]
    best_val, res = evaluate(pi)
    best_pi, seen, evaluated = pi, {pi.tobytes()}, 1
    for _ in range(iters):
        problem = TC(mdp, nbhd, "sa", policy=pi)
        w = mdp.q_values(res.v)
        e = nbhd.erode(w)
        d = _occupancy(problem, res.decision, mdp, res.v, start_psi)
        score = np.einsum("gs,gsa->sa", d, e)
        keep = score[np.arange(S), pi] >= score.max(axis=1) - 1e-12
        pi = np.where(keep, pi, score.argmax(axis=1))
        if pi.tobytes() in seen:
            break
        seen.add(pi.tobytes())
        val, res = evaluate(pi)
        evaluated += 1
        if val > best_val:
            best_val, best_pi = val, pi
    return PolicySearch(best_pi, best_val, "heuristic", evaluated)


def _brute_force(shape: tuple[int, ...], A: int, evaluate) -> PolicySearch:
    """Evaluate every deterministic policy of the given shape; keep the best (first on ties)."""
    best_val, best_pi, count = -np.inf, None, 0
    for actions in itertools.product(range(A), repeat=int(np.prod(shape))):
        pi = np.array(actions).reshape(shape)
        val, _ = evaluate(pi)
        count += 1
        if val > best_val:
            best_val, best_pi = val, pi
    return PolicySearch(best_pi, best_val, "brute force", count)


def _occupancy(problem: TC, decision: np.ndarray, mdp: ParametricMDP, v: np.ndarray, start_psi) -> np.ndarray:
    """Discounted occupancy ``d[g, s] = (1 - gamma) sum_t gamma^t Pr(g_t = g, s_t = s)`` of the frozen chain."""
    _, P_d = problem.linearise(decision)
    d0 = np.zeros((mdp.G, mdp.S))
    if isinstance(start_psi, str) and start_psi == "worst":
        d0[int(np.argmin(v @ mdp.start))] = mdp.start
    elif isinstance(start_psi, str):
        d0[:] = mdp.start / mdp.G
    else:
        d0 = np.outer(start_psi, mdp.start)
    return _discounted_sum(P_d.T.tocsr(), d0.ravel(), mdp.gamma).reshape(mdp.G, mdp.S)


def _discounted_sum(step: sp.csr_matrix, x0: np.ndarray, gamma: float, atol: float = 1e-10) -> np.ndarray:
    """``(1 - gamma) sum_t gamma^t step^t x0`` for a probability vector ``x0`` (until the tail is below atol)."""
    total, x, weight = np.zeros_like(x0), x0.copy(), 1.0 - gamma
    while weight > atol:
        total += weight * x
        x = step @ x
        weight *= gamma
    return total


def best_stacked_policy(
    mdp: ParametricMDP,
    ball: Ball,
    start_psi: str | np.ndarray = "worst",
    max_policies: int = 4096,
    iters: int = 30,
    tol: float = 1e-8,
    first_action: int = 0,
) -> PolicySearch:
    """Best deterministic stacked policy ``pi(s, s_prev, a_prev)`` against the optimal TC adversary ("sa").

    Brute force when ``A^(S*S*A) <= max_policies``; else occupancy-weighted improvement (module docstring)
    on the observation ``(s, s_prev, a_prev)``, started from the best vanilla policy found by
    :func:`best_vanilla_policy` (so the result is never worse than it). No convergence guarantee.

    Parameters
    ----------
    mdp, ball, start_psi, max_policies, iters, tol :
        As for :func:`best_vanilla_policy`.
    first_action : int
        ``a_prev`` at t = 0.

    Returns
    -------
    PolicySearch
        The best policy found, ``(S, S, A)`` actions, and its objective.
    """
    S, A, G = mdp.S, mdp.A, mdp.G

    def evaluate(pi: np.ndarray) -> tuple[float, StackedValue]:
        val = worst_case_stacked(mdp, ball, pi, "sa", tol, first_action)
        return start_value(mdp, val.start, start_psi), val

    n_obs = S * S * A
    if A**n_obs <= max_policies:
        return _brute_force((S, S, A), A, evaluate)
    vanilla = best_vanilla_policy(mdp, ball, start_psi, max_policies, iters, tol)
    pi = np.broadcast_to(vanilla.policy[:, None, None], (S, S, A)).copy()
    best_val, val = evaluate(pi)
    best_pi, seen, evaluated = pi, {pi.tobytes()}, vanilla.evaluated + 1
    for _ in range(iters):
        problem = StackedWorstCase(mdp, ball, pi)
        w = problem.q_values(val.v)
        e = problem.nbhd.erode(w)
        nature = problem.nbhd.argmin(w, e)  # g'[g, s, a]
        d0 = np.zeros((G, S, S, A))
        g0 = int(np.argmin(val.start @ mdp.start)) if start_psi == "worst" else None
        s = np.arange(S)
        if g0 is not None:
            d0[g0, s, s, first_action] = mdp.start
        else:
            weights = np.full(G, 1.0 / G) if isinstance(start_psi, str) else np.asarray(start_psi)
            d0[:, s, s, first_action] = np.outer(weights, mdp.start)
        d = _stacked_occupancy(problem, nature, d0)
        score = np.einsum("gspq,gsa->spqa", d, e)
        current = np.take_along_axis(score, pi[..., None], axis=3)[..., 0]
        pi = np.where(current >= score.max(axis=3) - 1e-12, pi, score.argmax(axis=3))
        if pi.tobytes() in seen:
            break
        seen.add(pi.tobytes())
        new_val, val = evaluate(pi)
        evaluated += 1
        if new_val > best_val:
            best_val, best_pi = new_val, pi
    if vanilla.value > best_val:  # cannot happen in exact arithmetic (the start policy is the vanilla one)
        best_pi, best_val = np.broadcast_to(vanilla.policy[:, None, None], (S, S, A)).copy(), vanilla.value
    return PolicySearch(best_pi, best_val, "heuristic", evaluated)


def _stacked_occupancy(problem: StackedWorstCase, nature: np.ndarray, d0: np.ndarray) -> np.ndarray:
    """Discounted occupancy on ``(g, s, s_prev, a_prev)`` of the chain (pi, nature's choice ``g'[g, s, a]``)."""
    m = problem.mdp
    G, S, A = m.G, m.S, m.A
    total, d, weight = np.zeros_like(d0), d0.copy(), 1.0 - m.gamma
    step_t = problem.next_value.T.tocsr()
    s_idx = np.broadcast_to(np.arange(S)[None, :, None], (G, S, A))
    a_idx = np.broadcast_to(np.arange(A)[None, None, :], (G, S, A))
    rows = m.row_index(nature, s_idx, a_idx).ravel()  # nature moves mass at (g, s, a) to kernel row (g', s, a)
    while weight > 1e-10:
        total += weight * d
        mass = np.einsum("gspq,spqa->gsa", d, problem.policy)
        moved = np.bincount(rows, weights=mass.ravel(), minlength=G * S * A)
        d = (step_t @ moved).reshape(G, S, S, A)
        weight *= m.gamma
    return total


def information_rows(
    mdp: ParametricMDP, radii: list[float], start_psi: str = "mean", tol: float = 1e-8, max_policies: int = 4096
) -> list[dict[str, Any]]:
    """The best oracle, stacked and vanilla policies' exact worst case against the optimal TC adversary, per L.

    Exact worst-case values under the optimal TC adversary of the best oracle (Theorem 1's fixed point), the best
    stacked (:func:`best_stacked_policy`) and the best vanilla (:func:`best_vanilla_policy`) deterministic
    policies (brute force when small, else the heuristic of this module, without guarantee), with the psi-rect
    and static optima for reference. Values are start values ``J = agg_g sum_s mu(s) v[g, s]``
    (:func:`tcmdp.theory.worst_case.start_value`); the psi-rect value does not depend on psi_0.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    radii : list of float
        Nature's one-step reaches ``L`` (one ``Ball(L)`` each).
    start_psi : str
        How psi_0 is drawn: ``"mean"`` (uniform on the grid, deep's reset) or ``"worst"`` (nature's choice).
    tol : float
        Guaranteed sup-norm error of each solve and evaluation.
    max_policies : int
        Largest number of policies the searches try by brute force.

    Returns
    -------
    list of dict
        One row per radius: ``"L"``, ``"oracle"``, ``"stacked"``, ``"vanilla"``, ``"psi-rect"``, ``"static"``,
        ``"oracle - vanilla"`` (the oracle's advantage) and ``"stacked search"``, ``"vanilla search"`` (how
        each was found: ``"brute force"`` or ``"heuristic"``).
    """
    psi_rect = start_value(mdp, solve(PsiRect(mdp), tol=tol).v)
    static = start_value(mdp, solve(PerPsi(mdp), tol=tol).v, start_psi)
    rows = []
    for L in radii:
        ball = Ball(L)
        oracle = start_value(mdp, solve(TC(mdp, ball), tol=tol).v, start_psi)
        stacked = best_stacked_policy(mdp, ball, start_psi, max_policies=max_policies, tol=tol)
        vanilla = best_vanilla_policy(mdp, ball, start_psi, max_policies=max_policies, tol=tol)
        rows.append(
            {
                "L": L,
                "oracle": oracle,
                "stacked": stacked.value,
                "vanilla": vanilla.value,
                "psi-rect": psi_rect,
                "static": static,
                "oracle - vanilla": oracle - vanilla.value,
                "stacked search": stacked.method,
                "vanilla search": vanilla.method,
            }
        )
    return rows
