"""Robust policy iteration: the agent's greedy policy evaluated robustly (nature's MDP solved), under the safeguard."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcmdp.theory.formulations import Formulation
from tcmdp.theory.solvers.chain import ChainSolver
from tcmdp.theory.solvers.result import SolveResult
from tcmdp.theory.solvers.safeguard import SLACK, Candidates, safeguarded
from tcmdp.theory.solvers.stopping import sup_norm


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


class _RobustEvaluation(Candidates):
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
            # costs many more Krylov steps for the same outer iterations, and a candidate short of the monotone test
            # still passes the residual test (the guarantee is unchanged).
            u = self.chain.solve(r_d, P_d, u, atol=0.1 * SLACK * (1.0 - gamma) * residual)
            tu, d = nature.backup(u.reshape(nature.shape), decisions=True)
            # T u >= T^pi u >= u - ||T^pi u - u||: accurate enough for the monotone test's slack.
            if sup_norm(tu - u.reshape(nature.shape)) <= SLACK * (1.0 - gamma) * residual:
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
      ``u >= v^pi >= T v``: the candidate passes with the slack (the rate:
      :func:`tcmdp.theory.solvers.safeguard.safeguarded`).

    Cost: one chain solve and one backup of ``T^pi`` per nature step, and few outer iterations (far fewer than
    value iteration's backups). A sparse LU's cost does not depend on gamma, but on a large chain it fills in and
    one factorisation costs many backups; BiCGSTAB's iterations grow as gamma -> 1 (see
    :func:`tcmdp.theory.solvers.solve` for which solver wins where, docs/theory.md for the measurements).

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
    return safeguarded(problem, tol, v0, _RobustEvaluation(problem, cfg), cfg.max_outer, "PI", progress)
