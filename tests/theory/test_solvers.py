"""Robust policy iteration against value iteration and brute force, its guarantee, and the bounds of every solve."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from hypothesis import given, settings
from hypothesis import strategies as st
from theory_strategies import factor_mdps

from tcmdp import Ball
from tcmdp.theory.formulations import TC, PerPsi, PsiRect, SaRect
from tcmdp.theory.models import PendulumConfig, make_pendulum, random_factor_mdp
from tcmdp.theory.solvers import (
    ChainSolver,
    MPIConfig,
    PIConfig,
    auto_method,
    bicgstab_sup,
    iteration_cap,
    policy_iteration,
    safeguarded_mpi,
    solve,
    tol_floor,
    value_iteration,
)


def _sup(x):
    return float(np.max(np.abs(x)))


@settings(max_examples=8, deadline=None)
@given(factor_mdps(), st.sampled_from([0.3, 0.6]), st.sampled_from(["sa", "s"]))
def test_policy_iteration_meets_its_tolerance_on_every_formulation(mdp, L, timing):
    problems = [TC(mdp, Ball(L), timing), PsiRect(mdp), PerPsi(mdp), SaRect(mdp, "l1", 0.4), SaRect(mdp, "kl", 0.2)]
    problems.append(TC(mdp, Ball(L), policy=np.zeros((mdp.G, mdp.S), dtype=int)))
    for problem in problems:
        exact = value_iteration(problem, tol=1e-11).v
        res = policy_iteration(problem, tol=1e-6)
        assert res.converged and res.error_bound <= 1e-6
        assert _sup(res.v - exact) <= 1e-6
        tv, _ = problem.backup(res.v)  # the guarantee itself: ||v - v*|| <= ||T v - v|| / (1 - gamma)
        assert _sup(tv - res.v) / (1 - mdp.gamma) <= 1e-6 + 1e-9


def test_policy_iteration_agrees_with_brute_force_over_agent_policies():
    # The TC optimum is the best deterministic oracle policy's worst case (sa timing): enumerate them all.
    mdp = random_factor_mdp(np.random.default_rng(5), 2, 2, 1, 2, gamma=0.8)
    ball = Ball(1.0)
    best = np.full((mdp.G, mdp.S), -np.inf)
    for actions in itertools.product(range(mdp.A), repeat=mdp.G * mdp.S):
        pi = np.array(actions).reshape(mdp.G, mdp.S)
        best = np.maximum(best, value_iteration(TC(mdp, ball, policy=pi), tol=1e-11).v)
    res = policy_iteration(TC(mdp, ball), tol=1e-9)
    assert _sup(res.v - best) <= 1e-9


def test_policy_iteration_needs_far_fewer_backups_at_a_high_discount():
    mdp = random_factor_mdp(np.random.default_rng(3), 30, 3, 2, 4, gamma=0.999, density=0.3)
    problem = TC(mdp, Ball(0.34))
    vi = value_iteration(problem, tol=1e-6)
    pi = policy_iteration(problem, tol=1e-6)
    assert pi.converged and pi.backups * 100 < vi.backups
    assert _sup(vi.v - pi.v) <= 2e-6


def test_solve_picks_policy_iteration_at_a_high_discount_and_mpi_below():
    high = random_factor_mdp(np.random.default_rng(1), 4, 2, 1, 3, gamma=0.999)
    assert solve(TC(high, Ball(0.5)), tol=1e-6).evaluations > 0
    low = random_factor_mdp(np.random.default_rng(1), 4, 2, 1, 3, gamma=0.9)
    res = solve(TC(low, Ball(0.5)), tol=1e-8)
    assert res.evaluations == 0 and res.inner_sweeps > 0
    # A chain too large for a sparse LU goes to MPI whatever gamma (BiCGSTAB's iterations grow with 1/(1-gamma)).
    big = make_pendulum(PendulumConfig(21, 21, 3, 7, gamma=0.999))
    assert big.G * big.S >= PIConfig.direct_below
    assert auto_method(TC(big, Ball(0.5))) == "mpi" and auto_method(TC(high, Ball(0.5))) == "pi"
    # A small chain over many psi points too: nature's moves couple the psi layers and its LU fills in.
    many_psi = make_pendulum(PendulumConfig(11, 11, 3, 11, gamma=0.999))
    assert many_psi.G * many_psi.S < PIConfig.direct_below and many_psi.G > 25
    assert auto_method(TC(many_psi, Ball(0.1))) == "mpi"
    # A config given to solve sets what an LU-sized chain is.
    assert auto_method(TC(high, Ball(0.5)), PIConfig(direct_below=2)) == "mpi"
    wide = make_pendulum(PendulumConfig(31, 31, 3, 5, gamma=0.999))  # 25 psi points, 24,025 unknowns
    assert auto_method(TC(wide, Ball(0.5))) == "mpi"
    assert auto_method(TC(wide, Ball(0.5)), PIConfig(direct_below=10**6)) == "pi"


def test_a_tolerance_below_what_float64_certifies_is_refused_with_the_reason():
    # Before the floor, tol=1e-12 spun for ever in the sa-rect KL solve at gamma 0.99.
    mdp = random_factor_mdp(np.random.default_rng(0), 5, 2, 1, 3, gamma=0.99)
    problem = SaRect(mdp, "kl", 0.05)
    assert 1e-12 < tol_floor(problem) < 1e-9
    for solver in (value_iteration, safeguarded_mpi, policy_iteration):
        with pytest.raises(ValueError, match="below what float64 can certify .* use tol >= "):
            solver(problem, tol=1e-12)
    assert value_iteration(problem, tol=10 * tol_floor(problem)).converged


@pytest.mark.parametrize("solver", [value_iteration, safeguarded_mpi, policy_iteration, solve])
def test_gamma_zero_is_solved_exactly_by_one_backup(solver):
    # At gamma 0, T v does not depend on v: v* is the best robust one-step reward, reached by the first backup.
    mdp = random_factor_mdp(np.random.default_rng(3), 5, 2, 1, 3, gamma=0.0)
    for problem in (TC(mdp, Ball(0.5)), TC(mdp, Ball(0.5), "s"), PsiRect(mdp), PerPsi(mdp), SaRect(mdp, "kl", 0.2)):
        res = solver(problem, tol=1e-9)
        best, _ = problem.backup(np.zeros(problem.shape))
        assert res.converged and res.error_bound == 0 and res.backups == 1
        np.testing.assert_array_equal(res.v, best)
        np.testing.assert_array_equal(problem.backup(res.v)[0], res.v)  # the fixed point itself


@pytest.mark.parametrize("tol", [0.0, -1.0, float("inf"), float("-inf"), float("nan"), None])
def test_a_tolerance_that_guarantees_nothing_is_refused_by_every_solver(tol):
    problem = TC(random_factor_mdp(np.random.default_rng(0), 4, 2, 1, 3, gamma=0.9), Ball(0.5))
    for solver in (value_iteration, safeguarded_mpi, policy_iteration):
        with pytest.raises(ValueError, match="tol must be a finite number > 0"):
            solver(problem, tol=tol)


@pytest.mark.parametrize("tol", [10.5, 1e300])
def test_a_tolerance_at_the_values_whole_range_is_refused_by_every_solver(tol):
    # At gamma 0.9 with rewards in [0, 1] every value lies in [0, 10]: a tol above 10 would accept any answer.
    problem = TC(random_factor_mdp(np.random.default_rng(0), 4, 2, 1, 3, gamma=0.9), Ball(0.5))
    for solver in (value_iteration, safeguarded_mpi, policy_iteration, solve):
        with pytest.raises(ValueError, match="at or above the values' whole range .* use tol < 10"):
            solver(problem, tol=tol)
    assert value_iteration(problem, tol=9.9).converged  # just below it, the bound still means something


def test_every_solve_stops_at_its_iteration_cap():
    mdp = random_factor_mdp(np.random.default_rng(0), 5, 2, 1, 3, gamma=0.99)
    problem = TC(mdp, Ball(0.5))
    capped = value_iteration(problem, tol=1e-8, max_iter=5)
    assert capped.iterations == 5 and not capped.converged
    full = value_iteration(problem, tol=1e-8)
    tv, _ = problem.backup(np.full(problem.shape, mdp.reward.min() / (1 - mdp.gamma)))
    cap = iteration_cap(mdp.gamma, 1e-8, _sup(tv - mdp.reward.min() / (1 - mdp.gamma)))
    assert full.converged and full.iterations <= cap


def test_clean_errors_for_grid_indices_value_shapes_and_complex_kernels():
    from tcmdp.theory.lipschitz import model_sequence
    from tcmdp.theory.mdp import ParametricMDP
    from tcmdp.theory.worst_case import start_value

    mdp = random_factor_mdp(np.random.default_rng(0), 3, 2, 1, 3, gamma=0.9)
    with pytest.raises(ValueError, match=r"g must be a grid index in \[0, 3\), got 99"):
        SaRect(mdp, "l1", 0.1, g=99)
    with pytest.raises(ValueError, match=r"g0 must be a grid index in \[0, 3\), got 99"):
        model_sequence(mdp, Ball(0.5), 3, np.random.default_rng(0), g0=99)
    with pytest.raises(ValueError, match=r"v must have shape \(3,\) or \(3, 3\), got \(4,\)"):
        start_value(mdp, np.zeros(4))
    kernel = mdp.kernel.astype(complex)
    with pytest.raises(ValueError, match="kernel must be real"):
        ParametricMDP(mdp.space, mdp.points, kernel, mdp.reward, mdp.gamma)


def test_sa_rect_covering_bound_needs_psi_independent_rewards():
    mdp = random_factor_mdp(np.random.default_rng(0), 3, 2, 1, 3, gamma=0.9)
    from tcmdp.theory.formulations import covering_l1_budget

    sa = mdp.start @ solve(SaRect(mdp, "l1", covering_l1_budget(mdp)), tol=1e-9).v
    rect = mdp.start @ solve(PsiRect(mdp), tol=1e-9).v
    assert sa > rect + 1  # psi-dependent rewards: the documented exception (7.20 against 5.68)


def _random_chain(n, seed=0):
    rng = np.random.default_rng(seed)
    cols = rng.integers(0, n, size=(n, 4))
    P = sp.csr_matrix((rng.dirichlet(np.ones(4), size=n).ravel(), cols.ravel(), np.arange(0, 4 * n + 1, 4)), (n, n))
    return rng.normal(size=n), P


def test_chain_solver_krylov_meets_its_sup_norm_residual_and_agrees_with_a_direct_solve():
    r, P = _random_chain(3000)
    chain = ChainSolver(0.99, 3000, direct_below=0)
    x = chain.solve(r, P, np.zeros(3000), atol=1e-9)
    M = chain.matrix(P)
    assert _sup(M @ x - r) <= 1e-9
    assert _sup(x - spla.spsolve(M.tocsc(), r)) <= 1e-9 / (1 - 0.99)
    assert chain.work["krylov_iterations"] > 0 and chain.work["factorisations"] == 0
    # A warm start at the answer costs no iteration.
    before = chain.work["krylov_iterations"]
    chain.solve(r, P, x, atol=1e-9)
    assert chain.work["krylov_iterations"] == before and chain.work["evaluations"] == 2


def test_bicgstab_sup_stops_on_the_true_sup_norm_residual_and_leaves_its_start_alone():
    r, P = _random_chain(3000, seed=3)
    M = ChainSolver(0.99, 3000).matrix(P)
    x0 = np.zeros(3000)
    x, steps, residual = bicgstab_sup(M, r, x0, 1e-8, 500)
    assert 0 < steps < 500 and residual == pytest.approx(_sup(r - M @ x), rel=0, abs=0)
    assert residual <= 1e-8 and not np.any(x0)


def test_bicgstab_sup_stops_at_round_off_instead_of_running_out_its_steps():
    # A target below float64's round-off: the recursive residual goes on falling, the true one cannot. The solver
    # must notice (its restarts stop helping) and return its best iterate long before max_iter.
    r, P = _random_chain(3000, seed=4)
    M = ChainSolver(0.999, 3000).matrix(P)
    x, steps, residual = bicgstab_sup(M, 1e3 * r, np.zeros(3000), 1e-30, 4000)
    assert steps < 1000 and residual > 1e-30
    assert residual == _sup(1e3 * r - M @ x) and residual <= 1e-9


def test_chain_solver_falls_back_to_a_sparse_lu_when_bicgstab_falls_short():
    r, P = _random_chain(3000, seed=1)
    chain = ChainSolver(0.99, 3000, direct_below=0, max_iter=1)
    x = chain.solve(r, P, np.zeros(3000), atol=1e-12)
    assert chain.work["factorisations"] == 1
    assert _sup(chain.matrix(P) @ x - r) <= 1e-10


def test_chain_solver_without_its_fallback_returns_bicgstabs_last_iterate():
    r, P = _random_chain(3000, seed=1)
    chain = ChainSolver(0.99, 3000, direct_below=0, max_iter=3, direct_fallback=False)
    x = chain.solve(r, P, np.zeros(3000), atol=1e-12)
    assert chain.work["factorisations"] == 0 and chain.work["krylov_iterations"] == 3
    assert np.all(np.isfinite(x)) and _sup(chain.matrix(P) @ x - r) < _sup(r)


def test_mpi_solves_the_settled_chain_by_krylov_and_keeps_its_tolerance():
    problem = TC(make_pendulum(PendulumConfig(15, 15, 5, 3, gamma=0.99)), Ball(0.5))
    exact = value_iteration(problem, tol=1e-9).v
    tail = safeguarded_mpi(problem, tol=1e-6)
    sweeps_only = safeguarded_mpi(problem, tol=1e-6, config=MPIConfig(krylov_after=None))
    assert tail.krylov_iterations > 0 and tail.evaluations > 0 and sweeps_only.krylov_iterations == 0
    assert tail.inner_sweeps < sweeps_only.inner_sweeps
    for res in (tail, sweeps_only):
        assert res.converged and _sup(res.v - exact) <= 1e-6


def test_policy_iteration_with_krylov_evaluations_meets_its_tolerance():
    mdp = random_factor_mdp(np.random.default_rng(2), 40, 3, 2, 4, gamma=0.99, density=0.3)
    problem = TC(mdp, Ball(0.34))
    exact = value_iteration(problem, tol=1e-10).v
    res = policy_iteration(problem, tol=1e-6, config=PIConfig(direct_below=0))
    assert res.converged and res.krylov_iterations > 0
    assert _sup(res.v - exact) <= 1e-6
