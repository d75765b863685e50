"""The statistics of comparing methods over seeds: t intervals, Welch's test, Holm's adjustment, P(improvement).

Pure functions of per-seed scores (numpy and scipy). At 3 to 10 seeds a percentile bootstrap of a mean is too
narrow (it cannot see beyond the seeds' own range), so means and their differences get Student t and Welch
intervals; the IQM's bootstrap is :func:`tcmdp.deep.report.scores.stratified_bootstrap_ci`. A study's answer
(:mod:`tcmdp.deep.report.answer`) applies them to every TC method against every baseline.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats

ALPHA = 0.05  # the family-wise error rate of a family of comparisons (Holm)


def mean_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """The mean of per-seed scores and its Student t interval, ``mean +- t_{n-1} s / sqrt(n)``.

    With 3 to 5 seeds a percentile bootstrap of the mean is too narrow (it cannot see beyond the seeds' own
    range); the t interval is the one that keeps its coverage at such sizes, for roughly normal seeds.

    Parameters
    ----------
    values : sequence of float
        Per-seed scores.
    confidence : float
        Coverage of the interval.

    Returns
    -------
    tuple of float
        ``(mean, low, high)``; the bounds are NaN for a single seed.
    """
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("mean_ci needs at least one score, got none")
    if x.size < 2:
        return float(x.mean()), float("nan"), float("nan")
    half = stats.t.ppf(0.5 + confidence / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size)
    return float(x.mean()), float(x.mean() - half), float(x.mean() + half)


def difference_ci(a: Sequence[float], b: Sequence[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """``mean(a) - mean(b)`` and its Welch interval (independent runs, unequal variances).

    ``d +- t_nu se`` with ``se^2 = s_a^2 / n_a + s_b^2 / n_b`` and the Welch-Satterthwaite degrees of freedom
    ``nu = se^4 / ((s_a^2 / n_a)^2 / (n_a - 1) + (s_b^2 / n_b)^2 / (n_b - 1))``.

    Parameters
    ----------
    a, b : sequence of float
        Per-seed scores of two methods (the counts may differ).
    confidence : float
        Coverage of the interval.

    Returns
    -------
    tuple of float
        ``(estimate, low, high)``; the bounds are NaN when a side has fewer than 2 seeds.
    """
    if np.size(a) == 0 or np.size(b) == 0:
        raise ValueError(f"difference_ci needs scores on both sides, got {np.size(a)} and {np.size(b)}")
    diff, se, nu = _welch(a, b)
    if np.isnan(se):
        return diff, float("nan"), float("nan")
    if se == 0:
        return diff, diff, diff
    half = float(stats.t.ppf(0.5 + confidence / 2, nu) * se)
    return diff, diff - half, diff + half


def _welch(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """``(mean(a) - mean(b), se, nu)`` of :func:`difference_ci`'s formulas; ``se`` is NaN when a side has fewer than
    2 seeds, and ``nu`` NaN when ``se`` is 0 or NaN."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    diff = float(a.mean() - b.mean()) if a.size and b.size else float("nan")
    if a.size < 2 or b.size < 2:
        return diff, float("nan"), float("nan")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = float(np.sqrt(va + vb))
    nu = se**4 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1)) if se > 0 else float("nan")
    return diff, se, nu


def welch_p(a: Sequence[float], b: Sequence[float]) -> float:
    """The two-sided p-value of Welch's t-test of ``mean(a) = mean(b)``, ``2 P(T_nu > |d| / se)`` with the ``d``,
    ``se`` and ``nu`` of :func:`difference_ci`; NaN when a side has fewer than 2 seeds, 0 or 1 when neither side
    has any spread (the means then differ or not for certain)."""
    diff, se, nu = _welch(a, b)
    if np.isnan(se):
        return float("nan")
    if se == 0:
        return 0.0 if diff != 0 else 1.0
    return float(2 * stats.t.sf(abs(diff) / se, nu))


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjustment of ``m`` p-values, which holds the family-wise error rate at any level.

    With the finite p-values sorted, ``p_(1) <= ... <= p_(m)``, the adjusted ``p~_(i) = max_{j <= i} min(1,
    (m - j + 1) p_(j))``; a hypothesis is rejected at level alpha when ``p~ < alpha``. NaN p-values (too few
    seeds) stay NaN and do not count in ``m``.

    Parameters
    ----------
    pvalues : sequence of float
        One p-value per comparison of the family.

    Returns
    -------
    numpy.ndarray
        The adjusted p-values, in the order given.

    Examples
    --------
    >>> holm([0.01, 0.04, 0.03]).round(3).tolist()
    [0.03, 0.06, 0.06]
    """
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    finite = np.flatnonzero(np.isfinite(p))
    order = finite[np.argsort(p[finite], kind="stable")]
    m = order.size
    running = 0.0
    for i, k in enumerate(order):
        running = max(running, min(1.0, (m - i) * p[k]))
        out[k] = running
    return out


def probability_of_improvement(a: Sequence[float], b: Sequence[float]) -> float:
    """``P(X > Y) + P(X = Y) / 2`` for a seed ``X`` of ``a`` and one ``Y`` of ``b`` (the Mann-Whitney statistic
    ``U / (n_a n_b)``), the per-task probability of improvement of Agarwal et al. (2021)."""
    a, b = np.asarray(a, dtype=float)[:, None], np.asarray(b, dtype=float)[None, :]
    return float(np.mean((a > b) + 0.5 * (a == b)))


def verdict(diff: float, p_holm: float, alpha: float = ALPHA) -> str:
    """``better`` / ``worse`` when the Holm-adjusted p-value is below ``alpha`` (by the sign of the difference),
    ``not resolved`` otherwise, ``too few seeds`` when there is no test."""
    if np.isnan(p_holm):
        return "too few seeds"
    return ("better" if diff > 0 else "worse") if p_holm < alpha else "not resolved"
