"""tcmdp.bridge.exact_nature: the exact TC nature of the discretised pendulum, on the model and in Pendulum-v1."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from paper_figures import exact_nature as exact_nature_cli
from tcmdp import Ball, neighbours
from tcmdp.bridge import exact_nature
from tcmdp.bridge import tables as bridge
from tcmdp.bridge.exact_nature import ExactNature, exact_episodes, exact_rollouts, exact_values
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.natures import ZeroNature, nature_episodes
from tcmdp.theory import PendulumConfig, make_pendulum, tabular_policy, worst_case_oracle

SMALL = PendulumConfig(n_theta=11, n_thdot=11, n_torque=5, n_psi=5)
STEP = 0.25  # one step of the 5-point psi grid, normalised (0.375 raw: both ranges are 1.5 wide)


def swing_up(obs: np.ndarray) -> np.ndarray:
    """A fixed controller: energy pumping, then a PD law near the top (balances Pendulum-v1 from most starts)."""
    obs = np.atleast_2d(obs)
    c, s, w = obs[:, 0], obs[:, 1], obs[:, 2]
    pump = 0.5 * (15 - (0.5 * w**2 + 15 * c)) * w
    pd = -12 * np.arctan2(s, c) - 3 * w
    return np.clip(np.where(c > 0.85, pd, pump), -2, 2)[:, None]


@pytest.fixture(scope="module")
def mdp():
    return make_pendulum(SMALL)


@pytest.fixture(scope="module")
def pi(mdp):
    return tabular_policy(mdp, swing_up)  # torques split between neighbouring grid torques: a stochastic policy


def grid_targets(nature: ExactNature, t: int) -> np.ndarray:
    """The nature's move ``g'[g, s, a]`` at every grid state, grid psi and grid torque (its own code path)."""
    m, grid = nature.mdp, nature.grid
    g, s, a = (x.ravel() for x in np.meshgrid(np.arange(m.G), np.arange(m.S), np.arange(m.A), indexing="ij"))
    th, w = grid.coords(s)
    return nature.targets(t, th, w, grid.torque[a], m.points[g]).reshape(m.G, m.S, m.A)


def chain(mdp, pi: np.ndarray, moves: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """The joint chain on ``(g, s)`` of the agent's ``pi`` and nature's ``moves[g, s, a]``: ``(P, r)``."""
    G, S, A = mdp.G, mdp.S, mdp.A
    probs = np.broadcast_to(pi, (G, S, A))
    g, s, a = np.meshgrid(np.arange(G), np.arange(S), np.arange(A), indexing="ij")
    rows, cols = g.ravel() * S + s.ravel(), mdp.row_index(moves, s, a).ravel()
    weights = sp.csr_matrix((probs.ravel(), (rows, cols)), shape=(G * S, G * S * A))
    return (weights @ mdp.csr).tocsr(), (probs * mdp.reward_full).sum(axis=2).ravel()


def test_on_the_model_its_moves_attain_the_exact_discounted_worst_case(mdp, pi):
    ball = Ball(STEP)
    nature = ExactNature(mdp, ball, pi, horizon=None, tol=1e-10)
    moves = grid_targets(nature, 0)
    reach = neighbours(mdp.points, mdp.space, ball)
    assert all(np.isin(moves[g], reach[g]).all() for g in range(mdp.G))
    P, r = chain(mdp, pi, moves)
    v = sp.linalg.spsolve(sp.identity(mdp.G * mdp.S, format="csc") - mdp.gamma * P.tocsc(), r).reshape(mdp.G, mdp.S)
    exact = worst_case_oracle(mdp, ball, pi, tol=1e-10).v
    np.testing.assert_allclose(v, exact, atol=1e-7)
    # Holding psi where it is leaves the agent better off, by a margin: the moves matter.
    P_stay, _ = chain(mdp, pi, np.broadcast_to(np.arange(mdp.G)[:, None, None], moves.shape))
    stay = sp.linalg.spsolve(sp.identity(mdp.G * mdp.S, format="csc") - mdp.gamma * P_stay.tocsc(), r)
    assert (stay.reshape(mdp.G, mdp.S) @ mdp.start).mean() > (v @ mdp.start).mean() + 10.0


def brute_force_values(mdp, ball: Ball, pi: np.ndarray, horizon: int) -> np.ndarray:
    """The T-step worst case by explicit loops over dense kernels and tcmdp.neighbours (no erosion, no CSR)."""
    reach = neighbours(mdp.points, mdp.space, ball)
    kernels = [mdp.kernel_at(g) for g in range(mdp.G)]  # P_g[s, a, s']
    v = np.zeros((mdp.G, mdp.S))
    for _ in range(horizon):
        w = np.stack([mdp.reward_full[g] + kernels[g] @ v[g] for g in range(mdp.G)])
        v = np.stack([(pi * np.min(w[reach[g]], axis=0)).sum(axis=1) for g in range(mdp.G)])
    return v


def test_on_the_model_the_episode_nature_attains_the_exact_finite_horizon_worst_case():
    tiny = make_pendulum(PendulumConfig(n_theta=5, n_thdot=5, n_torque=3, n_psi=3))
    p = tabular_policy(tiny, swing_up)
    ball, T = Ball(0.5), 6
    nature = ExactNature(tiny, ball, p, horizon=T)
    np.testing.assert_allclose(nature.values[0], brute_force_values(tiny, ball, p, T), atol=1e-10)
    value = np.zeros(tiny.G * tiny.S)
    for t in range(T - 1, -1, -1):  # the chain of the nature's own moves, step by step
        P, r = chain(tiny, p, grid_targets(nature, t))
        value = r + P @ value
    np.testing.assert_allclose(value.reshape(tiny.G, tiny.S), nature.values[0], atol=1e-10)


def test_exact_values_of_the_two_objectives(mdp, pi):
    ball = Ball(STEP)
    episode = exact_values(mdp, ball, pi, horizon=200)
    assert episode.shape == (201, mdp.G, mdp.S) and not episode[-1].any()
    assert np.all(np.diff(episode, axis=0) <= 1e-12)  # rewards are >= 0: a longer episode is worth more
    discounted = exact_values(mdp, ball, pi, horizon=None, tol=1e-8)
    assert discounted.shape == (1, mdp.G, mdp.S)
    np.testing.assert_allclose(discounted[0], worst_case_oracle(mdp, ball, pi, tol=1e-8).v)
    with pytest.raises(ValueError, match="horizon must be a positive integer"):
        exact_values(mdp, ball, pi, horizon=0)


@pytest.mark.parametrize("ball", [Ball(STEP), Ball(1.5 * STEP, units="raw")])
def test_in_the_env_it_never_moves_psi_beyond_L_and_keeps_it_on_the_grid(mdp, pi, ball):
    nature = ExactNature(mdp, ball, pi)
    env = make_env("Pendulum-v1", nature="tc", psi0="uniform", ball=ball)
    moved, steps = [], 0
    for seed in (3, 4):
        obs, info = env.reset(seed=seed)
        nature.reset(env, seed)
        done = False
        while not done:
            a = swing_up(obs[None])[0]
            x = nature.act(env, obs, a, info)
            assert x.shape == (2,) and np.all(np.abs(x) <= 1.0)
            obs, _, terminated, truncated, info = env.step((a, x))
            step = info["psi"] - info["psi_prev"]
            assert ball.length(mdp.space, step) <= ball.radius * (1 + 1e-9)
            assert np.abs(step / mdp.space.width).max() <= STEP * (1 + 1e-9)  # the same bound in normalised units
            assert np.abs(mdp.points - info["psi"]).sum(axis=1).min() < 1e-9  # on a grid point after each move
            moved.append(np.abs(step).max())
            steps += 1
            done = terminated or truncated
    assert steps == 400 and max(moved) > 0.9 * 1.5 * STEP  # it does move, by up to a full grid step
    assert 1 <= nature.cost()["moves_scored_per_step"] <= 9 and nature.cost()["sim_steps_per_step"] == 0


def test_the_same_ball_in_either_unit_plays_the_same_episodes(mdp, pi):
    returns = []
    for ball in (Ball(STEP), Ball(1.5 * STEP, units="raw")):
        env = make_env("Pendulum-v1", nature="tc", psi0="uniform", ball=ball)
        returns.append(nature_episodes(env, swing_up, ExactNature(mdp, ball, pi), 10_000, 2))
    np.testing.assert_allclose(returns[0], returns[1], rtol=1e-9)


def test_it_lowers_a_fixed_controllers_return_against_nature_zero(mdp, pi):
    # Measured over the protocol seeds 0, 50, ..., 950 (4 episodes each): the exact nature's mean is 582 to 1361
    # below nature zero's; 300 leaves a margin for every seed.
    nature = ExactNature(mdp, Ball(STEP), pi)
    for seed in (0, 50, 100):
        result = exact_episodes(swing_up, "vanilla", nature, 4, seed)
        assert result["exact"]["mean"] < result["zero"]["mean"] - 300
        low, high = result["exact"]["ci95"]
        assert low < result["exact"]["mean"] < high
    assert result["exact_value_gym"] >= result["exact_value_gym_worst_psi0"]
    assert result["interval"].startswith("95% Student t")
    assert result["objective"] == "undiscounted 200-step return"


def test_rollouts_start_on_the_grid_and_the_exact_nature_lowers_the_return(mdp, pi):
    nature = ExactNature(mdp, Ball(STEP), pi)
    played = exact_rollouts(nature, swing_up, "vanilla", 4, seed=0)
    assert {k: v.shape for k, v in played.items()} == {"exact": (4,), "zero": (4,)}
    # The same grid psi_0 and reset seeds as nature_episodes with those starts: the zero nature's returns agree.
    starts = mdp.points[np.random.default_rng(0).integers(mdp.G, size=4)]
    env = make_env("Pendulum-v1", nature="tc", ball=Ball(STEP))
    np.testing.assert_array_equal(played["zero"], nature_episodes(env, swing_up, ZeroNature(2), 0, 4, starts))
    # Measured over seeds 0-19 (4 episodes each): 545 to 1254 below nature zero; 300 leaves a margin for every seed.
    assert played["exact"].mean() < played["zero"].mean() - 300
    with pytest.raises(ValueError, match="episodes must be a positive integer, got 0"):
        exact_rollouts(nature, swing_up, "vanilla", 0)


def test_a_radius_the_grid_cannot_resolve_is_refused(mdp, pi):
    with pytest.raises(ValueError, match=r"radius 0\.3 normalized .* cannot resolve it; 11 points per dimension"):
        ExactNature(mdp, Ball(0.3), pi)
    with pytest.raises(ValueError, match=r"radius 0\.3 raw .* cannot resolve it; 6 points per dimension"):
        ExactNature(mdp, Ball(0.3, units="raw"), pi)  # 0.2 of the range
    with pytest.raises(ValueError, match=r"radius 0\.001 raw .* 1501 points per dimension"):
        ExactNature(mdp, Ball(0.001, units="raw"), pi)  # the paper's radius
    with pytest.raises(ValueError, match="L-inf ball"):
        ExactNature(mdp, Ball(STEP, norm="2"), pi)
    with pytest.raises(ValueError, match="radius must be > 0"):
        ExactNature(mdp, Ball(0.0), pi)
    ExactNature(mdp, Ball(1.0), pi)  # the whole range in one step resolves on any grid


def test_it_refuses_an_env_with_another_ball_or_episode_length(mdp, pi):
    nature = ExactNature(mdp, Ball(STEP), pi)
    with pytest.raises(ValueError, match="not the exact nature's"):
        nature.reset(make_env("Pendulum-v1", nature="tc", ball=Ball(0.5)), 0)
    with pytest.raises(ValueError, match="episodes last 50 steps"):
        nature.reset(make_env("Pendulum-v1", nature="tc", ball=Ball(STEP), max_episode_steps=50), 0)


def test_evaluate_runs_keeps_one_json_per_run_and_skips_what_is_done(tmp_path, mdp, monkeypatch):
    import torch

    from tcmdp.io import atomic_write_sealed, portable_path

    def write_agent(weight: float) -> None:
        atomic_write_sealed(run / "agents" / "agent-000000100.pt", lambda f: torch.save({"w": torch.tensor(weight)}, f))

    run = tmp_path / "run"
    (run / "agents").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"env": "Pendulum-v1", "method": "TD3", "seed": 0}))
    write_agent(1.0)
    calls = []

    def played(run_dir, *args):
        calls.append(run_dir)
        return {"agent": bridge.latest_agent_id(run_dir), "exact": {"mean": -1.0}}

    monkeypatch.setattr(exact_nature, "run_result", played)
    out, ball = tmp_path / "out", Ball(STEP)

    def evaluate(**settings):
        return exact_nature.evaluate_runs([run], mdp, ball, 2, out, settings)

    first = evaluate(episodes=2)
    path = bridge.run_cache_path(out, portable_path(run, Path.cwd()), bridge.latest_agent_id(run))
    kept = json.loads(path.read_text())
    assert kept == first[0] and kept["method"] == "TD3" and kept["settings"] == {"episodes": 2}
    assert evaluate(episodes=2) == first and len(calls) == 1  # done with the same settings: read back
    evaluate(episodes=3)
    assert len(calls) == 2  # other settings: redone
    write_agent(2.0)
    evaluate(episodes=3)
    assert len(calls) == 3  # another agent: redone
    with pytest.raises(ValueError, match="cannot resolve"):
        exact_nature.evaluate_runs([run], mdp, Ball(0.3), 2, out, {})


@pytest.mark.slow
def test_the_cli_on_a_tiny_trained_run(tmp_path):
    import torch

    from tcmdp.bridge import policy as analysis

    torch.set_num_threads(1)
    run = analysis.train_pendulum_agent("TD3", 300, tmp_path / "run", radius=STEP, learning_starts=150)
    grid = ["--n-theta", "11", "--n-thdot", "11", "--n-torque", "5", "--n-psi", "5"]
    args = [str(run), "--out", str(tmp_path / "out"), "--radius", str(STEP), "--episodes", "3", *grid]
    assert exact_nature_cli.main(args) == 0
    (kept,) = (tmp_path / "out" / "agents").iterdir()
    result = json.loads(kept.read_text())
    assert len(result["exact"]["returns"]) == len(result["zero"]["returns"]) == 3
    assert result["agent"].startswith("agent-") and result["cost"]["solve_seconds"] > 0
    assert result["settings"]["radius"] == STEP and result["settings"]["units"] == "normalized"
    nature = ExactNature.from_run(run, make_pendulum(SMALL), Ball(STEP))
    assert analysis.to_gym_return(nature.mdp, nature.start_value(), 200) == pytest.approx(result["exact_value_gym"])
