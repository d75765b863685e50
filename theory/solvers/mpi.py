"""Safeguarded modified policy iteration: cheap sweeps of the frozen chain, kept only when the safeguard allows."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcmdp.theory.formulations import Formulation
from tcmdp.theory.operators import Greedy
from tcmdp.theory.solvers.chain import ChainSolver
from tcmdp.theory.solvers.result import SolveResult
from tcmdp.theory.solvers.safeguard import SLACK, Candidates, safeguarded
from tcmdp.theory.solvers.stopping import check_tol, residual_target, sup_norm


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


class _FrozenSweeps(Candidates):
    """Modified policy iteration's candidate: ``m`` sweeps of the chain frozen at the decisions of ``T v``, or, once
    the decisions have settled, the frozen chain solved by BiCGSTAB."""

    def __init__(self, problem: Formulation, cfg: MPIConfig, tol: float) -> None:
        self.problem, self.cfg, self.m = problem, cfg, max(1, cfg.start_inner)
        self.stop = residual_target(problem.gamma, tol)  # the residual at which the safeguard stops
        self.chain = ChainSolver(problem.gamma, int(np.prod(problem.shape)), direct_below=0, direct_fallback=False)
        self.work = self.chain.work  # one tally: the chain solver counts its solves, the sweeps are added here
        self.work["sweeps"] = 0
        self.settled = self.solved = False
        self.nature: np.ndarray | None = None

    def propose(self, tv, decision, residual):
        adversarial = isinstance(decision, Greedy) and decision.adversarial
        if adversarial:  # nature's last choice, where it still attains the min: its search then skips those rows
            decision.hint = self.nature
        r_d, P_d = self.problem.linearise(decision)
        self.nature = decision.nature if adversarial else None
        self.solved = self.settled
        if self.solved:
            # The chain residual to the monotone test's slack (with settled decisions, T u = T^d u >= u - slack passes
            # the test; a tenth of it, as in policy iteration, costs more Krylov steps than the backups it saves), but
            # no further than half the stopping residual, where that candidate already stops the solve (near
            # gamma = 1 the slack can fall below the chain's round-off).
            atol = max(SLACK * (1.0 - self.problem.gamma) * residual, 0.5 * self.stop)
            return self.chain.solve(r_d, P_d, tv.ravel(), atol=atol)
        P_d.data *= self.problem.gamma  # a fresh matrix: scale once, not every sweep
        u = tv.ravel().copy()
        for j in range(self.m):
            nxt = P_d @ self.problem.lift(u)
            nxt += r_d
            self.work["sweeps"] += 1
            if j % 8 == 7 and sup_norm(nxt - u) <= self.cfg.inner_rtol * residual:  # tested every 8th sweep: not free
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
    safeguard, so the guarantee is unchanged; on a refined pendulum it replaces most of the sweeps by far fewer
    BiCGSTAB steps (docs/theory.md gives the measurements).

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
    check_tol(problem, tol)  # before the sweeps' stopping residual is derived from it
    cfg = config or MPIConfig()
    return safeguarded(problem, tol, v0, _FrozenSweeps(problem, cfg, tol), cfg.max_outer, "MPI", progress)
