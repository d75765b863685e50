"""What every solver returns: the value, its decisions, the certificate ``||v - v*||_inf <= error_bound``, the work."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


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
        The coarser grids' solves, coarsest first (:func:`tcmdp.theory.solvers.solve_refined` only).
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
