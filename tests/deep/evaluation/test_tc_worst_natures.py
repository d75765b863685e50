"""The TC worst case over several natures: each one's number, the lowest as the worst case, and its settings."""

import json

import numpy as np
import pytest
from test_evaluation import pd_policy
from test_planning import swing_up
from test_tc_worst_stop import tiny

from tcmdp.deep.evaluation.api import ProtocolSettings
from tcmdp.deep.evaluation.cli import add_arguments
from tcmdp.deep.evaluation.horizon import HorizonConfig
from tcmdp.deep.evaluation.natures import ZeroNature
from tcmdp.deep.evaluation.planning import PlanningConfig
from tcmdp.deep.evaluation.search import SearchConfig
from tcmdp.deep.evaluation.static import evaluate_static
from tcmdp.deep.evaluation.tc_worst import (
    DEFAULT_NATURES,
    NATURES,
    AdversaryConfig,
    TCWorstCase,
    evaluate_tc_worst,
)
from tcmdp.env_registry import param_space
from tcmdp.options import given_options

QUICK = PlanningConfig(horizon=2, samples=0)
OLD = ("learned", "planning", "zero")  # the natures these tests were written for; horizon and search below


class Counting(ZeroNature):
    """The zero nature under a name of its own, counting the episodes it played."""

    name = "counted"

    def __init__(self):
        super().__init__(2)
        self.episodes = 0

    def reset(self, env, seed):
        self.episodes += 1


def adversary(**overrides):
    """A small adversary (``tiny`` of the stopping-rule tests) beside a quick planning nature."""
    both = {"steps": 400, "radius": 0.05, "eval_episodes": 2, "patience": 2, "natures": OLD, "planning": QUICK}
    return tiny(**(both | overrides))


def test_planning_alone_trains_no_adversary(tmp_path):
    out = tmp_path / "tc_worst.json"
    result = evaluate_tc_worst(
        "Pendulum-v1", "vanilla", swing_up, out, adversary(natures=("planning",)), progress=False
    )
    assert not (tmp_path / "tc_worst_state.pt").exists()
    assert "curve" not in result and "stop_reason" not in result
    assert list(result["natures"]) == ["planning"] and result["worst_nature"] == "planning"
    planning = result["natures"]["planning"]
    assert result["returns"] == planning["returns"] and len(planning["returns"]) == 2
    assert planning["mean"] == pytest.approx(np.mean(planning["returns"]))
    assert planning["cost"]["sim_steps_per_step"] == pytest.approx(9 * (2 * 199 + 1) / 200)
    assert json.loads(out.read_text())["natures"] == result["natures"]


def test_every_nature_and_a_callers_on_the_same_episodes_the_lowest_is_the_worst_case(tmp_path):
    out = tmp_path / "tc_worst.json"
    extra = Counting()
    result = evaluate_tc_worst("Pendulum-v1", "vanilla", swing_up, out, adversary(), progress=False, natures=[extra])
    natures = result["natures"]
    assert list(natures) == ["learned", "planning", "zero", "counted"] and extra.episodes == 2
    # The caller's nature plays x = 0 as the built-in zero nature does: the same episodes give the same returns.
    assert natures["counted"]["returns"] == natures["zero"]["returns"]
    worst = min(natures, key=lambda n: natures[n]["mean"])
    assert result["worst_nature"] == worst and result["mean"] == natures[worst]["mean"]
    assert result["std"] == natures[worst]["std"] and result["returns"] == natures[worst]["returns"]
    assert natures["planning"]["mean"] < natures["counted"]["mean"]  # the zero nature is the weakest here
    # The learned adversary's own diagnostics stay, and its returns are those of its own evaluation.
    assert result["stop_reason"] in ("converged", "cap") and result["held_out"]
    assert natures["learned"]["cost"]["training_steps"] == result["stop_step"]
    game = TCWorstCase("Pendulum-v1", "vanilla", swing_up, adversary(), tmp_path / "tc_worst_state.pt")
    assert natures["learned"]["returns"] == game.evaluate().tolist()
    assert result["settings"]["natures"] == ["learned", "planning", "zero", "counted"]


def test_a_changed_choice_of_natures_recomputes(tmp_path):
    out = tmp_path / "tc_worst.json"
    cfg = adversary(natures=("planning",))
    counted = Counting()
    first = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, out, cfg, progress=False, natures=[counted])
    assert counted.episodes == 2
    again = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, out, cfg, progress=False, natures=[counted])
    assert again == first and counted.episodes == 2  # the same settings: not recomputed
    without = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, out, cfg, progress=False)
    assert list(without["natures"]) == ["planning"] and without["settings"]["natures"] == ["planning"]
    assert without["natures"]["planning"] == first["natures"]["planning"]
    other = adversary(natures=("planning",), planning=PlanningConfig(horizon=1, samples=0))
    changed = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, out, other, progress=False)
    assert changed["settings"]["planning"]["horizon"] == 1
    assert changed["natures"]["planning"]["cost"]["sim_steps_per_step"] == 9


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"natures": ()}, "natures must name distinct natures among .*got \\(\\)"),
        ({"natures": ("planning", "exact")}, "natures must .*'exact'"),
        ({"natures": ("learned", "learned")}, "natures must name distinct"),
    ],
)
def test_bad_natures_are_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        AdversaryConfig(**overrides)


def test_a_callers_nature_may_not_take_a_built_in_name(tmp_path):
    clash = ZeroNature(2)
    clash.name = "planning"
    with pytest.raises(ValueError, match="distinct names"):
        evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, tmp_path / "t.json", adversary(), natures=[clash])


def test_the_command_line_and_protocol_sizes_choose_the_natures():
    import argparse

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["run", "--natures", "planning, learned", "--planning-horizon", "3"])
    sizes = ProtocolSettings(**given_options(ProtocolSettings, args))
    assert (sizes.adversary.natures, sizes.adversary.planning) == (("planning", "learned"), PlanningConfig(3, 4))
    assert ProtocolSettings().flat()["natures"] == "learned,planning,horizon,search,zero"
    with pytest.raises(ValueError, match="natures must .*got 'learned,exact'"):
        ProtocolSettings.from_flat({"natures": "learned,exact"})
    with pytest.raises(ValueError, match="planning_horizon must be a positive integer, got 0"):
        ProtocolSettings.from_flat({"planning_horizon": 0})
    with pytest.raises(ValueError, match="planning_samples must be a non-negative integer, got -2"):
        ProtocolSettings.from_flat({"planning_samples": -2})


class Starts(ZeroNature):
    """The zero nature under a name of its own, recording each episode's psi_0 and seed."""

    name = "starts"

    def __init__(self):
        super().__init__(2)
        self.seen = []

    def reset(self, env, seed):
        self.seen.append((env.get_wrapper_attr("get_psi")().tolist(), seed))


def test_a_start_grid_plays_the_static_protocols_episodes_and_zero_returns_its_returns(tmp_path):
    # 3 x 3 points in shards of 2 sub-envs: the static protocol's shard offsets and its last, short shard.
    cfg = adversary(natures=("planning", "zero"), start_grid=3, eval_episodes=2)
    starts = Starts()
    out = tmp_path / "t.json"
    result = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, out, cfg, progress=False, natures=[starts])
    static = evaluate_static(
        "Pendulum-v1", "vanilla", pd_policy, tmp_path / "s.json", 3, 2, 2, cfg.seed, progress=False
    )
    zero = result["natures"]["zero"]
    # The TC episodes run episode by episode over the grid's points: (episodes, points) against static's transpose.
    np.testing.assert_allclose(np.reshape(zero["returns"], (2, 9)).T, static["returns"], rtol=1e-9)
    assert zero["mean"] == pytest.approx(static["average"], rel=1e-9)
    grid = param_space("Pendulum-v1").grid(3).tolist()
    assert starts.seen == [(grid[j], cfg.seed + 9 * e + j) for e in range(2) for j in range(9)]
    assert len(result["natures"]["planning"]["returns"]) == 18 and result["settings"]["start_grid"] == 3


def test_the_evaluation_episodes_leave_the_trained_adversary_valid(tmp_path):
    out = tmp_path / "tc_worst.json"
    first = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, out, adversary(), progress=False)
    state = tmp_path / "tc_worst_state.pt"
    written = state.stat().st_mtime_ns
    other = adversary(start_grid=2, eval_episodes=1)  # other episodes, the same training
    again = evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, out, other, progress=False)
    assert len(again["natures"]["learned"]["returns"]) == 4 and again["held_out"] == first["held_out"]
    assert state.stat().st_mtime_ns == written  # the finished adversary was read back, not trained again
    game = TCWorstCase("Pendulum-v1", "vanilla", pd_policy, other, state)
    assert game.evaluate().tolist() == again["natures"]["learned"]["returns"]  # the start grid's episodes


@pytest.mark.parametrize("value", [-1, 1, 1.5, True])
def test_a_bad_start_grid_is_refused(value):
    with pytest.raises(
        ValueError, match=rf"start_grid must be 0 \(psi_0 ~ U\(Psi\)\) or a grid size >= 2, got {value!r}"
    ):
        AdversaryConfig(start_grid=value)
    with pytest.raises(ValueError, match=f"adversary_start_grid must be 0 .* got {value!r}"):
        ProtocolSettings.from_flat({"adversary_start_grid": value})


def test_a_start_grid_whose_seeds_reach_the_held_out_ones_is_refused_before_training(tmp_path):
    cfg = adversary(start_grid=100, eval_episodes=3)  # 30,000 episodes: seeds up to seed + 29,999
    with pytest.raises(ValueError, match="plays 30000 episodes, whose seeds would reach the held-out"):
        evaluate_tc_worst("Pendulum-v1", "vanilla", pd_policy, tmp_path / "t.json", cfg, progress=False)
    assert not (tmp_path / "tc_worst_state.pt").exists()


def test_the_command_line_takes_a_start_grid():
    import argparse

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["run", "--adversary-start-grid", "10", "--adversary-episodes", "1"])
    sizes = ProtocolSettings(**given_options(ProtocolSettings, args))
    assert (sizes.adversary.start_grid, sizes.adversary.eval_episodes) == (10, 1)


def test_the_simulating_natures_play_the_same_episodes_and_their_settings_are_kept(tmp_path):
    out = tmp_path / "tc_worst.json"
    cfg = adversary(
        natures=("horizon", "search", "zero"),
        horizon=HorizonConfig(replan_every=50, samples=1),
        search=SearchConfig(rollouts=32, population=16),
    )
    result = evaluate_tc_worst("Pendulum-v1", "vanilla", swing_up, out, cfg, progress=False)
    natures = result["natures"]
    assert list(natures) == ["horizon", "search", "zero"]
    assert result["settings"]["horizon"] == {"replan_every": 50, "samples": 1, "seed": 0}
    assert result["settings"]["search"]["rollouts"] == 32 and "planning" in result["settings"]
    # 4 re-plans of 200-step Pendulum episodes: 1 + 4 + 4 + 1 candidates, one more (the move played) after the first.
    assert natures["horizon"]["cost"]["sim_steps_per_step"] == pytest.approx((10 * 200 + 11 * (150 + 100 + 50)) / 200)
    assert natures["search"]["cost"]["sim_steps_per_step"] == pytest.approx(32)  # 2 generations of 16 episodes
    for name in ("horizon", "search"):
        assert natures[name]["mean"] < natures["zero"]["mean"]  # each harms the swing-up controller at L = 0.05
    assert result["mean"] == min(n["mean"] for n in natures.values())
    assert (
        "horizon"
        not in evaluate_tc_worst(
            "Pendulum-v1", "vanilla", swing_up, tmp_path / "old.json", adversary(natures=("zero",)), progress=False
        )["settings"]
    )  # a result without them keeps the settings it had before they existed


def test_the_default_natures_and_their_options():
    import argparse

    assert AdversaryConfig().natures == DEFAULT_NATURES == NATURES
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["run", "--horizon-replan-every", "7", "--search-rollouts", "48"])
    sizes = ProtocolSettings(**given_options(ProtocolSettings, args))
    assert (sizes.adversary.horizon.replan_every, sizes.adversary.horizon.samples) == (7, 2)
    assert sizes.adversary.search.rollouts == 48
    with pytest.raises(ValueError, match="horizon_replan_every must be an integer >= 0, got -1"):
        ProtocolSettings.from_flat({"horizon_replan_every": -1})
    with pytest.raises(ValueError, match="search_rollouts must be at least population \\(16\\), got 8"):
        ProtocolSettings.from_flat({"search_rollouts": 8})
    with pytest.raises(ValueError, match="search_segments must be an integer >= 1, got 0"):
        ProtocolSettings.from_flat({"search_segments": 0})
