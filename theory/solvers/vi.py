"""Value iteration: ``v_{k+1} = T v_k`` until the stopping rule of :mod:`tcmdp.theory.solvers.stopping` holds."""

from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from tcmdp.theory.formulations import Formulation
from tcmdp.theory.solvers.result import SolveResult
from tcmdp.theory.solvers.stopping import check_tol, iteration_cap, lower_start, sup_norm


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
        residual = sup_norm(tv - v)
        if max_iter is None:
            max_iter = iteration_cap(gamma, tol, residual)
        v, k = tv, k + 1
        bar.update(1)
        if factor * residual <= tol:
            break
    bar.close()
    bound = factor * residual
    return SolveResult(v, decision, k, k, 0, residual, bound, time.perf_counter() - start, bound <= tol)
