"""Solvers for the robust formulations: value iteration, a faster safeguarded scheme, exact evaluation.

All robust operators here are monotone gamma-contractions in the sup norm (Theorem 1 for TC), which gives the
two facts every stopping rule below relies on, for any ``v`` and ``v* = T v*``:

    ||v - v*|| <= ||T v - v|| / (1 - gamma)        and        ||T v - v*|| <= gamma ||T v - v|| / (1 - gamma).

So returning ``T v`` once ``gamma / (1 - gamma) * ||T v - v|| <= tol`` guarantees ``||T v - v*||_inf <= tol``;
this is the rule ``||v_{k+1} - v_k|| <= tol (1 - gamma) / gamma`` of value iteration.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import blas
from tcmdp.theory.formulations import Formulation
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.operators import Greedy, as_policy
from tcmdp.theory.refine import coarser, coarser_config, upsample_value
from tqdm.auto import tqdm


@dataclass
class MPIConfig:
    """Hyper-parameters of :func:`safeguarded_mpi`.

    Parameters
    ----------
    max_inner : int
        Most frozen-decision sweeps between two full backups.
    start_inner : int
        Sweeps of the first candidate; doubled after an accepted one.
    shrink : int
        Divides the sweeps after a rejected candidate.
    inner_rtol : float
        Stop the sweeps when a sweep moves ``u`` by less than ``inner_rtol * ||T v - v||``.
    max_outer : int, optional
        Outer iterations allowed; default :func:`iteration_cap` at the safeguard's rate.
    krylov_after : int, optional
        Once a candidate of at least ``min(krylov_after, max_inner)`` sweeps passes (the decisions have settled),
        solve the next frozen chain by BiCGSTAB instead of sweeping it (see :func:`safeguarded_mpi`); None: never.
    """

    max_inner: int = 128
    start_inner: int = 4
    shrink: int = 4
    inner_rtol: float = 1e-3
    max_outer: int | None = None
    krylov_after: int | None = 128


@dataclass
class SolveResult:
    """A solver's answer: ``v`` with ``||v - v*||_inf <= error_bound`` (when ``converged``).

    Attributes
    ----------
    v : ndarray
        The value, of the formulation's ``shape``.
    decision : object
        The decisions of the last backup (the formulation's type: :class:`tcmdp.theory.operators.Greedy`, ...).
    iterations : int
        Outer iterations (value iteration: backups).
    backups : int
        Full robust backups computed.
    inner_sweeps : int
        Frozen-decision sweeps (fast solver only), each much cheaper than a backup.
    residual : float
        ``||T v_prev - v_prev||_inf`` at the last check.
    error_bound : float
        ``gamma / (1 - gamma) * residual``.
    seconds : float
        Wall-clock time.
    converged : bool
        Whether the stopping test passed before the iteration cap.
    evaluations : int
        Chain solves (policy iteration only).
    krylov_iterations : int
        BiCGSTAB iterations of those solves (policy iteration on large models).
    factorisations : int
        Chain solves done by a sparse LU instead (small models, or where BiCGSTAB stalled).
    levels : list of SolveResult
        The coarser grids' solves, coarsest first (:func:`solve_refined` only).
    """

    v: np.ndarray
    decision: Any
    iterations: int
    backups: int
    inner_sweeps: int
    residual: float
    error_bound: float
    seconds: float
    converged: bool
    evaluations: int = 0
    krylov_iterations: int = 0
    factorisations: int = 0
    levels: list[SolveResult] = field(default_factory=list)


def _sup(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else 0.0


TOL_ULPS = 16  # the stopping test must see a residual at least this many float64 ulps of the values' scale


def tol_floor(problem: Formulation) -> float:
    """The smallest ``tol`` float64 can certify for ``problem``.

    The stopping rule needs ``||T v - v||_inf <= tol (1 - gamma) / gamma``, a residual computed from values of
    size up to ``max|r| / (1 - gamma)``; each entry carries round-off of a few ulps of that size (and the KL inner
    solve's bisection about as much), so a test below ``TOL_ULPS`` ulps may never pass: the solve would spin.

    Parameters
    ----------
    problem : Formulation
        The formulation (its reward scale and gamma matter).

    Returns
    -------
    float
        ``TOL_ULPS * eps * gamma / (1 - gamma) * max(|r|, 1) / (1 - gamma)``.
    """
    gamma = problem.gamma
    return TOL_ULPS * float(np.finfo(float).eps) * gamma / (1.0 - gamma) * _value_scale(problem)


def _value_scale(problem: Formulation) -> float:
    return max(float(np.max(np.abs(problem.mdp.reward))), 1.0) / (1.0 - problem.gamma)


def check_tol(problem: Formulation, tol: float) -> None:
    """Raise ``ValueError`` for a ``tol`` that is not a number above :func:`tol_floor` (with the reason).

    Parameters
    ----------
    problem : Formulation
        The formulation to be solved.
    tol : float
        The requested sup-norm error.

    Raises
    ------
    ValueError
        If ``tol`` is not a number, not positive, or below ``tol_floor(problem)``.
    """
    try:
        tol = float(tol)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"tol must be a number > 0, got {tol!r}") from exc
    if not tol > 0:
        raise ValueError(f"tol must be > 0, got {tol!r}")
    floor = tol_floor(problem)
    if tol < floor:
        raise ValueError(
            f"tol={tol:g} is below what float64 can certify for {problem.name} at gamma={problem.gamma:g}: the "
            f"stopping test needs ||T v - v|| <= {tol * (1 - problem.gamma) / problem.gamma:.1e}, within "
            f"{TOL_ULPS} ulps of values of size {_value_scale(problem):.3g}; "
            f"use tol >= {floor:.1e}"
        )


def iteration_cap(gamma: float, tol: float, residual: float, rate: float | None = None) -> int:
    """Outer iterations after which a solver contracting at ``rate`` (default gamma) must have met ``tol``.

    From ``||T v_k - v_k|| <= rate^k (1 + gamma) ||v_0 - v*|| <= rate^k (1 + gamma) r_0 / (1 - gamma)``; twice
    that count plus 10 leaves room for round-off. Reaching it means the solve did not converge (``converged``
    is then False).

    Parameters
    ----------
    gamma : float
        Discount factor.
    tol : float
        Target error bound.
    residual : float
        ``r_0 = ||T v_0 - v_0||_inf`` at the start.
    rate : float, optional
        The solver's guaranteed contraction rate.

    Returns
    -------
    int
        The cap.
    """
    rate = gamma if rate is None else rate
    need = tol * (1.0 - gamma) / gamma
    start = (1.0 + gamma) * residual / (1.0 - gamma)
    if start <= need or rate <= 0:
        return 10
    return int(2 * np.ceil(np.log(need / start) / np.log(rate))) + 10


def lower_start(problem: Formulation) -> np.ndarray:
    """``v_0 = min r / (1 - gamma)`` everywhere: a lower solution (``T v_0 >= v_0``) of every operator here.

    Parameters
    ----------
    problem : Formulation
        The formulation.

    Returns
    -------
    ndarray
        ``v_0``, of the formulation's ``shape``.
    """
    return np.full(problem.shape, float(np.min(problem.mdp.reward)) / (1.0 - problem.gamma))


def lower_solution(problem: Formulation, v0: np.ndarray) -> np.ndarray:
    """``v0`` shifted down until it is a lower solution (``T v >= v``), to start the fast solvers' monotone phase.

    Every operator here is translation-equivariant, ``T(v - c) = T v - gamma c`` for a constant ``c``, so
    ``T(v0 - c) - (v0 - c) = T v0 - v0 + (1 - gamma) c >= 0`` for ``c = max(v0 - T v0)^+ / (1 - gamma)``. A good
    guess (a coarser grid's solution, interpolated) stays a good start: the shift is a constant, which the
    solvers' first candidates remove.

    Parameters
    ----------
    problem : Formulation
        The formulation.
    v0 : ndarray
        A guess of ``v*``, of the formulation's ``shape``.

    Returns
    -------
    ndarray
        ``v0 - c``.
    """
    v0 = np.asarray(v0, dtype=float).reshape(problem.shape)
    tv0, _ = problem.backup(v0)
    return v0 - max(float(np.max(v0 - tv0)), 0.0) / (1.0 - problem.gamma)


def value_iteration(
    problem: Formulation,
    tol: float = 1e-6,
    v0: np.ndarray | None = None,
    max_iter: int | None = None,
    progress: bool = False,
) -> SolveResult:
    """``v_{k+1} = T v_k`` until ``||v_{k+1} - v_k||_inf <= tol (1 - gamma) / gamma``; then ``||v_{k+1} - v*|| <= tol``.

    Parameters
    ----------
    problem : Formulation
        The robust formulation.
    tol : float
        Guaranteed sup-norm error, at least :func:`tol_floor` (else ``ValueError`` with the reason).
    v0 : ndarray, optional
        Start value (default :func:`lower_start`).
    max_iter : int, optional
        Backup cap (default :func:`iteration_cap` from the first residual).
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    SolveResult
        ``T v_k`` and the decisions of its backup; ``converged`` is False if the cap was reached first.
    """
    check_tol(problem, tol)
    gamma = problem.gamma
    factor = gamma / (1.0 - gamma)
    v = lower_start(problem) if v0 is None else np.array(v0, dtype=float)
    start = time.perf_counter()
    bar = tqdm(total=None, desc=f"VI {problem.name}", disable=not progress, unit="backup")
    residual, decision, k = np.inf, None, 0
    while max_iter is None or k < max_iter:
        tv, decision = problem.backup(v)
        residual = _sup(tv - v)
        if max_iter is None:
            max_iter = iteration_cap(gamma, tol, residual)
        v, k = tv, k + 1
        bar.update(1)
        if factor * residual <= tol:
            break
    bar.close()
    bound = factor * residual
    return SolveResult(v, decision, k, k, 0, residual, bound, time.perf_counter() - start, bound <= tol)


SLACK = 0.1  # c of the monotone test's slack and of nature's accuracy in policy iteration (< 1/2, see _safeguarded)


class _Candidates:
    """How a safeguarded solver proposes its next iterate ``u`` from ``(T v, decisions of T v)``."""

    work: dict[str, int]

    def propose(self, tv: np.ndarray, decision: Any, residual: float) -> np.ndarray:
        raise NotImplementedError

    def feedback(self, accepted: bool) -> None:
        """Told whether the last candidate passed the safeguard."""


def _safeguarded(
    problem: Formulation,
    tol: float,
    v0: np.ndarray | None,
    candidates: _Candidates,
    max_outer: int,
    desc: str,
    progress,
) -> SolveResult:
    """The safeguard shared by :func:`safeguarded_mpi` and :func:`policy_iteration` (see the former's docstring).

    Each outer iteration asks ``candidates`` for ``u``, computes ``T u`` and keeps ``u`` if it passes the monotone
    test (while every accepted step so far passed it) or the residual test ``||T u - u|| <= gamma ||T v - v||``;
    otherwise it takes the value-iteration step ``v <- T v``. Stops by the rule of :func:`value_iteration`.

    The monotone test allows a slack ``delta_k = c (1 - gamma) r_k`` (``c = SLACK``, ``r_k = ||T v_k - v_k||``),
    since ``T u >= u`` holds only to round-off where ``u`` is already greedy. It keeps the convergence: accepted
    steps give ``v_{k+1} >= T v_k - delta_k`` and ``v_{k+1} <= v* + delta_k / (1 - gamma) <= v* + 2 c ||v_k - v*||``,
    so with ``e_k = max(v* - v_k)`` (the larger side of the error for ``c < 1/2``)
    ``e_{k+1} <= gamma e_k + 2 c (1 - gamma) e_k``: a contraction at rate ``gamma + 2 c (1 - gamma) < 1``.
    """
    check_tol(problem, tol)
    gamma = problem.gamma
    factor = gamma / (1.0 - gamma)
    v = lower_start(problem) if v0 is None else np.array(v0, dtype=float)
    start = time.perf_counter()
    tv, decision = problem.backup(v, decisions=True)
    residual = _sup(tv - v)
    monotone = bool(np.all(tv >= v))
    if max_outer is None:
        max_outer = iteration_cap(gamma, tol, residual, gamma + 2 * SLACK * (1.0 - gamma))
    backups, k = 1, 0
    bar = tqdm(total=None, desc=f"{desc} {problem.name}", disable=not progress, unit="iter")
    while factor * residual > tol and k < max_outer:
        k += 1
        bar.update(1)
        u = candidates.propose(tv, decision, residual).reshape(problem.shape)
        tu, decision_u = problem.backup(u, decisions=True)
        backups += 1
        residual_u = _sup(tu - u)
        slack = SLACK * (1.0 - gamma) * residual  # round-off room: T u = u holds only to a few ulps where u is greedy
        accept = monotone and bool(np.all(tu >= u - slack) and np.all(u >= tv - slack))
        if not accept and residual_u <= gamma * residual:
            accept, monotone = True, False
        candidates.feedback(accept)
        if accept:
            v, tv, decision, residual = u, tu, decision_u, residual_u
        else:
            v = tv
            tv, decision = problem.backup(v, decisions=True)
            backups += 1
            residual = _sup(tv - v)
        bar.set_postfix(bound=f"{factor * residual:.2e}")
    bar.close()
    bound = factor * residual
    return SolveResult(
        tv,
        decision,
        k,
        backups,
        candidates.work.get("sweeps", 0),
        residual,
        bound,
        time.perf_counter() - start,
        bound <= tol,
        candidates.work.get("evaluations", 0),
        candidates.work.get("krylov_iterations", 0),
        candidates.work.get("factorisations", 0),
    )


class _FrozenSweeps(_Candidates):
    """Modified policy iteration's candidate: ``m`` sweeps of the chain frozen at the decisions of ``T v``, or, once
    the decisions have settled, the frozen chain solved by BiCGSTAB."""

    def __init__(self, problem: Formulation, cfg: MPIConfig, tol: float) -> None:
        self.problem, self.cfg, self.m = problem, cfg, max(1, cfg.start_inner)
        self.stop = tol * (1.0 - problem.gamma) / problem.gamma  # the residual at which the safeguard stops
        self.chain = ChainSolver(problem.gamma, int(np.prod(problem.shape)), direct_below=0, direct_fallback=False)
        self.work = self.chain.work  # one tally: the chain solver counts its solves, the sweeps are added here
        self.work["sweeps"] = 0
        self.settled = self.solved = False
        self.nature: np.ndarray | None = None

    def propose(self, tv, decision, residual):
        adversarial = isinstance(decision, Greedy) and decision.adversarial
        if adversarial:  # nature's last choice, where it still attains the min: at 21x21 psi, 0.1 s a search
            decision.hint = self.nature
        r_d, P_d = self.problem.linearise(decision)
        self.nature = decision.nature if adversarial else None
        self.solved = self.settled
        if self.solved:
            # The chain residual to the monotone test's slack (with settled decisions, T u = T^d u >= u - slack passes
            # the test; a tenth of it, as in policy iteration, took 242 Krylov steps against 193 on the fine grid of
            # 81x81x9 x 11x11, for one backup fewer), but no further than half the stopping residual, where that
            # candidate already stops the solve (at gamma 0.999 the slack fell below the chain's round-off).
            atol = max(SLACK * (1.0 - self.problem.gamma) * residual, 0.5 * self.stop)
            return self.chain.solve(r_d, P_d, tv.ravel(), atol=atol)
        P_d.data *= self.problem.gamma  # a fresh matrix: scale once, not every sweep
        u = tv.ravel().copy()
        for j in range(self.m):
            nxt = P_d @ self.problem.lift(u)
            nxt += r_d
            self.work["sweeps"] += 1
            if j % 8 == 7 and _sup(nxt - u) <= self.cfg.inner_rtol * residual:  # checked every 8th sweep: it costs 2
                return nxt
            u = nxt
        return u

    def feedback(self, accepted):
        if self.solved:
            self.settled = accepted  # a rejected solve: back to sweeps, from a quarter of the cap
            self.m = self.m if accepted else max(1, self.m // self.cfg.shrink)
            return
        after = self.cfg.krylov_after
        self.settled = accepted and after is not None and self.m >= min(after, self.cfg.max_inner)
        self.m = min(2 * self.m, self.cfg.max_inner) if accepted else max(1, self.m // self.cfg.shrink)


def safeguarded_mpi(
    problem: Formulation,
    tol: float = 1e-6,
    v0: np.ndarray | None = None,
    config: MPIConfig | None = None,
    progress: bool = False,
) -> SolveResult:
    """Robust modified policy iteration with a convergence safeguard.

    Each outer iteration freezes the decisions ``d`` (agent action, nature's choice) of the backup ``T v``,
    runs ``m`` cheap sweeps ``u <- r_d + gamma P_d u`` of the frozen Markov chain from ``u = T v`` (modified
    policy iteration's partial evaluation; a sweep costs one mat-vec with G*S rows instead of the backup's G*S*A,
    and no min-filter), then computes ``T u`` and accepts ``u`` only if a safeguard holds; otherwise it takes the
    value-iteration step ``v <- T v``. Plain robust MPI without a check can fail to converge in max-min problems:
    the frozen nature is not a best response to the new ``u``, and the longer the sweeps the more ``u``
    overshoots. So ``m`` adapts: doubled (up to ``max_inner``) after an accepted candidate, quartered after a
    rejection, which keeps the wasted work of rejections small while decisions still change and lets ``m`` grow
    once they settle. Sweeps also stop early once a sweep moves ``u`` by less than ``inner_rtol ||T v - v||``.

    Safeguard and why it converges (T is a monotone gamma-contraction with fixed point v*):

    1. *Monotone phase.* Starting from a lower solution (``T v_0 >= v_0``, e.g. :func:`lower_start`), accept
       ``u`` iff ``T u >= u`` and ``u >= T v`` elementwise. Every iterate stays a lower solution, hence
       ``v_k <= v*``, and ``v_{k+1} >= T v_k`` gives ``v_k >= T^k v_0``; so ``0 <= v* - v_k <= gamma^k (v* - v_0)``:
       never slower than value iteration from the same start.
    2. *Residual phase*, entered once if a candidate fails the monotone test but shrinks the residual: accept
       ``u`` iff ``||T u - u|| <= gamma ||T v - v||``. Both branches then contract the residual by gamma, and
       ``||v - v*|| <= ||T v - v|| / (1 - gamma) -> 0``.

    It stops with the rule of :func:`value_iteration`, so the returned ``T v`` satisfies ``||T v - v*|| <= tol``.

    *Krylov tail.* Sweeps shrink the frozen chain's error by only gamma each. Once a candidate of
    ``min(krylov_after, max_inner)`` sweeps has passed, the decisions have settled, and the next candidate solves the
    frozen chain by BiCGSTAB instead (:class:`ChainSolver`, to a chain residual of the monotone test's slack, but no
    less than half the stopping residual); a rejected solve returns to sweeps. Its answer goes through the same
    safeguard, so the guarantee is unchanged. Measured on the 41x41x9 pendulum with 11x11 psi from a refined
    start (gamma 0.99): 462 sweeps and about 180 BiCGSTAB steps instead of 2110 sweeps.

    Parameters
    ----------
    problem : Formulation
        The robust formulation to solve.
    tol : float
        Guaranteed sup-norm error of the returned value, at least :func:`tol_floor`.
    v0 : ndarray, optional
        Start value (default :func:`lower_start`).
    config : MPIConfig, optional
        Sweep counts and the outer-iteration cap.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    SolveResult
        ``v`` with ``||v - v*||_inf <= error_bound <= tol`` when ``converged``.
    """
    cfg = config or MPIConfig()
    return _safeguarded(problem, tol, v0, _FrozenSweeps(problem, cfg, tol), cfg.max_outer, "MPI", progress)


@dataclass
class PIConfig:
    """Hyper-parameters of :func:`policy_iteration`.

    Parameters
    ----------
    max_nature : int
        Most policy-iteration steps of nature per robust evaluation.
    max_outer : int, optional
        Outer iterations allowed; default :func:`iteration_cap` at the safeguard's rate.
    direct_below : int
        Chains with fewer unknowns are evaluated by a sparse LU, larger ones by BiCGSTAB (:class:`ChainSolver`).
    """

    max_nature: int = 50
    max_outer: int | None = None
    direct_below: int = 20_000


class _RobustEvaluation(_Candidates):
    """Robust policy iteration's candidate: the agent's greedy decisions frozen, nature's MDP solved against it.

    Nature's problem against a fixed agent is an ordinary (minimising) MDP, :meth:`Formulation.against`; it is
    solved by its own policy iteration: evaluate the chain of (agent, nature) by :class:`ChainSolver` (a sparse
    LU, or BiCGSTAB on large chains), let nature improve (one backup of ``T^pi``), repeat until nature's residual
    ``||T^pi u - u||`` is below the monotone test's slack ``SLACK (1 - gamma) ||T v - v||``, or nature's choice
    repeats. Each nature step can only lower the value (nature minimises an MDP: Howard's policy iteration).
    """

    def __init__(self, problem: Formulation, cfg: PIConfig) -> None:
        self.problem, self.cfg = problem, cfg
        self.chain = ChainSolver(problem.gamma, int(np.prod(problem.shape)), direct_below=cfg.direct_below)
        self.work = self.chain.work

    def propose(self, tv, decision, residual):
        outer, gamma = self.problem, self.problem.gamma
        nature = outer.against(decision)
        r_d, P_d = outer.linearise(decision)
        u = tv.ravel()
        for _ in range(self.cfg.max_nature):
            # The chain's residual ||T^d u - u|| to a tenth of what nature's test below allows. Not (1 - gamma) times
            # less, which would make u's error (<= residual / (1 - gamma)) fit the monotone test's slack too: that
            # cost 7x more Krylov steps at 41x41x9 x 11x11 (gamma 0.99) for the same outer iterations, and a
            # candidate short of the monotone test still passes the residual test (the guarantee is unchanged).
            u = self.chain.solve(r_d, P_d, u, atol=0.1 * SLACK * (1.0 - gamma) * residual)
            tu, d = nature.backup(u.reshape(nature.shape), decisions=True)
            # T u >= T^pi u >= u - ||T^pi u - u||: accurate enough for the monotone test's slack.
            if _sup(tu - u.reshape(nature.shape)) <= SLACK * (1.0 - gamma) * residual:
                return u
            r_new, P_new = nature.linearise(d)
            if P_new.shape == P_d.shape and (P_new != P_d).nnz == 0 and np.array_equal(r_new, r_d):
                return tu  # nature's choice repeats: u is its best response's value (up to round-off)
            r_d, P_d = r_new, P_new
        return tu


def policy_iteration(
    problem: Formulation,
    tol: float = 1e-6,
    v0: np.ndarray | None = None,
    config: PIConfig | None = None,
    progress: bool = False,
) -> SolveResult:
    """Robust policy iteration (Iyengar 2005; inexact as in Ho, Petrik & Wiesemann's partial policy iteration).

    Each outer iteration takes the agent's greedy decisions ``pi`` of ``T v`` and evaluates them robustly: nature's
    MDP against ``pi`` (:meth:`Formulation.against`) is solved by nature's own policy iteration, each chain
    evaluated by :class:`ChainSolver` (sparse LU on small chains, BiCGSTAB on large ones) to an accuracy tied to the
    outer residual (:class:`_RobustEvaluation`). The candidate ``u``
    (about ``v^pi``, the worst-case value of ``pi``) then goes through the safeguard of :func:`safeguarded_mpi`.

    Why it converges, and fast:

    - *Guarantee, whatever the inner accuracy.* The safeguard keeps ``u`` only if it passes the monotone test or
      contracts the residual by gamma; otherwise it takes a value-iteration step. Either way the residual (or the
      gap to ``v*`` from below) shrinks at least by gamma per outer iteration, so the solver is never slower than
      value iteration in outer iterations, and it stops with value iteration's rule, ``||T v - v*|| <= tol``.
    - *Why candidates pass.* With nature solved exactly, ``u = v^pi``. If ``v`` is a lower solution then
      ``T v = T^pi v <= v^pi = u`` (``T^pi`` is monotone and ``v <= T^pi v``) and ``T u >= T^pi u = u``: ``u``
      passes the monotone test and is a lower solution again, and ``v^pi`` increases with each greedy step; as in
      policy iteration the agent's policy is final after a few steps (finitely many deterministic policies). With
      nature's residual ``||T^pi u - u||`` below the test's slack, ``T u >= T^pi u >= u - slack`` and
      ``u >= v^pi >= T v``: the candidate passes with the slack (see :func:`_safeguarded` for the rate).

    Cost: one chain solve and one backup of ``T^pi`` per nature step, and few outer iterations (11 on the
    41x41x9-state pendulum with 11x11 psi at gamma 0.99, where value iteration takes about 1750 backups). A sparse
    LU's cost does not depend on gamma, but at that size it fills in to 21.7M entries and one factorisation
    costs about 860 backups (measured in one process); BiCGSTAB's iterations grow as gamma -> 1 (see
    :func:`solve` for which solver wins where).

    Parameters
    ----------
    problem : Formulation
        The robust formulation to solve.
    tol : float
        Guaranteed sup-norm error of the returned value, at least :func:`tol_floor`.
    v0 : ndarray, optional
        Start value (default :func:`lower_start`).
    config : PIConfig, optional
        Inner accuracy and iteration caps.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    SolveResult
        ``v`` with ``||v - v*||_inf <= error_bound <= tol`` when ``converged``; ``evaluations`` counts the chain
        solves, ``krylov_iterations`` and ``factorisations`` how they were done.
    """
    cfg = config or PIConfig()
    return _safeguarded(problem, tol, v0, _RobustEvaluation(problem, cfg), cfg.max_outer, "PI", progress)


SOLVERS = {"vi": value_iteration, "mpi": safeguarded_mpi, "pi": policy_iteration}


AUTO_PI_GAMMA = 0.995  # solve's "auto" uses policy iteration from this discount on, on chains an LU solves (see solve)
AUTO_PI_MAX_G = 25  # ... and psi grids this small: nature's moves couple the psi layers, which fills the LU in


def auto_method(problem: Formulation, config: object = None) -> str:
    """The solver ``solve(method="auto")`` uses on one grid: ``"pi"`` at ``gamma >= AUTO_PI_GAMMA`` on an LU-sized
    chain over at most ``AUTO_PI_MAX_G`` psi points, else ``"mpi"``.

    The psi bound is measured: at gamma 0.999 on 21x21x9 states with 5x5 psi (11,025 unknowns) policy iteration
    takes 0.51 s against MPI's 4.0 s, while on 11x11x9 states with 11x11 psi (14,641 unknowns) its 37 LUs take
    66 s against MPI's 5.8 s (nature's moves couple the 121 psi layers and the factors fill in).

    Parameters
    ----------
    problem : Formulation
        The robust formulation.
    config : PIConfig or MPIConfig, optional
        The ``config=`` given to :func:`solve`: a :class:`PIConfig`'s ``direct_below`` sets what an LU-sized
        chain is (default ``PIConfig.direct_below``).

    Returns
    -------
    str
        A key of ``SOLVERS``.
    """
    direct_below = config.direct_below if isinstance(config, PIConfig) else PIConfig.direct_below
    small = int(np.prod(problem.shape)) < direct_below and problem.mdp.G <= AUTO_PI_MAX_G
    return "pi" if problem.gamma >= AUTO_PI_GAMMA and small else "mpi"


def refined_mpi_config(gamma: float) -> MPIConfig:
    """MPI's settings from a refined start: 32 first sweeps, at most ``max(128, 2.56 / (1 - gamma))``, and chain
    solves by BiCGSTAB once a candidate of ``max(128, 0.5 / (1 - gamma))`` sweeps has passed.

    Near ``v*`` the decisions hardly change, so candidates may sweep far from the first outer iteration (the
    default's 4 sweeps waste outer iterations), and the sweeps a solve needs grow like ``1 / (1 - gamma)``.
    Measured on the 41x41x9 pendulum with 11x11 psi from the 21x21 answer (TC L = 0.1, tol 1e-6, one thread):
    at gamma 0.99, 32 first sweeps and a cap of 256 took 27 backups against 45 with the default 4 and 128, and
    the Krylov tail cut the sweeps from 2110 to 718 (5.7 s against 7.4 s, 153 BiCGSTAB steps); at gamma 0.999
    the cascade took 17.6 s with the Krylov tail after 512 sweeps, 22.5 s after 128, 33.9 s after 2560.

    Parameters
    ----------
    gamma : float
        Discount factor.

    Returns
    -------
    MPIConfig
        The settings.
    """
    scale = 1.0 / (1.0 - gamma)
    return MPIConfig(start_inner=32, max_inner=max(128, round(2.56 * scale)), krylov_after=max(128, round(0.5 * scale)))


COARSE_TOL = 1e-3  # the coarser grids' tolerance in solve_refined: their values differ from the fine one by more


def solve_refined(
    problem: Formulation, tol: float = 1e-6, coarse_tol: float = COARSE_TOL, progress: bool = False, **kwargs: Any
) -> SolveResult:
    """Solve ``problem`` from the answers of a cascade of coarser state grids (grid refinement).

    The chain ``problem, coarser(problem), coarser(coarser(problem)), ...`` (:func:`tcmdp.theory.refine.coarser`,
    each grid with about half the points per axis) is solved coarsest first, each level to ``max(tol,
    coarse_tol)`` and the fine one to ``tol``, by :func:`auto_method`'s solver. Each finer level starts from the
    coarser answer interpolated onto its grid (:func:`tcmdp.theory.refine.upsample_value`) and shifted down to a
    lower solution (:func:`lower_solution`), so its solve keeps the guarantee ``||v - v*||_inf <= tol`` of a start
    from :func:`lower_start`, and its monotone phase. What changes is the work. The coarser value is not close
    to the finer one (the 21x21 answer is off the 41x41 one by up to 7, on values in [0, 100]: the grids'
    discretisation difference, which is also why the coarser levels need no more than ``coarse_tol``), and the
    shift to a lower solution moves it down by about 100; but its *shape* is nearly right: the decisions of its
    backup are nearly the fine grid's optimal ones, so MPI's frozen sweeps remove the near-constant error at
    little cost and the decisions settle within a few outer iterations. Measured on the 41x41x9 pendulum with
    11x11 psi (TC L = 0.1, gamma 0.99, tol 1e-6, one thread): the fine solve takes 26 backups from the refined
    start against 169 from the lower start (benchmarks/bench_theory.py measures the whole cascade against value
    iteration). A problem without a coarser grid is solved directly.

    Parameters
    ----------
    problem : Formulation
        The fine problem.
    tol : float
        Guaranteed sup-norm error of the fine value.
    coarse_tol : float
        Tolerance of the coarser levels (only their speed depends on it).
    progress : bool
        Show a tqdm bar for the fine solve.
    **kwargs
        Passed to every level's solver.

    Returns
    -------
    SolveResult
        The fine solve's answer; ``seconds`` counts the whole cascade, coarse models' builds included, and
        ``levels`` lists the coarser solves (their values, without decisions). Each coarser model is freed once
        its answer reaches the next grid, so the fine model and its solve set the peak memory (the coarser
        kernels together hold about a third of the fine one's bytes).
    """
    start = time.perf_counter()
    chain = [problem]
    while (c := coarser(chain[-1])) is not None:
        chain.append(c)
    results: list[SolveResult] = []
    for k in range(len(chain) - 1, -1, -1):
        level, options = chain[k], dict(kwargs)
        if k == len(chain) - 1:
            v0 = None
        else:
            v0 = lower_solution(level, upsample_value(chain[k + 1].mdp, results[-1].v, level.mdp))
            chain[k + 1] = None  # free the coarser model before the finer solve (the fine one's memory governs)
        method = auto_method(level, kwargs.get("config"))
        if method == "mpi" and v0 is not None:
            options.setdefault("config", refined_mpi_config(level.gamma))
        options["progress"] = progress and k == 0
        result = SOLVERS[method](level, tol=tol if k == 0 else max(tol, coarse_tol), v0=v0, **options)
        results.append(result if k == 0 else replace(result, decision=None))  # a decision holds its backup's W
    result.seconds = time.perf_counter() - start
    result.levels = results[:-1]
    return result


def solve(problem: Formulation, tol: float = 1e-6, method: str = "auto", **kwargs: Any) -> SolveResult:
    """Solve a formulation with the solver ``method`` of ``SOLVERS``, or the faster one for it (``"auto"``).

    ``"auto"`` solves the optimal TC operator on a pendulum of at least 21x21 states by grid refinement
    (:func:`solve_refined`: coarser grids first, each answer the next one's start), unless a start ``v0`` is
    given; every grid, and every other problem, gets :func:`auto_method`'s solver: :func:`policy_iteration` when
    ``gamma >= AUTO_PI_GAMMA`` on a small chain (each evaluation is then a sparse LU), :func:`safeguarded_mpi`
    otherwise. An LU's cost does not depend on gamma, while the sweeps and backups of the other two grow like
    ``1 / (1 - gamma)``; on large chains the LU fills in and BiCGSTAB's iterations grow with ``1 / (1 - gamma)``
    too. Measured on the pendulum (9 torques, TC L = 0.1, tol 1e-6, one thread): on 21x21 states with 5x5 psi
    at gamma 0.999 policy iteration is 7-8x faster than MPI, at gamma 0.99 MPI is 1.4x faster; on 41x41 states
    with 11x11 psi (203,401 unknowns) MPI from the lower start takes 17.5 s at gamma 0.99 and 129 s at 0.999,
    policy iteration with BiCGSTAB 66 s and more than 5 minutes. ``benchmarks/bench_theory.py`` measures the
    default against value iteration.

    Parameters
    ----------
    problem : Formulation
        The robust formulation.
    tol : float
        Guaranteed sup-norm error of the returned value.
    method : str
        ``"auto"``, ``"pi"`` (robust policy iteration), ``"mpi"`` (safeguarded modified policy iteration) or
        ``"vi"``.
    **kwargs
        Passed to the solver.

    Returns
    -------
    SolveResult
        The solver's answer.
    """
    if method == "auto":
        if kwargs.get("v0") is None and coarser_config(problem) is not None:
            return solve_refined(problem, tol=tol, **kwargs)
        method = auto_method(problem, kwargs.get("config"))
    if method not in SOLVERS:
        raise ValueError(f"method must be 'auto' or one of {sorted(SOLVERS)}, got {method!r}")
    return SOLVERS[method](problem, tol=tol, **kwargs)


class ChainSolver:
    """Solves ``(I - gamma P) x = r`` for a sequence of chains that change little from one to the next.

    Each solve runs BiCGSTAB (:func:`bicgstab_sup`) from the caller's start, typically the last solution, until the
    sup-norm residual ``||(I - gamma P) x - r||_inf`` is at most ``atol``: a residual of the frozen chain is exactly
    ``||T^d x - x||``, the quantity the robust solvers test, so nothing more exact is needed. A Krylov step costs
    two mat-vecs with the chain's G*S rows (about a sixth of a TC backup at 41x41x9 with 11x11 psi), where a
    sparse LU of the same chain fills in to about 100x its non-zeros (measured: 21.7M for 0.8M, two minutes).
    A small system, or one where BiCGSTAB falls short (it can stall on a non-symmetric matrix), is solved by a
    sparse LU instead.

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
    ``STALL_STEPS`` steps without a new lowest residual (on a gamma 0.999 pendulum chain one cycle wandered for
    2000 steps; restarted, it converged in 123). The true residual ``b - M x`` is then computed, since the
    recursive one drifts from it by round-off (on those chains it went on falling to 1e-16 while the true one
    stayed at 3.7e-12, round-off of values near 600). A cycle that leaves the true residual above ``atol`` is
    followed by another from it, unless it lowered it by less than ``1 - RESTART_GAIN``: the residual has then
    reached round-off, or BiCGSTAB stalls, and the best iterate is returned. scipy's ``bicgstab`` stops on the
    2-norm, which a sup-norm target can only bound by ``sqrt(n)`` (so it over-solves in rounds), and allocates a
    temporary per vector operation: on a 41x41x9 x 11x11 pendulum chain at gamma 0.99 it took 21 steps at
    11.5 ms, this one 11 at 8 ms; at 81x81x9 x 11x11 a step takes 50 ms against 44 ms (26 of them the two
    mat-vecs).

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
    residual, best, steps = _sup(r), x.copy(), 0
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
        now = _sup(r)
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


def evaluate_policy(mdp: ParametricMDP, policy: np.ndarray) -> np.ndarray:
    """Exact ``v^pi_g = (I - gamma P_g^pi)^{-1} r_g^pi`` at every grid psi (psi fixed for the whole episode).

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
