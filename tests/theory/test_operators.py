import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from theory_strategies import factor_mdps

from tcmdp import Ball, ParamSpace, neighbours
from tcmdp.theory.formulations import TC, PerPsi, PsiRect, SaRect, covering_l1_budget
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models import random_factor_mdp
from tcmdp.theory.neighbourhood import PsiNeighbourhood
from tcmdp.theory.operators import as_policy, psi_rect, tc, tc_policy
from tcmdp.theory.solvers import MPIConfig, policy_value, safeguarded_mpi, solve, value_iteration

FAST = settings(max_examples=25)


def _sup(x):
    return float(np.max(np.abs(x)))


def _pair(mdp, shape, seed):
    rng = np.random.default_rng(seed)
    scale = 1.0 / (1.0 - mdp.gamma)
    return rng.random(shape) * scale, rng.random(shape) * scale


@FAST
@given(factor_mdps(), st.sampled_from([0.0, 0.3, 0.6, 2.0]), st.sampled_from(["inf", "2"]), st.integers(0, 99))
def test_every_operator_is_a_gamma_contraction(mdp, L, norm, seed):
    policy = np.random.default_rng(seed).integers(0, mdp.A, size=(mdp.G, mdp.S))
    problems = [
        PerPsi(mdp),
        PsiRect(mdp),
        TC(mdp, Ball(L, norm)),
        TC(mdp, Ball(L, norm), policy=policy),
        SaRect(mdp, "l1", 0.3),
        SaRect(mdp, "kl", 0.2),
    ]
    for problem in problems:
        u, w = _pair(mdp, problem.shape, seed)
        tu, _ = problem.backup(u)
        tw, _ = problem.backup(w)
        assert _sup(tu - tw) <= mdp.gamma * _sup(u - w) + 1e-12, problem.name


@settings(max_examples=8)
@given(factor_mdps(max_states=3, max_actions=2, dims=(1,), max_psi=3), st.integers(0, 99))
def test_s_timing_is_a_contraction_between_sa_timing_and_nature_first(mdp, seed):
    nbhd = PsiNeighbourhood(mdp, Ball(0.5))
    u, w = _pair(mdp, (mdp.G, mdp.S), seed)
    tu, _ = tc(mdp, u, nbhd, "s")
    tw, _ = tc(mdp, w, nbhd, "s")
    assert _sup(tu - tw) <= mdp.gamma * _sup(u - w) + 1e-9
    sa, _ = tc(mdp, u, nbhd, "sa")
    W = mdp.q_values(u)
    nature_first = np.array([[W[nbhd.lists[g], s, :].max(axis=1).min() for s in range(mdp.S)] for g in range(mdp.G)])
    assert np.all(sa <= tu + 1e-9) and np.all(tu <= nature_first + 1e-9)


@FAST
@given(factor_mdps(), st.sampled_from([0.3, 0.6]), st.sampled_from(["inf", "2"]))
def test_value_iteration_meets_its_tolerance_and_the_fast_solver_agrees(mdp, L, norm):
    for problem in [TC(mdp, Ball(L, norm)), PsiRect(mdp), SaRect(mdp, "l1", 0.4)]:
        exact = value_iteration(problem, tol=1e-12).v
        vi = value_iteration(problem, tol=1e-5)
        fast = safeguarded_mpi(problem, tol=1e-5, config=MPIConfig(max_inner=20))
        assert vi.converged and fast.converged
        assert _sup(vi.v - exact) <= 1e-5
        assert _sup(fast.v - exact) <= 1e-5
        tv, _ = problem.backup(exact)
        assert _sup(tv - exact) <= 1e-11


def test_fast_solver_is_faster_on_a_high_discount():
    mdp = random_factor_mdp(np.random.default_rng(3), 30, 3, 2, 4, gamma=0.99, density=0.3)
    problem = TC(mdp, Ball(0.34))
    vi = value_iteration(problem, tol=1e-6)
    fast = safeguarded_mpi(problem, tol=1e-6)
    assert fast.backups * 5 < vi.backups
    assert _sup(vi.v - fast.v) <= 2e-6


@FAST
@given(factor_mdps(), st.sampled_from(["inf", "2"]))
def test_limiting_cases_of_design_section_1(mdp, norm):
    per_psi = solve(PerPsi(mdp), tol=1e-10).v
    rect = solve(PsiRect(mdp), tol=1e-10).v
    diam = Ball(1.0, norm).diameter(mdp.space)
    values = {}
    for L in [0.0, 0.2, 0.5, diam, diam + 1]:
        values[L] = solve(TC(mdp, Ball(L, norm)), tol=1e-10).v
    np.testing.assert_allclose(values[0.0], per_psi, atol=1e-8)  # L = 0: nature cannot move
    for L in (diam, diam + 1):  # L >= diam(Psi): psi-rectangular, constant in psi
        np.testing.assert_allclose(values[L], np.broadcast_to(rect, values[L].shape), atol=1e-8)
    radii = sorted(values)
    for small, large in zip(radii, radii[1:]):  # non-increasing in L
        assert np.all(values[large] <= values[small] + 1e-8)
    for v in values.values():  # psi-rect <= TC(L) <= static
        assert np.all(rect[None, :] <= v + 1e-8) and np.all(v <= per_psi + 1e-8)


@FAST
@given(factor_mdps())
def test_covering_l1_budget_is_more_conservative_than_psi_rect(mdp):
    budget = covering_l1_budget(mdp)
    P = np.array([mdp.kernel_at(g) for g in range(mdp.G)])
    g0 = mdp.nominal_index()
    np.testing.assert_allclose(budget, np.abs(P - P[g0]).sum(axis=3).max(axis=0), atol=1e-12)
    if np.ptp(mdp.reward_full, axis=0).max() == 0:
        sa = solve(SaRect(mdp, "l1", budget), tol=1e-10).v
        rect = solve(PsiRect(mdp), tol=1e-10).v
        assert np.all(sa <= rect + 1e-8)


@pytest.mark.parametrize("norm", ["inf", "2"])
@pytest.mark.parametrize("L", [0.0, 0.25, 0.3, 0.55, 2.0])
def test_erosion_equals_brute_force_min_over_tcmdp_neighbours(norm, L):
    space = ParamSpace(["a", "b"], [0.0, 1.0], [1.0, 3.0])
    pts = space.grid((5, 4))
    mdp = ParametricMDP(space, pts, np.ones((20, 1, 1, 1)), np.zeros((1, 1)), 0.5, grid_shape=(5, 4))
    w = np.random.default_rng(0).integers(0, 4, size=(20, 6, 3)).astype(float)  # small integers: ties
    nbhd = PsiNeighbourhood(mdp, Ball(L, norm))
    lists = neighbours(pts, space, Ball(L, norm))
    brute = np.array([w[n].min(axis=0) for n in lists])
    np.testing.assert_array_equal(nbhd.erode(w), brute)
    np.testing.assert_array_equal(nbhd.erode_max(w), brute.max(axis=-1))
    np.testing.assert_array_equal(nbhd.erode_max(w, arg=True), brute.argmax(axis=-1))
    both = nbhd.erode_max(w, arg="both")
    np.testing.assert_array_equal(both[0], brute.max(axis=-1))
    np.testing.assert_array_equal(both[1], brute.argmax(axis=-1))
    assert {nbhd.mode} <= {"separable", "footprint"}
    arg = nbhd.argmin(w, brute)
    for g, n in enumerate(lists):
        assert np.all(np.isin(arg[g], n))
    # Irregular points: the neighbour-list path.
    irregular = ParametricMDP(space, pts[::-1], np.ones((20, 1, 1, 1)), np.zeros((1, 1)), 0.5)
    nb_irr = PsiNeighbourhood(irregular, Ball(L, norm))
    lists = neighbours(pts[::-1], space, Ball(L, norm))
    np.testing.assert_array_equal(nb_irr.erode(w), np.array([w[n].min(axis=0) for n in lists]))


@pytest.mark.parametrize("L", [0.3, 0.55])
def test_natures_argmin_keeps_a_hint_that_attains_the_min_and_searches_elsewhere(L):
    space = ParamSpace(["a", "b"], [0.0, 1.0], [1.0, 3.0])
    mdp = ParametricMDP(space, space.grid((5, 4)), np.ones((20, 1, 1, 1)), np.zeros((1, 1)), 0.5, grid_shape=(5, 4))
    nbhd = PsiNeighbourhood(mdp, Ball(L))
    rng = np.random.default_rng(1)
    w = rng.integers(0, 3, size=(20, 30, 4)).astype(float)  # small integers: many ties
    action = rng.integers(0, 4, size=(20, 30))
    target = nbhd.erode(w)[np.arange(20)[:, None], np.arange(30)[None, :], action]
    plain = nbhd.argmin(w, target, action=action)
    # A valid guess: for each (g, s), some g' in N(g) (a random column of the offsets' table).
    hint = nbhd.shifted[rng.integers(0, nbhd.size, size=(20, 30)), np.arange(20)[:, None]]
    hinted = nbhd.argmin(w, target, action=action, hint=hint)
    attains = w[hint, np.arange(30)[None, :], action] == target
    assert 0 < attains.mean() < 1  # the test exercises both branches
    np.testing.assert_array_equal(hinted[attains], hint[attains])
    np.testing.assert_array_equal(hinted[~attains], plain[~attains])
    np.testing.assert_array_equal(w[hinted, np.arange(30)[None, :], action], target)
    np.testing.assert_array_equal(nbhd.argmin(w, target, action=action, hint=plain), plain)


@FAST
@given(factor_mdps(), st.integers(0, 99))
def test_worst_case_of_policies(mdp, seed):
    ball = Ball(0.5)
    opt = solve(TC(mdp, ball), tol=1e-10)
    oracle_pi = opt.decision.actions
    own = solve(TC(mdp, ball, policy=oracle_pi), tol=1e-10).v
    np.testing.assert_allclose(own, opt.v, atol=1e-8)  # the greedy policy attains the optimum
    rng = np.random.default_rng(seed)
    stochastic = rng.dirichlet(np.ones(mdp.A), size=(mdp.G, mdp.S))
    values = {}
    for timing in ("sa", "s"):
        values[timing] = v = solve(TC(mdp, ball, timing, policy=stochastic), tol=1e-10).v
        tv, _ = tc_policy(mdp, v, PsiNeighbourhood(mdp, ball), stochastic, timing)
        assert _sup(tv - v) <= 1e-9
    assert np.all(values["sa"] <= opt.v + 1e-8)  # no policy beats the optimum
    assert np.all(values["sa"] <= values["s"] + 1e-8)  # nature that sees the action is stronger
    vi = value_iteration(TC(mdp, ball, policy=stochastic), tol=1e-10).v
    fast = safeguarded_mpi(TC(mdp, ball, policy=stochastic), tol=1e-10).v
    assert _sup(vi - fast) <= 2e-10
    # L = 0: nature cannot move, so the worst case is plain policy evaluation at each psi.
    v0 = solve(TC(mdp, Ball(0.0), policy=stochastic), tol=1e-11).v
    np.testing.assert_allclose(v0, policy_value(mdp, stochastic), atol=1e-9)


def test_policy_validation():
    with pytest.raises(ValueError, match=r"outside \[0, 2\)"):
        as_policy(np.array([0, 2, 1]), 1, 3, 2)
    with pytest.raises(ValueError, match=r"policy row \(1,\) is not a distribution"):
        as_policy(np.array([[0.5, 0.5], [0.7, 0.7], [1.0, 0.0]]), 1, 3, 2)
    with pytest.raises(ValueError, match="policy must have shape"):
        as_policy(np.zeros((4, 4)), 1, 3, 2)


def test_psi_rect_picks_the_worst_psi_per_state_action():
    mdp = random_factor_mdp(np.random.default_rng(5), 3, 2, 1, 4)
    v = np.arange(3.0)
    tv, a, g = psi_rect(mdp, v)
    W = mdp.q_values(np.broadcast_to(v, (mdp.G, mdp.S)))
    np.testing.assert_allclose(tv, W.min(axis=0).max(axis=1))
    np.testing.assert_allclose(W[g, np.arange(3), a], tv)


def test_bad_arguments_raise():
    mdp = random_factor_mdp(np.random.default_rng(0), 3, 2, 1, 3)
    with pytest.raises(ValueError, match="timing must be one of"):
        tc(mdp, np.zeros((3, 3)), PsiNeighbourhood(mdp, Ball(0.5)), "x")
    with pytest.raises(ValueError, match="kind must be one of"):
        SaRect(mdp, "tv", 0.1)
    with pytest.raises(ValueError, match=r"tol must be a finite number > 0 \(an error bound it guarantees\), got 0"):
        value_iteration(PerPsi(mdp), tol=0)
    with pytest.raises(ValueError, match="method must be .auto. or one of"):
        solve(PerPsi(mdp), method="lu")
    with pytest.raises(ValueError, match="budget must be a scalar or have shape"):
        SaRect(mdp, "l1", np.zeros(4))
    with pytest.raises(ValueError, match="v must have shape"):
        mdp.q_values(np.zeros(3))


def test_product_of_all_policies_brute_force_agrees_with_psi_rect_optimum():
    # psi-rect with sa timing: the optimum over deterministic pi(s) of the worst case equals the robust value.
    mdp = random_factor_mdp(np.random.default_rng(2), 3, 2, 1, 3, gamma=0.8)
    rect = solve(PsiRect(mdp), tol=1e-11).v
    best = -np.inf
    for actions in itertools.product(range(2), repeat=3):
        v = solve(TC(mdp, Ball(5.0), policy=np.array(actions)), tol=1e-11).v
        best = max(best, float(mdp.start @ v[0]))
    assert best == pytest.approx(float(mdp.start @ rect), abs=1e-8)
