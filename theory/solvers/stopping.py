"""Stopping rules, tolerance floors, iteration caps and start values shared by every solver.

All robust operators here are monotone gamma-contractions in the sup norm (Theorem 1 for TC), which gives the
two facts every stopping rule relies on, for any ``v`` and ``v* = T v*``:

    ||v - v*|| <= ||T v - v|| / (1 - gamma)        and        ||T v - v*|| <= gamma ||T v - v|| / (1 - gamma).

So returning ``T v`` once ``gamma / (1 - gamma) * ||T v - v|| <= tol`` guarantees ``||T v - v*||_inf <= tol``;
this is the rule ``||v_{k+1} - v_k|| <= tol (1 - gamma) / gamma`` of value iteration. At ``gamma = 0`` the
first backup is exact (``T v`` does not depend on ``v``: ``v* = max_a r``, robustly), and every solver stops there.
"""

from __future__ import annotations

import math

import numpy as np

from tcmdp.theory.formulations import Formulation


def sup_norm(x: np.ndarray) -> float:
    """``||x||_inf``, 0 for an empty array.

    Parameters
    ----------
    x : ndarray
        Any array.

    Returns
    -------
    float
        ``max |x|``.
    """
    return float(np.max(np.abs(x))) if x.size else 0.0


def residual_target(gamma: float, tol: float) -> float:
    """The residual ``||T v - v||_inf`` at which ``T v`` is within ``tol`` of ``v*``: ``tol (1 - gamma) / gamma``.

    Parameters
    ----------
    gamma : float
        Discount factor, ``0 <= gamma < 1``.
    tol : float
        Target error bound.

    Returns
    -------
    float
        The target; ``inf`` at ``gamma = 0``, where any residual will do (one backup is exact).
    """
    return math.inf if gamma == 0 else tol * (1.0 - gamma) / gamma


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
        If ``tol`` is not a number, not positive, infinite or NaN, at or above the values' whole range
        ``max(|r|, 1) / (1 - gamma)`` (a bound that guarantees nothing), or below ``tol_floor(problem)``.
    """
    try:
        given, tol = tol, float(tol)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"tol must be a finite number > 0, got {tol!r}") from exc
    if not (tol > 0 and math.isfinite(tol)):
        raise ValueError(f"tol must be a finite number > 0 (an error bound it guarantees), got {given!r}")
    scale = _value_scale(problem)
    if tol >= scale:
        raise ValueError(
            f"tol={tol:g} is at or above the values' whole range for {problem.name} ({scale:.3g} = max(|r|, 1) / "
            f"(1 - gamma)): any value would meet it, so the answer would mean nothing; use tol < {scale:.3g}"
        )
    floor = tol_floor(problem)
    if tol < floor:
        raise ValueError(
            f"tol={tol:g} is below what float64 can certify for {problem.name} at gamma={problem.gamma:g}: the "
            f"stopping test needs ||T v - v|| <= {residual_target(problem.gamma, tol):.1e}, within "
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
    need = residual_target(gamma, tol)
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
