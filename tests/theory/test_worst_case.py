import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcmdp import Ball
from tcmdp.theory.formulations import TC, PsiRect
from tcmdp.theory.models import random_factor_mdp, river_swim
from tcmdp.theory.policy_search import best_stacked_policy, best_vanilla_policy
from tcmdp.theory.solvers import solve
from tcmdp.theory.worst_case import start_value, worst_case_oracle, worst_case_stacked, worst_case_vanilla


@settings(max_examples=6)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.34, 0.67]))
def test_psi_rect_le_vanilla_le_stacked_le_oracle(seed, L):
    mdp = random_factor_mdp(np.random.default_rng(seed), 2, 2, 1, 4, gamma=0.8)
    ball = Ball(L)
    rect = start_value(mdp, solve(PsiRect(mdp), tol=1e-10).v)
    oracle = start_value(mdp, solve(TC(mdp, ball), tol=1e-10).v)
    vanilla = best_vanilla_policy(mdp, ball)
    stacked = best_stacked_policy(mdp, ball)
    assert vanilla.method == stacked.method == "brute force"
    assert stacked.evaluated == 2 ** (2 * 2 * 2)
    assert rect <= vanilla.value + 1e-7
    assert vanilla.value <= stacked.value + 1e-7
    assert stacked.value <= oracle + 1e-7


def test_vanilla_worst_case_is_the_oracle_evaluation_of_the_broadcast_policy():
    mdp = random_factor_mdp(np.random.default_rng(1), 4, 3, 2, 3)
    pi = np.random.default_rng(2).dirichlet(np.ones(3), size=4)
    v = worst_case_vanilla(mdp, Ball(0.5), pi, tol=1e-10).v
    w = worst_case_oracle(mdp, Ball(0.5), np.broadcast_to(pi, (mdp.G, 4, 3)), tol=1e-10).v
    np.testing.assert_allclose(v, w, atol=1e-9)
    with pytest.raises(ValueError, match="a vanilla policy must have shape"):
        worst_case_vanilla(mdp, Ball(0.5), np.zeros((mdp.G, 4), dtype=int))


def test_stacked_policy_that_ignores_history_equals_the_vanilla_value():
    mdp = random_factor_mdp(np.random.default_rng(4), 3, 2, 1, 4, gamma=0.85)
    pi = np.array([1, 0, 1])
    vanilla = worst_case_vanilla(mdp, Ball(0.34), pi, tol=1e-10).v
    for timing in ("sa", "s"):
        stacked = worst_case_stacked(
            mdp, Ball(0.34), np.broadcast_to(pi[:, None, None], (3, 3, 2)).copy(), timing, tol=1e-10
        )
        np.testing.assert_allclose(stacked.start, vanilla, atol=1e-8)
        for sp_ in range(3):  # the history does not matter to such a policy
            np.testing.assert_allclose(stacked.v[:, :, sp_, 1], vanilla, atol=1e-8)
    with pytest.raises(ValueError, match="a stacked policy must have shape"):
        worst_case_stacked(mdp, Ball(0.34), pi)


def test_heuristic_search_beyond_brute_force_is_no_worse_than_psi_rect():
    mdp = river_swim(n_states=6, n_psi=6, gamma=0.9)
    ball = Ball(0.2)
    rect = start_value(mdp, solve(PsiRect(mdp), tol=1e-10).v)
    oracle = start_value(mdp, solve(TC(mdp, ball), tol=1e-10).v)
    vanilla = best_vanilla_policy(mdp, ball, max_policies=8)
    assert vanilla.method == "heuristic"
    assert rect - 1e-7 <= vanilla.value <= oracle + 1e-7
    brute = best_vanilla_policy(mdp, ball)
    assert brute.method == "brute force" and vanilla.value <= brute.value + 1e-7
    stacked = best_stacked_policy(mdp, ball, max_policies=8, iters=5)
    assert stacked.method == "heuristic"
    assert vanilla.value - 1e-7 <= stacked.value <= oracle + 1e-7


def test_start_value_aggregations():
    mdp = random_factor_mdp(np.random.default_rng(0), 2, 2, 1, 3)
    v = np.array([[1.0, 3.0], [0.0, 2.0], [4.0, 4.0]])
    assert start_value(mdp, v, "worst") == pytest.approx(1.0)
    assert start_value(mdp, v, "mean") == pytest.approx((2 + 1 + 4) / 3)
    assert start_value(mdp, v, np.array([0, 0, 1.0])) == pytest.approx(4.0)
    assert start_value(mdp, np.array([2.0, 4.0])) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="start_psi must be"):
        start_value(mdp, v, "best")
