import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from rliable import library as rliable_library
from rliable import metrics as rliable_metrics

from tcmdp.deep.report.scores import iqm, normalized_score, stratified_bootstrap_ci


def test_normalized_score_by_hand():
    # TD3 = 100, M2TD3 = 300: 0 at TD3, 1 at M2TD3, 2.5 at 600, -0.5 at 0.
    np.testing.assert_allclose(normalized_score([100, 300, 600, 0], 100, 300), [0, 1, 2.5, -0.5])
    # A worse M2TD3 still gives |.| in the denominator: -1 at M2TD3.
    assert normalized_score(50, 100, 50) == pytest.approx(-1.0)


def test_normalized_score_undefined_when_references_coincide():
    with pytest.raises(ValueError, match="v_TD3=5.0 and v_M2TD3=5.0"):
        normalized_score(1, 5.0, 5.0)


def test_iqm_by_hand():
    # 8 values: drop two from each end, mean of 3, 4, 5, 6.
    assert iqm([1, 2, 3, 4, 5, 6, 7, 100]) == pytest.approx(4.5)
    # 10 values: floor(2.5) = 2 cut from each end -> mean of 3..8.
    assert iqm(np.arange(1, 11)) == pytest.approx(5.5)
    assert iqm([7.0]) == 7.0
    with pytest.raises(ValueError, match="at least one value"):
        iqm([])


def test_iqm_ignores_outliers_where_the_mean_does_not():
    x = np.array([1.0, 1.1, 0.9, 1.0, 50.0, -50.0, 1.05, 0.95])
    assert iqm(x) == pytest.approx(1.0, abs=0.06)


def test_bootstrap_interval_is_seeded_and_narrows_with_more_runs():
    rng = np.random.default_rng(0)
    scores = rng.normal(1.0, 0.3, size=(10, 5))
    est, lo, hi = stratified_bootstrap_ci(scores, n_boot=500, seed=1)
    assert est == pytest.approx(iqm(scores))
    assert (est, lo, hi) == stratified_bootstrap_ci(scores, n_boot=500, seed=1)
    assert (est, lo, hi) != stratified_bootstrap_ci(scores, n_boot=500, seed=2)
    more = rng.normal(1.0, 0.3, size=(40, 5))
    _, lo4, hi4 = stratified_bootstrap_ci(more, n_boot=500, seed=1)
    assert 1.6 < (hi - lo) / (hi4 - lo4) < 2.5  # width ~ 1/sqrt(runs): 4x the runs, half the width
    _, lo50, hi50 = stratified_bootstrap_ci(scores, n_boot=500, seed=1, confidence=0.5)
    assert lo < lo50 < hi50 < hi


def test_bootstrap_interval_covers_the_true_iqm_about_as_often_as_its_confidence():
    # 30 data sets of 10 runs x 5 tasks from N(1, 0.3^2), whose IQM is 1 (symmetric): a 95% interval covers 1 in
    # about 28 of them, a 50% one in about 15; an interval too narrow or unbounded would not.
    coverage = {}
    for confidence in (0.95, 0.5):
        rng = np.random.default_rng(0)
        hits = 0
        for trial in range(30):
            _, lo, hi = stratified_bootstrap_ci(
                rng.normal(1.0, 0.3, (10, 5)), n_boot=100, seed=trial, confidence=confidence
            )
            hits += lo <= 1.0 <= hi
        coverage[confidence] = hits
    assert 26 <= coverage[0.95] <= 29 and 9 <= coverage[0.5] <= 21, coverage


def test_bootstrap_rejects_a_bad_resample_count():
    with pytest.raises(ValueError, match="n_boot must be a positive integer, got 0"):
        stratified_bootstrap_ci(np.ones((3, 2)), n_boot=0)


def test_bootstrap_of_constant_scores_is_a_point():
    assert stratified_bootstrap_ci([np.full(3, 2.0), np.full(5, 2.0)], n_boot=50) == (2.0, 2.0, 2.0)


def test_bootstrap_keeps_tasks_separate():
    # Task 0 always 0, task 1 always 10 with 3 and 1 runs: every resample has three 0s and one 10.
    est, lo, hi = stratified_bootstrap_ci([np.zeros(3), np.array([10.0])], statistic=np.mean, n_boot=100)
    assert est == lo == hi == pytest.approx(2.5)


# Against rliable (Agarwal et al. 2021), the field's implementation (in the dev extra), on the same scores.


@given(
    arrays(
        np.float64,
        st.tuples(st.integers(1, 12), st.integers(1, 6)),
        elements=st.floats(-1e3, 1e3, allow_nan=False),
    )
)
def test_iqm_equals_rliable_aggregate_iqm(scores):
    assert iqm(scores) == pytest.approx(rliable_metrics.aggregate_iqm(scores), rel=1e-12, abs=1e-9)


@pytest.mark.filterwarnings("ignore:random_state is deprecated:FutureWarning")
@pytest.mark.parametrize("statistic_name", ["iqm", "mean"])
def test_stratified_bootstrap_interval_matches_rliable(statistic_name):
    # Three tasks on different scales, so that resampling across tasks (not stratified) would give another
    # interval. Both bootstraps are Monte Carlo with different streams: 5,000 resamples each put the
    # endpoints' sampling error near 0.04 bootstrap standard deviations, the tolerance is 0.2 of them.
    rng = np.random.default_rng(3)
    scores = np.stack([rng.normal(0.0, 1.0, 10), rng.normal(5.0, 0.5, 10), rng.gamma(2.0, 2.0, 10)], axis=1)
    ours_stat = iqm if statistic_name == "iqm" else np.mean
    theirs_stat = rliable_metrics.aggregate_iqm if statistic_name == "iqm" else rliable_metrics.aggregate_mean
    est, lo, hi = stratified_bootstrap_ci(scores, ours_stat, n_boot=5000, seed=0)
    point, interval = rliable_library.get_interval_estimates(
        {"m": scores}, lambda x: np.array([theirs_stat(x)]), reps=5000, random_state=np.random.RandomState(0)
    )
    assert est == pytest.approx(point["m"][0], rel=1e-12)
    sd = (hi - lo) / (2 * 1.96)
    assert lo == pytest.approx(interval["m"][0, 0], abs=0.2 * sd)
    assert hi == pytest.approx(interval["m"][1, 0], abs=0.2 * sd)
    unstratified = np.percentile(
        [ours_stat(rng.choice(scores.ravel(), scores.size), axis=None) for _ in range(2000)], [2.5, 97.5]
    )
    assert abs(unstratified[0] - lo) > 0.5 * sd or abs(unstratified[1] - hi) > 0.5 * sd


def test_default_resample_count_is_rliables():
    import inspect

    assert inspect.signature(stratified_bootstrap_ci).parameters["n_boot"].default == 50_000
    assert inspect.signature(rliable_library.get_interval_estimates).parameters["reps"].default == 50_000


def test_bootstrap_rejects_a_statistic_without_an_axis():
    with pytest.raises(ValueError, match="one value per row"):
        stratified_bootstrap_ci(np.ones((3, 2)), lambda x, axis=None: 1.0, n_boot=10)
