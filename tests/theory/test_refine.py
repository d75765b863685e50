"""Grid refinement: a lower solution from any guess, and a refined solve that meets the same tolerance."""

from dataclasses import replace

import numpy as np
import pytest

from tcmdp import Ball
from tcmdp.theory.formulations import TC, PsiRect
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.models import PendulumConfig, make_pendulum, random_factor_mdp
from tcmdp.theory.models.pendulum import coarser_config, upsample_value
from tcmdp.theory.solvers import lower_solution, safeguarded_mpi, solve
from tcmdp.theory.solvers.refine import coarsening_of, coarser


def test_lower_solution_is_below_its_backup_whatever_the_guess():
    mdp = random_factor_mdp(np.random.default_rng(0), 6, 3, 2, 3, gamma=0.95)
    problem = TC(mdp, Ball(0.5))
    guess = np.random.default_rng(1).normal(scale=10.0, size=problem.shape)
    v = lower_solution(problem, guess)
    tv, _ = problem.backup(v)
    assert np.all(tv >= v - 1e-9)
    assert np.ptp(guess - v) < 1e-12  # a constant shift


def test_solve_refines_a_pendulum_and_meets_the_tolerance_of_a_direct_solve_in_fewer_backups():
    problem = TC(make_pendulum(PendulumConfig(21, 21, 5, 3, gamma=0.99)), Ball(0.5))
    direct = safeguarded_mpi(problem, tol=1e-6)
    refined = solve(problem, tol=1e-6)
    assert refined.converged and refined.error_bound <= 1e-6
    assert [level.v.shape for level in refined.levels] == [(9, 11 * 11)]
    assert np.abs(refined.v - direct.v).max() <= 2e-6
    assert refined.backups < direct.backups
    assert solve(problem, tol=1e-6, v0=direct.v).levels == []  # a start of the caller's: no cascade


def test_coarser_halves_the_pendulum_grid_down_to_eleven_points_and_only_for_the_optimal_tc_operator():
    mdp = make_pendulum(PendulumConfig(41, 21, 3, 3, gamma=0.9))
    problem = TC(mdp, Ball(0.5), timing="s")
    coarse = coarser(problem)
    assert coarse.mdp.info["config"] == PendulumConfig(21, 11, 3, 3, gamma=0.9)
    assert coarse.nbhd is problem.nbhd and coarse.timing == "s"
    assert coarser(coarse) is None and coarse.mdp.coarsening is None  # 11 speeds would become 6
    assert coarser_config(PendulumConfig(21, 11, 3, 3, gamma=0.9)) is None
    assert coarser_config(mdp.info["config"]) == coarse.mdp.info["config"]
    assert coarser(PsiRect(mdp)) is None and coarsening_of(PsiRect(mdp)) is None
    assert coarsening_of(problem) is mdp.coarsening
    assert coarser(TC(mdp, Ball(0.5), policy=np.zeros(mdp.S, dtype=int))) is None
    factor = random_factor_mdp(np.random.default_rng(0), 6, 3, 2, 3, gamma=0.9)
    assert factor.coarsening is None and coarser(TC(factor, Ball(0.5))) is None


def test_a_model_refines_through_the_coarsening_it_offers():
    mdp = make_pendulum(PendulumConfig(21, 21, 5, 3, gamma=0.99))
    calls = []

    def upsample(coarse, v, fine):
        calls.append((coarse.S, fine.S))
        return mdp.coarsening.upsample(coarse, v, fine)

    offered = replace(mdp.coarsening, upsample=upsample)
    same = ParametricMDP(mdp.space, mdp.points, mdp.kernel, mdp.reward, mdp.gamma, mdp.start, mdp.grid_shape, mdp.info)
    assert same.coarsening is None and solve(TC(same, Ball(0.5)), tol=1e-6).levels == []
    same.coarsening = offered
    refined = solve(TC(same, Ball(0.5)), tol=1e-6)
    direct = safeguarded_mpi(TC(mdp, Ball(0.5)), tol=1e-6)
    assert calls == [(11 * 11, 21 * 21)] and [level.v.shape for level in refined.levels] == [(9, 11 * 11)]
    assert refined.converged and np.abs(refined.v - direct.v).max() <= 2e-6


def test_upsampling_keeps_a_value_that_is_bilinear_in_speed_and_refuses_another_psi_grid():
    coarse, fine = make_pendulum(PendulumConfig(5, 5, 3, 3)), make_pendulum(PendulumConfig(9, 9, 3, 3))
    speed = coarse.info["grid"].thdot
    v = np.broadcast_to(np.tile(speed, 5), (coarse.G, coarse.S))  # v(theta, thdot) = thdot
    up = upsample_value(coarse, v, fine)
    np.testing.assert_allclose(up, np.broadcast_to(np.tile(fine.info["grid"].thdot, 9), up.shape), atol=1e-12)
    with pytest.raises(ValueError, match="share their psi grid"):
        upsample_value(coarse, v, make_pendulum(PendulumConfig(9, 9, 3, 5)))
    with pytest.raises(ValueError, match="n_thdot=6 puts no speed grid point in"):
        make_pendulum(PendulumConfig(7, 6, 3, 3))
