import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from theory_strategies import factor_mdps

from tcmdp import Ball, ParamSpace, neighbours
from tcmdp.theory import ParametricMDP, policy_value, start_value
from tcmdp.theory.lipschitz import (
    MDPSequence,
    lipschitz_constants,
    lipschitz_prime,
    model_sequence,
    random_lipschitz_sequence,
    robust_theorem2_check,
    theorem2_check,
)
from tcmdp.theory.models import machine_replacement, random_factor_mdp, river_swim


@settings(max_examples=30)
@given(
    st.integers(0, 2**31 - 1),
    st.integers(2, 5),
    st.integers(1, 3),
    st.sampled_from([0.5, 0.9, 0.99]),
    st.sampled_from([0.0, 0.01, 0.2, 2.0]),
    st.sampled_from([0.0, 0.01, 0.3]),
)
def test_theorem2_holds_on_random_lipschitz_sequences(seed, S, A, gamma, L_P, L_r):
    rng = np.random.default_rng(seed)
    seq = random_lipschitz_sequence(rng, S, A, gamma, L_P, L_r, horizon=15)
    dP, dr = seq.observed_constants()
    assert dP <= L_P + 1e-12 and dr <= L_r + 1e-12
    check = theorem2_check(seq, rng.integers(0, A, size=S))
    assert check.holds
    assert check.L_prime == pytest.approx(gamma / (1 - gamma) ** 2 * L_P + L_r / (1 - gamma))


@settings(max_examples=20)
@given(factor_mdps(), st.sampled_from([0.0, 0.3, 0.6]), st.integers(0, 99))
def test_theorem2_holds_on_model_sequences_and_constants_are_exact(mdp, L, seed):
    ball = Ball(L)
    L_P, L_r = lipschitz_constants(mdp, ball)
    P = np.array([mdp.kernel_at(g) for g in range(mdp.G)])
    r = np.asarray(mdp.reward_full)
    pairs = [(g, h) for g, n in enumerate(neighbours(mdp.points, mdp.space, ball)) for h in n]
    assert L_P == pytest.approx(max(np.abs(P[g] - P[h]).sum(axis=2).max() for g, h in pairs), abs=1e-12)
    assert L_r == pytest.approx(max(np.abs(r[g] - r[h]).max() for g, h in pairs), abs=1e-12)
    rng = np.random.default_rng(seed)
    seq, path = model_sequence(mdp, ball, 10, rng)
    assert len(path) == 11
    check = theorem2_check(seq, rng.dirichlet(np.ones(mdp.A), size=mdp.S))
    assert check.holds and 0 <= check.tightness <= 1 + 1e-9
    if L == 0:
        assert np.all(check.drift == 0)


def test_machine_replacement_drift_is_visible_and_bounded():
    mdp = machine_replacement(n_states=6, n_psi=4, gamma=0.9)
    seq, path = model_sequence(mdp, Ball(0.34), 30, np.random.default_rng(0))
    check = theorem2_check(seq, np.zeros(6, dtype=int))
    assert check.holds and check.drift.max() > 0


def test_theorem2_inputs_are_validated():
    with pytest.raises(ValueError, match="gamma must satisfy"):
        lipschitz_prime(1.0, 0.1, 0.1)
    with pytest.raises(ValueError, match=r"L_P must lie in \[0, 2\]"):
        random_lipschitz_sequence(np.random.default_rng(0), 2, 2, 0.9, 3.0, 0.0, 3)
    seq = random_lipschitz_sequence(np.random.default_rng(0), 2, 2, 0.9, 0.1, 0.0, 3)
    seq.rewards[2, 1, 0] = 1.5
    with pytest.raises(ValueError, match=r"rewards\[t=2, s=1, a=0\] = 1.5"):
        theorem2_check(seq, np.zeros(2, dtype=int))


def brute_force_robust_objective(mdp, ball, J, horizon):
    """``min J`` over the endpoints of every time-constrained path ``g0 -> g1 -> ... -> gt``, enumerated."""
    nbrs = neighbours(mdp.points, mdp.space, ball)
    out = np.empty((horizon + 1, mdp.G))
    for g0 in range(mdp.G):
        paths = [(g0,)]
        out[0, g0] = J[g0]
        for t in range(1, horizon + 1):
            paths = [p + (int(h),) for p in paths for h in nbrs[p[-1]]]
            out[t, g0] = min(J[p[-1]] for p in paths)
    return out


@settings(max_examples=25)
@given(factor_mdps(max_states=3, max_actions=2, max_psi=3), st.sampled_from([0.0, 0.3, 0.6, 1.0]), st.integers(0, 99))
def test_robust_theorem2_holds_with_exact_worst_sequences(mdp, L, seed):
    ball = Ball(L)
    pi = np.random.default_rng(seed).dirichlet(np.ones(mdp.A), size=mdp.S)
    check = robust_theorem2_check(mdp, ball, pi, horizon=3)
    assert check.holds and 0 <= check.tightness <= 1 + 1e-9
    L_P, L_r = lipschitz_constants(mdp, ball)
    assert check.L_prime == pytest.approx(lipschitz_prime(mdp.gamma, L_P, L_r))
    # The kernel's share of L' is attainable only halfway: a one-step change moves J by at most
    # L_r / (1 - gamma) + gamma L_P span(v) / (2 (1 - gamma)), and span(v) <= 1 / (1 - gamma).
    assert check.drift[0] <= lipschitz_prime(mdp.gamma, L_P / 2, L_r) + check.tol
    J = policy_value(mdp, pi) @ mdp.start
    # J^R is the min over every time-constrained sequence from psi_t0, enumerated here path by path.
    assert np.allclose(check.J_R, brute_force_robust_objective(mdp, ball, J, 3), rtol=0, atol=1e-12)
    assert np.all(np.diff(check.J_R, axis=0) <= 0)  # nature may stay, so the worst case only grows
    nbrs = neighbours(mdp.points, mdp.space, ball)
    for g0 in range(mdp.G):
        path = check.worst_sequence(3, g0)
        assert path[0] == g0 and all(b in nbrs[a] for a, b in itertools.pairwise(path))
        assert J[path[-1]] == check.J_R[3, g0]
    if L == 0:
        assert np.all(check.drift == 0)


def test_robust_theorem2_fails_when_the_constant_is_too_small():
    mdp = machine_replacement(n_states=6, n_psi=4, gamma=0.9)
    ball = Ball(0.34)
    check = robust_theorem2_check(mdp, ball, np.zeros(6, dtype=int), horizon=5)
    assert check.holds and check.drift.max() > 0
    # The smallest constant that passes is tightness * L' (the drift per step where it is steepest).
    smallest = check.tightness * check.L_prime
    assert robust_theorem2_check(mdp, ball, np.zeros(6, dtype=int), 5, L_prime=smallest).holds
    too_small = robust_theorem2_check(mdp, ball, np.zeros(6, dtype=int), 5, L_prime=0.9 * smallest)
    assert not too_small.holds
    assert too_small.tightness == pytest.approx(1 / 0.9)


def test_robust_theorem2_is_attained_when_only_rewards_move():
    rng = np.random.default_rng(3)
    space = ParamSpace(["a", "b"], [0.0, 0.0], [1.0, 1.0])
    kernel = np.broadcast_to(rng.dirichlet(np.ones(3), size=(3, 2)), (9, 3, 2, 3)).copy()
    # Every reward rises by 0.05 per grid step along the first psi axis, so L_r = 0.05 and L_P = 0.
    steps = space.grid((3, 3))[:, 0] * 2
    reward = 0.4 * rng.random((3, 2))[None] + 0.05 * steps[:, None, None]
    mdp = ParametricMDP.on_grid(space, (3, 3), kernel, reward, gamma=0.8)
    check = robust_theorem2_check(mdp, Ball(0.5), rng.integers(0, 2, size=3), horizon=3)
    assert lipschitz_constants(mdp, Ball(0.5)) == pytest.approx((0.0, 0.05))
    assert check.tightness == pytest.approx(1.0)
    gap, t1, g0 = check.tightest
    assert gap == 1 and t1 == 0 and steps[g0] > 0  # one step down the reward slope, from a start above its foot
    # After two steps nature has walked the whole slope down; J^R stops moving, so longer gaps are looser.
    assert check.ratio[-1] == pytest.approx(2 / 3)


def test_robust_objective_reaches_the_static_worst_case_and_matches_the_sequence_check():
    mdp = river_swim(n_states=5, n_psi=5, gamma=0.9)
    ball, pi = Ball(0.25), np.ones(5, dtype=int)
    check = robust_theorem2_check(mdp, ball, pi, horizon=4)
    static = start_value(mdp, policy_value(mdp, pi), "worst")
    assert np.allclose(check.J_R[4], static)  # four steps reach every current from any start
    g0 = int(np.argmax(check.J_R[0]))
    path = check.worst_sequence(4, g0)
    L_P, L_r = lipschitz_constants(mdp, ball)
    seq = MDPSequence(np.array([mdp.kernel_at(g) for g in path]), mdp.reward_full[path], mdp.gamma, mdp.start, L_P, L_r)
    along = theorem2_check(seq, pi)
    assert along.holds and along.J[-1] == pytest.approx(check.J_R[4, g0])
    assert along.J[0] - along.J[-1] == pytest.approx(check.J_R[0, g0] - check.J_R[4, g0])


def test_robust_theorem2_inputs_are_validated():
    mdp = random_factor_mdp(np.random.default_rng(0), 3, 2, 1, 3)
    with pytest.raises(ValueError, match="one vanilla policy on two MDPs"):
        robust_theorem2_check(mdp, Ball(0.5), np.zeros((mdp.G, 3), dtype=int), 2)
    with pytest.raises(ValueError, match="horizon must be an integer >= 1"):
        robust_theorem2_check(mdp, Ball(0.5), np.zeros(3, dtype=int), 0)
    with pytest.raises(ValueError, match="L_prime must be >= 0"):
        robust_theorem2_check(mdp, Ball(0.5), np.zeros(3, dtype=int), 2, L_prime=-1.0)
    check = robust_theorem2_check(mdp, Ball(0.5), np.zeros(3, dtype=int), 2)
    with pytest.raises(ValueError, match=r"t must be an integer in \[0, 2\]"):
        check.worst_sequence(3, 0)
    with pytest.raises(ValueError, match=r"g0 must be a grid index in \[0, 3\)"):
        check.worst_sequence(1, 3)
    shifted = ParametricMDP(mdp.space, mdp.points, mdp.kernel, mdp.reward + 1.0, mdp.gamma, grid_shape=(3,))
    with pytest.raises(ValueError, match="Theorem 2 needs rewards in"):
        robust_theorem2_check(shifted, Ball(0.5), np.zeros(3, dtype=int), 2)
