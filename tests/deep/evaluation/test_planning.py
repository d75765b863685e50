"""The planning nature: it harms a fixed agent, obeys the time constraint and leaves the real env as it was."""

import numpy as np
import pytest
import torch

from tcmdp import Ball, param_space
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.lookahead import copy_state, fixed_candidates
from tcmdp.deep.evaluation.natures import ZeroNature, nature_episodes
from tcmdp.deep.evaluation.planning import PlanningConfig, PlanningNature
from tcmdp.deep.evaluation.policy import rowwise_policy


def swing_up(obs: np.ndarray) -> np.ndarray:
    """A hand-written Pendulum controller for the nominal m = l = 1: pump energy until the pendulum is near the
    top, then hold it there with a PD law."""
    cos, sin, thdot = obs[:, 0], obs[:, 1], obs[:, 2]
    th = np.arctan2(sin, cos)
    energy = thdot**2 / 6 + 9.81 / 2 * (cos - 1)  # 0 at rest upright
    pump = np.where(energy < 0, 2.0 * np.sign(thdot + 1e-3), 0.0)
    u = np.where(cos > 0.85, -(10.0 * th + 2.0 * thdot), pump)
    return np.clip(u, -2.0, 2.0)[:, None].astype(np.float32)


class Recording:
    """Wraps a nature and records the moves it plays and the env's psi before each."""

    def __init__(self, nature):
        self.nature, self.name = nature, nature.name
        self.moves, self.psis = [], []

    def reset(self, env, seed):
        self.nature.reset(env, seed)

    def act(self, env, obs, a, info):
        x = self.nature.act(env, obs, a, info)
        self.moves.append(np.array(x))
        self.psis.append(info["psi"])
        return x

    def cost(self):
        return self.nature.cost()


class Replay(ZeroNature):
    """Plays a recorded sequence of moves."""

    def __init__(self, moves):
        super().__init__(len(moves[0]))
        self.moves = iter(moves)

    def act(self, env, obs, a, info):
        return next(self.moves)


def snapshot(env):
    """Everything of ``env`` a step depends on."""
    base = env.unwrapped
    sim = [base.data.qpos, base.data.qvel, base.data.qacc_warmstart, [base.data.time]] if hasattr(base, "data") else []
    state = [np.array(base.state)] if not sim else []
    return [np.array(v, copy=True) for v in [*sim, *state, env.get_wrapper_attr("get_psi")()]]


def test_lowers_a_swing_up_controllers_return_on_every_seed():
    # Measured over seeds 0-9 at these sizes: the planning nature cost the controller 142 to 534 (zero nature:
    # -392 to -0); 100 is the margin asked of each of the first five.
    env = make_env("Pendulum-v1", nature="tc", ball=Ball(0.1), max_episode_steps=80)
    zero = nature_episodes(env, swing_up, ZeroNature(2), first_seed=0, n=5)
    nature = PlanningNature(swing_up, PlanningConfig(horizon=5, samples=0))
    planned = nature_episodes(env, swing_up, nature, first_seed=0, n=5)
    assert np.all(planned < zero - 100), (zero, planned)
    # 9 candidates (zero, 4 corners, 4 face centres) x 5 lookahead steps, fewer in the last 4 steps of an episode.
    assert nature.cost()["sim_steps_per_step"] == pytest.approx(9 * (5 * 76 + 4 + 3 + 2 + 1) / 80)
    assert nature.cost()["policy_calls_per_step"] == pytest.approx((4 * 76 + 3 + 2 + 1) / 80)


@pytest.mark.parametrize("ball", [Ball(0.1), Ball(0.02, units="raw"), Ball(0.1, norm="2")])
def test_moves_psi_by_at_most_L_a_step_in_the_balls_units(ball):
    env = make_env("Pendulum-v1", nature="tc", ball=ball, max_episode_steps=30)
    nature = Recording(PlanningNature(swing_up, PlanningConfig(horizon=3, samples=2)))
    nature_episodes(env, swing_up, nature, first_seed=1, n=1)
    space = param_space("Pendulum-v1")
    steps = ball.length(space, np.diff(np.array(nature.psis), axis=0))
    assert np.all(steps <= ball.radius * (1 + 1e-9))
    assert np.isclose(steps.max(), ball.radius)  # it does move, as far as the ball lets it


@pytest.mark.parametrize("variant", ["stacked", "oracle"])
def test_leaves_the_real_env_as_it_was(variant):
    # The moves it chose, replayed in a fresh env without any lookahead, give the same episode bit for bit.
    env = make_env("Pendulum-v1", nature="tc", variant=variant, ball=Ball(0.1), max_episode_steps=25)
    nature = Recording(PlanningNature(swing_up, PlanningConfig(horizon=4, samples=1)))
    planned = nature_episodes(env, swing_up, nature, first_seed=3, n=1)
    fresh = make_env("Pendulum-v1", nature="tc", variant=variant, ball=Ball(0.1), max_episode_steps=25)
    np.testing.assert_array_equal(nature_episodes(fresh, swing_up, Replay(nature.moves), first_seed=3, n=1), planned)


def test_a_scratch_env_continues_exactly_as_the_real_one_on_hopper():
    torch.manual_seed(0)
    actor = torch.nn.Sequential(torch.nn.Linear(25, 16), torch.nn.Tanh(), torch.nn.Linear(16, 3), torch.nn.Tanh())
    policy = rowwise_policy(actor)
    ball = Ball(0.1)
    env = make_env("Hopper-v5", nature="tc", variant="stacked", ball=ball, max_episode_steps=8)
    obs, info = env.reset(seed=4)
    nature = PlanningNature(policy, PlanningConfig(horizon=3, samples=1))
    nature.reset(env, 4)
    for _ in range(3):  # a few real steps, so that the state is not the reset's
        a = policy(obs[None])[0]
        before = snapshot(env)
        x = nature.act(env, obs, a, info)
        for old, new in zip(before, snapshot(env)):
            np.testing.assert_array_equal(old, new)
        obs, r, terminated, truncated, info = env.step((a, x))
    scratch = make_env("Hopper-v5", variant="stacked")
    scratch.reset(seed=0)
    copy_state(env, scratch)
    a, x = policy(obs[None])[0], np.array([1.0, -1.0, 0.5], dtype=np.float32)
    space = param_space("Hopper-v5")
    scratch.get_wrapper_attr("set_psi")(ball.step(space, info["psi"], ball.action_to_b(x, 3)))
    want, got = env.step((a, x)), scratch.step(a)
    np.testing.assert_array_equal(want[0], got[0])
    assert want[1:4] == got[1:4]
    assert set(nature.cost()) == {"sim_steps_per_step", "policy_calls_per_step", "policy_rows_per_step"}
    assert nature.cost()["sim_steps_per_step"] <= 16 * 3  # 16 candidates x 3 lookahead steps at most
    assert nature.cost()["sim_steps_per_step"] > 0


def test_candidates_are_zero_then_corners_then_faces():
    c = fixed_candidates(3)
    assert c.shape == (1 + 8 + 6, 3)
    assert not c[0].any() and np.all(np.abs(c[1:9]) == 1) and np.all(np.abs(c[9:]).sum(axis=1) == 1)


def test_ties_go_to_the_zero_move():
    # With L = 0 every candidate leads to the same lookahead: the nature plays x = 0.
    env = make_env("Pendulum-v1", nature="tc", ball=Ball(0.0), max_episode_steps=5)
    nature = Recording(PlanningNature(swing_up, PlanningConfig(horizon=2, samples=3)))
    nature_episodes(env, swing_up, nature, first_seed=0, n=1)
    assert not np.array(nature.moves).any()


@pytest.mark.parametrize(
    ("field", "value"), [("horizon", 0), ("horizon", 2.5), ("samples", -1), ("seed", -1), ("samples", True)]
)
def test_bad_config_values_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"{field} must be .*{value!r}"):
        PlanningConfig(**{field: value})


def test_refuses_an_env_without_a_tc_nature():
    with pytest.raises(ValueError, match="nature='tc'"):
        PlanningNature(swing_up).reset(make_env("Pendulum-v1"), 0)
