import itertools

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from tcmdp.theory.inner import PaddedRows, kl_worst, l1_worst, matrix_game


@st.composite
def rows_and_values(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    R, S = draw(st.integers(1, 6)), draw(st.integers(2, 7))
    P = rng.random((R, S)) * (rng.random((R, S)) < draw(st.sampled_from([0.5, 1.0])))
    P[np.arange(R), rng.integers(0, S, R)] += 0.05
    P /= P.sum(axis=1, keepdims=True)
    v = rng.normal(size=S) * draw(st.sampled_from([0.1, 1.0, 30.0]))
    if draw(st.booleans()):
        v[rng.integers(0, S)] = v.min()  # ties at the minimum
    return P, v


def _solve(problem):
    problem.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    return problem.value


@settings(max_examples=30)
@given(rows_and_values(), st.sampled_from([0.0, 0.05, 0.3, 1.0, 1.9, 2.5]))
def test_l1_inner_problem_agrees_with_cvxpy(data, budget):
    P, v = data
    values, worst = l1_worst(PaddedRows.from_csr(sp.csr_matrix(P)), v, budget)
    W = worst.to_csr().toarray()
    for r, p0 in enumerate(P):
        p = cp.Variable(len(v))
        ref = _solve(cp.Problem(cp.Minimize(v @ p), [cp.norm1(p - p0) <= budget, cp.sum(p) == 1, p >= 0]))
        assert values[r] == pytest.approx(ref, abs=1e-6)
        assert np.abs(W[r] - p0).sum() <= budget + 1e-9 and W[r].min() >= -1e-15
    np.testing.assert_allclose(W @ v, values, atol=1e-12)


@settings(max_examples=30)
@given(rows_and_values(), st.sampled_from([0.01, 0.1, 0.5, 2.0, 10.0]))
def test_kl_inner_problem_agrees_with_cvxpy(data, budget):
    P, v = data
    values, worst = kl_worst(PaddedRows.from_csr(sp.csr_matrix(P)), v, budget)
    W = worst.to_csr().toarray()
    for r, p0 in enumerate(P):
        supp = p0 > 0
        q = cp.Variable(int(supp.sum()))
        ref = _solve(cp.Problem(cp.Minimize(v[supp] @ q), [cp.sum(cp.kl_div(q, p0[supp])) <= budget, cp.sum(q) == 1]))
        assert values[r] == pytest.approx(ref, abs=1e-6)
        kl = np.sum(np.where(W[r] > 0, W[r] * np.log(np.where(W[r] > 0, W[r], 1) / np.where(supp, p0, 1)), 0))
        assert kl <= budget + 1e-9
    np.testing.assert_allclose(W @ v, values, atol=1e-12)


def test_zero_budget_is_the_nominal_expectation():
    P = np.array([[0.2, 0.3, 0.5], [1.0, 0.0, 0.0]])
    v = np.array([3.0, -1.0, 2.0])
    rows = PaddedRows.from_csr(sp.csr_matrix(P))
    for f in (l1_worst, kl_worst):
        np.testing.assert_allclose(f(rows, v, 0.0)[0], P @ v, atol=1e-12)
    with pytest.raises(ValueError, match="budget must be finite and >= 0"):
        l1_worst(rows, v, -0.1)


def _brute_force_game(M):
    """Exact value of max_x min_j (M x)_j by enumerating the LP's vertices (tiny games only)."""
    J, A = M.shape
    best = -np.inf
    # Constraints: t - M_j x <= 0 (J rows), -x_a <= 0 (A rows); equality sum x = 1. A vertex sets A of them tight.
    rows = [np.concatenate([-M[j], [1.0]]) for j in range(J)]
    rows += [np.concatenate([-np.eye(A)[a], [0.0]]) for a in range(A)]
    eq = np.concatenate([np.ones(A), [0.0]])
    for active in itertools.combinations(range(J + A), A):
        lhs = np.array([eq] + [rows[i] for i in active])
        if abs(np.linalg.det(lhs)) < 1e-12:
            continue
        z = np.linalg.solve(lhs, np.concatenate([[1.0], np.zeros(A)]))
        x, t = z[:A], z[A]
        if np.all(x >= -1e-12) and np.all(M @ x >= t - 1e-10):
            best = max(best, t)
    return best


@settings(max_examples=60)
@given(st.integers(1, 4), st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_matrix_game_lp_agrees_with_brute_force(J, A, seed):
    M = np.random.default_rng(seed).normal(size=(J, A)).round(2)
    value, x, y = matrix_game(M)
    assert value == pytest.approx(_brute_force_game(M), abs=1e-9)
    assert np.all(M @ x >= value - 1e-9)  # x guarantees the value against every row
    assert np.all(y @ M <= value + 1e-9)  # y holds every column to the value
    assert x.sum() == pytest.approx(1) and y.sum() == pytest.approx(1)


def test_matching_pennies():
    value, x, y = matrix_game(np.array([[1.0, -1.0], [-1.0, 1.0]]))
    assert value == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(x, [0.5, 0.5], atol=1e-9)
    np.testing.assert_allclose(y, [0.5, 0.5], atol=1e-9)
