"""tcmdp.deep.report.stats: t intervals, Welch's test, Holm's adjustment, the probability of improvement."""

from __future__ import annotations

import numpy as np
import pytest

from tcmdp.deep.report import stats


def test_intervals_by_hand():
    # Welch: s^2 = 2.5 on both sides, se = sqrt(0.5 + 0.5) = 1, nu = 1 / (2 * 0.5^2 / 4) = 8, t_{0.975, 8} = 2.306.
    diff, low, high = stats.difference_ci(np.arange(5.0), np.arange(5.0) + 10)
    assert diff == -10.0 and (low, high) == pytest.approx((-10 - 2.306004, -10 + 2.306004))
    assert stats.difference_ci([1.0, 1.0, 1.0], [0.0, 0.0]) == (1.0, 1.0, 1.0)  # no spread
    assert np.isnan(stats.difference_ci([1.0], [0.0, 2.0])[1])  # one seed: no interval
    # Student t: mean 2, s = 1, n = 3, t_{0.975, 2} = 4.303.
    mean, low, high = stats.mean_ci([1.0, 2.0, 3.0])
    assert mean == 2.0 and (low, high) == pytest.approx((2 - 4.302653 / np.sqrt(3), 2 + 4.302653 / np.sqrt(3)))
    with pytest.raises(ValueError, match="scores on both sides, got 0 and 2"):
        stats.difference_ci([], [1.0, 2.0])
    verdicts = [stats.verdict(*x) for x in ((5.0, 0.01), (-5.0, 0.01), (5.0, 0.2), (5.0, np.nan))]
    assert verdicts == ["better", "worse", "not resolved", "too few seeds"]


def test_holm_by_hand_and_against_bonferroni():
    # Sorted 0.01, 0.03, 0.04 times 3, 2, 1: 0.03, 0.06, 0.04 -> running max 0.03, 0.06, 0.06.
    np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    adjusted = stats.holm([0.2, np.nan, 0.01])
    assert np.isnan(adjusted[1]) and adjusted.tolist()[::2] == pytest.approx([0.2, 0.02])  # m = 2
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = rng.uniform(0, 0.2, size=6)
        h = stats.holm(p)
        assert np.all(h >= p) and np.all(h <= np.minimum(1, 6 * p) + 1e-12)  # between raw and Bonferroni
        assert np.all(np.diff(h[np.argsort(p)]) >= 0)  # monotone in p


def test_welch_p_and_probability_of_improvement():
    a, b = [1.0, 2.0, 3.0, 4.0], [2.0, 3.0, 4.0, 5.0, 6.0]
    from scipy import stats as scipy_stats

    assert stats.welch_p(a, b) == pytest.approx(scipy_stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert np.isnan(stats.welch_p([1.0], b)) and stats.welch_p([1.0, 1.0], [0.0, 0.0]) == 0.0
    # Pairs (x, y): x > y in 3 of 20 ((3, 2), (4, 2), (4, 3)), ties in 3 ((2, 2), (3, 3), (4, 4)): (3 + 1.5) / 20.
    assert stats.probability_of_improvement(a, b) == pytest.approx(4.5 / 20)
    assert stats.probability_of_improvement(b, a) == pytest.approx(1 - 4.5 / 20)
