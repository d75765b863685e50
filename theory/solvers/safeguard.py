"""The safeguard shared by safeguarded MPI and robust policy iteration: a candidate is kept only if it is safe.

Each outer iteration asks a :class:`Candidates` for ``u``, computes ``T u`` and keeps ``u`` if it passes the monotone
test (while every accepted step so far passed it) or the residual test ``||T u - u|| <= gamma ||T v - v||``;
otherwise it takes the value-iteration step ``v <- T v``. Both solvers stop by the rule of value iteration
(:mod:`tcmdp.theory.solvers.stopping`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from tqdm import tqdm

from tcmdp.theory.formulations import Formulation
from tcmdp.theory.solvers.result import SolveResult
from tcmdp.theory.solvers.stopping import check_tol, iteration_cap, lower_start, sup_norm

SLACK = 0.1  # c of the monotone test's slack and of nature's accuracy in policy iteration (< 1/2, see safeguarded)


class Candidates:
    """How a safeguarded solver proposes its next iterate ``u`` from ``(T v, decisions of T v)``.

    Attributes
    ----------
    work : dict of str to int
        Work done so far, by kind (``"sweeps"``, ``"evaluations"``, ``"krylov_iterations"``, ``"factorisations"``).
    """

    work: dict[str, int]

    def propose(self, tv: np.ndarray, decision: Any, residual: float) -> np.ndarray:
        """The candidate ``u`` from the last backup.

        Parameters
        ----------
        tv : ndarray
            ``T v``, of the formulation's ``shape``.
        decision : object
            The decisions of that backup.
        residual : float
            ``||T v - v||_inf``.

        Returns
        -------
        ndarray
            ``u``, of ``T v``'s size.
        """
        raise NotImplementedError

    def feedback(self, accepted: bool) -> None:
        """Told whether the last candidate passed the safeguard.

        Parameters
        ----------
        accepted : bool
            Whether it passed.
        """


def safeguarded(
    problem: Formulation,
    tol: float,
    v0: np.ndarray | None,
    candidates: Candidates,
    max_outer: int | None,
    desc: str,
    progress: bool,
) -> SolveResult:
    """Iterate ``candidates`` under the safeguard until ``||T v - v*||_inf <= tol`` (module docstring).

    The monotone test allows a slack ``delta_k = c (1 - gamma) r_k`` (``c = SLACK``, ``r_k = ||T v_k - v_k||``),
    since ``T u >= u`` holds only to round-off where ``u`` is already greedy. It keeps the convergence: accepted
    steps give ``v_{k+1} >= T v_k - delta_k`` and ``v_{k+1} <= v* + delta_k / (1 - gamma) <= v* + 2 c ||v_k - v*||``,
    so with ``e_k = max(v* - v_k)`` (the larger side of the error for ``c < 1/2``)
    ``e_{k+1} <= gamma e_k + 2 c (1 - gamma) e_k``: a contraction at rate ``gamma + 2 c (1 - gamma) < 1``.

    Parameters
    ----------
    problem : Formulation
        The robust formulation.
    tol : float
        Guaranteed sup-norm error, at least :func:`tcmdp.theory.solvers.tol_floor`.
    v0 : ndarray or None
        Start value (None: :func:`tcmdp.theory.solvers.lower_start`).
    candidates : Candidates
        Proposes each ``u`` and counts its own work.
    max_outer : int or None
        Outer iterations allowed (None: :func:`tcmdp.theory.solvers.iteration_cap` at the safeguard's rate).
    desc : str
        The progress bar's label.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    SolveResult
        ``T v`` and its decisions, with the work of ``candidates``.
    """
    check_tol(problem, tol)
    gamma = problem.gamma
    factor = gamma / (1.0 - gamma)
    v = lower_start(problem) if v0 is None else np.array(v0, dtype=float)
    start = time.perf_counter()
    tv, decision = problem.backup(v, decisions=True)
    residual = sup_norm(tv - v)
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
        residual_u = sup_norm(tu - u)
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
            residual = sup_norm(tv - v)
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
