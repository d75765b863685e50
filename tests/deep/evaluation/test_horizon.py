"""The natures that simulate to the episode's end: their futures are the real episode, and that makes them at
least as harmful as committing to one move at t = 0 (a property checked on fixed agents and episodes)."""

import numpy as np
import pytest
import torch
from test_planning import Recording, Replay, swing_up

from tcmdp import Ball, param_space
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.horizon import HorizonConfig, HorizonNature
from tcmdp.deep.evaluation.lookahead import Rollouts, boundary_samples, fixed_candidates, piecewise
from tcmdp.deep.evaluation.natures import ZeroNature, nature_episodes
from tcmdp.deep.evaluation.planning import PlanningConfig
from tcmdp.deep.evaluation.policy import rowwise_policy
from tcmdp.deep.evaluation.search import SearchConfig, SearchNature
from tcmdp.deep.sweep.estimate import simulated


class Held(ZeroNature):
    """Commits to one move ``x`` for the whole episode."""

    def __init__(self, x):
        super().__init__(len(x))
        self._x = np.asarray(x, dtype=np.float32)


def torch_agent(obs_dim: int, act_dim: int, seed: int, gain: float = 3.0):
    """A seeded random MLP actor, as the protocols evaluate one: row by row bit for bit."""
    torch.manual_seed(seed)
    actor = torch.nn.Sequential(
        torch.nn.Linear(obs_dim, 32), torch.nn.Tanh(), torch.nn.Linear(32, act_dim), torch.nn.Tanh()
    )
    with torch.no_grad():
        actor[2].weight.mul_(gain)
    rows = rowwise_policy(actor)
    return lambda obs: rows(obs) * (2.0 if act_dim == 1 else 1.0)


def committed(env, policy, seed: int, d: int) -> np.ndarray:
    """The return of each of the horizon nature's t = 0 candidates committed to for the whole episode."""
    rng = np.random.default_rng([0, seed])
    cands = np.concatenate([fixed_candidates(d), boundary_samples(rng, HorizonConfig.samples, d)]).astype(np.float32)
    return np.array([nature_episodes(env, policy, Held(c), seed, 1)[0] for c in cands])


AGENTS = {
    "swing-up": lambda: swing_up,
    "mlp-0": lambda: torch_agent(3, 1, 0),
    "mlp-1": lambda: torch_agent(3, 1, 1, gain=8.0),
}


@pytest.mark.parametrize("agent", list(AGENTS))
@pytest.mark.parametrize("radius", [0.05, 0.00128])
def test_never_less_harmful_than_committing_at_t0_to_any_candidate_on_pendulum(agent, radius):
    policy = AGENTS[agent]()
    env = make_env("Pendulum-v1", nature="tc", ball=Ball(radius), max_episode_steps=60)
    nature = HorizonNature(policy, HorizonConfig(replan_every=7))
    for seed in (0, 1, 2):
        got = nature_episodes(env, policy, nature, seed, 1)[0]
        best = committed(env, policy, seed, 2).min()
        assert got <= best + 1e-9 * abs(best), (agent, seed, got, best)  # summation order only


def test_never_less_harmful_than_committing_at_t0_on_hopper_where_futures_fall():
    policy = torch_agent(11, 3, 2, gain=1.0)
    env = make_env("Hopper-v5", nature="tc", ball=Ball(0.05), max_episode_steps=40)
    nature = HorizonNature(policy, HorizonConfig(replan_every=9, samples=1))
    lengths = []
    for seed in (0, 1):
        got = nature_episodes(env, policy, nature, seed, 1)[0]
        rng = np.random.default_rng([0, seed])
        cands = np.concatenate([fixed_candidates(3), boundary_samples(rng, 1, 3)]).astype(np.float32)
        best = min(nature_episodes(env, policy, Held(c), seed, 1)[0] for c in cands)
        assert got <= best + 1e-9 * abs(best), (seed, got, best)
        lengths.append(nature.rollouts.sim_steps)
    assert lengths[0] > 0


def test_one_plan_is_the_best_committed_candidate_exactly():
    env = make_env("Pendulum-v1", nature="tc", ball=Ball(0.02), max_episode_steps=50)
    nature = HorizonNature(swing_up, HorizonConfig(replan_every=50))
    got = nature_episodes(env, swing_up, nature, 4, 1)[0]
    assert got == committed(env, swing_up, 4, 2).min()  # one plan, the same additions in the same order
    assert len(nature.plans[-1]) == 1


@pytest.mark.parametrize("variant", ["vanilla", "oracle", "stacked"])
def test_pendulums_vectorised_futures_are_the_scratch_envs_bit_for_bit(variant):
    dim = {"vanilla": 3, "oracle": 5, "stacked": 7}[variant]
    policy = torch_agent(dim, 1, 3, gain=6.0)
    env = make_env("Pendulum-v1", nature="tc", variant=variant, ball=Ball(0.05))
    obs, _ = env.reset(seed=5)
    for _ in range(9):  # mid-episode, with a stacked history that is not the reset's
        obs, *_ = env.step((policy(obs[None])[0], np.array([1.0, -0.5], dtype=np.float32)))
    a = policy(obs[None])[0]
    moves = np.random.default_rng(0).uniform(-1, 1, (6, 4, 2)).astype(np.float32)
    schedule = piecewise(moves, 0, 50)
    fast = Rollouts(policy).simulate(env, a, schedule, 6)
    slow = Rollouts(policy, vectorise=False).simulate(env, a, schedule, 6)
    for f, s in zip(fast, slow):
        np.testing.assert_array_equal(f, s)
    assert fast[1].tolist() == [191] * 6 and not fast[2].any()  # to the episode's end, which truncates
    # And a future is the real episode: the same moves replayed in the env return the same.
    replay = [moves[0, min(k // 50, 3)] for k in range(191)]
    total, done, k = 0.0, False, 0
    while not done:
        obs, r, terminated, truncated, _ = env.step((a, replay[k]))
        total, k, done = total + r, k + 1, terminated or truncated
        a = policy(obs[None])[0]
    assert total == fast[0][0]


def test_moves_by_at_most_L_a_step_and_keeps_the_plan_between_re_plans():
    ball = Ball(0.1, units="raw")
    env = make_env("Pendulum-v1", nature="tc", ball=ball, max_episode_steps=40)
    nature = Recording(HorizonNature(swing_up, HorizonConfig(replan_every=10, samples=1)))
    nature_episodes(env, swing_up, nature, 2, 1)
    steps = ball.length(param_space("Pendulum-v1"), np.diff(np.array(nature.psis), axis=0))
    assert np.all(steps <= ball.radius * (1 + 1e-9))
    moves = np.array(nature.moves)
    for block in range(4):  # the move changes only at a re-plan
        assert (moves[block * 10 : (block + 1) * 10] == moves[block * 10]).all()
    # The cost counts every candidate's future: 1 + 4 + 4 + 1 at t = 0, one more (the move played) after.
    want = 10 * 40 + 11 * (30 + 20 + 10)
    assert nature.cost()["sim_steps_per_step"] == pytest.approx(want / 40)
    assert simulated("horizon", {"horizon": 40, "horizon_replan_every": 10, "horizon_samples": 1}, 2)[0] == want


def test_the_real_env_is_left_as_it_was():
    env = make_env("Pendulum-v1", nature="tc", variant="stacked", ball=Ball(0.1), max_episode_steps=30)
    nature = Recording(HorizonNature(swing_up, HorizonConfig(replan_every=5)))
    played = nature_episodes(env, swing_up, nature, 3, 1)
    fresh = make_env("Pendulum-v1", nature="tc", variant="stacked", ball=Ball(0.1), max_episode_steps=30)
    np.testing.assert_array_equal(nature_episodes(fresh, swing_up, Replay(nature.moves), 3, 1), played)


@pytest.mark.parametrize("agent", list(AGENTS))
def test_search_is_never_less_harmful_than_the_best_held_move_and_plays_its_score(agent):
    policy = AGENTS[agent]()
    env = make_env("Pendulum-v1", nature="tc", ball=Ball(0.02), max_episode_steps=60)
    nature = SearchNature(policy, SearchConfig(segments=3, rollouts=40, population=12, elite=3))
    for seed in (0, 1):
        got = nature_episodes(env, policy, nature, seed, 1)[0]
        held = [nature_episodes(env, policy, Held(c), seed, 1)[0] for c in fixed_candidates(2)]
        assert got <= min(held)
        found = nature.found[-1]
        assert got == found[-1] and found == sorted(found, reverse=True) and len(found) == 40 // 12
    assert nature.cost()["sim_steps_per_step"] == pytest.approx(3 * 12)  # 3 generations of 12 whole episodes
    assert simulated("search", {"horizon": 60, "search_rollouts": 40}, 2)[0] <= 40 * 60


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: HorizonConfig(replan_every=-1), "replan_every must be an integer >= 0, got -1"),
        (lambda: HorizonConfig(samples=1.5), "samples must be an integer >= 0, got 1.5"),
        (lambda: SearchConfig(segments=0), "segments must be an integer >= 1, got 0"),
        (lambda: SearchConfig(elite=20), "elite must be at most population \\(16\\), got 20"),
        (lambda: SearchConfig(rollouts=8), "rollouts must be at least population \\(16\\), got 8"),
        (lambda: SearchConfig(seed=True), "seed must be an integer >= 0, got True"),
        (lambda: HorizonConfig(samples=10**8), "samples must be at most 1024 \\(its cost grows with it\\)"),
        (lambda: SearchConfig(population=10**8), "population must be at most 1024"),
        (lambda: PlanningConfig(samples=100_000_000), "samples must be at most 1024"),
    ],
)
def test_bad_settings_are_refused_by_name(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_they_play_only_in_a_tc_env():
    env = make_env("Pendulum-v1")
    for nature in (HorizonNature(swing_up), SearchNature(swing_up)):
        with pytest.raises(ValueError, match=f"the {nature.name} nature plays in an env built with nature='tc'"):
            nature.reset(env, 0)
