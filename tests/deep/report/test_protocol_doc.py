"""docs/protocol.md states the protocol's defaults and what one step of nature means: both are checked here."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from tcmdp import Ball
from tcmdp.deep.evaluation.api import ProtocolSettings
from tcmdp.deep.evaluation.cli import add_arguments as evaluate_arguments
from tcmdp.deep.evaluation.tc_worst import AdversaryConfig
from tcmdp.deep.train.cli import add_arguments as train_arguments
from tcmdp.deep.train.cli import config_from_args
from tcmdp.env_registry import PARAM_SPACES
from tcmdp.options import given_options

PROTOCOL = Path(__file__).resolve().parents[3] / "docs" / "protocol.md"


def parse(add, argv):
    parser = argparse.ArgumentParser()
    add(parser)
    return parser.parse_args(argv)


def test_units_table_matches_the_uncertainty_sets():
    rows = re.findall(
        r"^\| (\S+-v\d) \| (\w+) \| \[([\d.]+), ([\d.]+)\] \| (\S+) \| (\S+) \| (\S+) \|$", PROTOCOL.read_text(), re.M
    )
    expected = []
    for env, space in PARAM_SPACES.items():
        horizon = 200 if env == "Pendulum-v1" else 1000
        for name, low, high in zip(space.names, space.low, space.high):
            width = high - low
            expected.append(
                (
                    env,
                    name,
                    f"{low:g}",
                    f"{high:g}",
                    f"{0.001 / width:.2e}",
                    f"{min(1, 0.001 * horizon / width):.3f}",
                    f"{0.1 * width:.3g}",
                )
            )
    assert rows == expected


def test_the_papers_radius_in_raw_units_is_given_with_its_units():
    # The shared default of every entry point is tests/test_radius_default.py's; here the paper's L, flag by flag.
    cfg = config_from_args(
        parse(train_arguments, ["--method", "TC-RARL", "--radius", "0.001", "--radius-units", "raw"])
    )
    assert cfg.ball() == Ball(0.001, units="raw")
    argv = ["run", "--adversary-radius", "0.001", "--adversary-units", "raw"]
    sizes = ProtocolSettings(**given_options(ProtocolSettings, parse(evaluate_arguments, argv)))
    assert (sizes.adversary.radius, sizes.adversary.units) == (0.001, "raw")
    assert AdversaryConfig().units == "normalized"
    with pytest.raises(ValueError, match="units must be one of"):
        AdversaryConfig(units="metres")


def test_matched_radius_table_matches_the_presets_rule():
    import gymnasium as gym
    import numpy as np

    from tcmdp.deep.sweep.presets import matched_radius

    rows = re.findall(r"^\| (\S+-v\d) \| (\d+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|$", PROTOCOL.read_text(), re.M)
    paper = Ball(0.001, units="raw")
    expected = []
    for env, space in PARAM_SPACES.items():
        horizon = gym.spec(env).max_episode_steps
        L = matched_radius(env)
        reach = Ball(L).reach(space, horizon)
        assert np.ptp(reach) == 0  # a normalised radius reaches the same fraction of every range
        median = f"{np.median(paper.reach(space, horizon)):.3f}"
        expected.append((env, str(horizon), median, f"{L:g}", f"{reach[0]:.3f}"))
    assert rows == expected


def test_the_hopper_sizes_table_is_the_preset():
    from tcmdp.deep.sweep.presets import HOPPER, HOPPER_METHODS, PAPER_RADIUS

    text = PROTOCOL.read_text()
    section = text[text.index("## Sizes on Hopper-v5") : text.index("## TC worst-case evaluation radius")]
    rows = {r[0]: r[2] for r in re.findall(r"^\| ([^|]+?) \| ([^|]+?) \| ([^|]+?) \|", section, re.M)}
    (grid,) = HOPPER.grids
    ev = HOPPER.eval
    assert rows["training steps"] == f"{grid.train['steps']:,}, every method (equal budgets)"
    assert rows["`learning_starts`"] == f"{grid.td3['learning_starts']:,}"
    assert rows["training and TC radius"] == f"{PAPER_RADIUS['radius']:g} raw" == f"{ev['adversary_radius']:g} raw"
    assert rows["static grid"] == f"{ev['grid_size']}^3 points x {ev['episodes']} episode"
    assert rows["fixed adversaries"] == f"5 x {ev['fixed_episodes']}"
    cap, starts = f"{ev['adversary_steps']:,}", f"{ev['adversary_learning_starts']:,}"
    assert f"(at most {cap} steps, `learning_starts` {starts})" in rows["TC adversary"]
    assert "natures" not in ev  # every nature, the default
    assert rows["TC evaluation episodes"] == f"{ev['adversary_episodes']}, psi_0 ~ U(Psi)"
    assert "adversary_start_grid" not in ev
    assert f"six methods ({', '.join(HOPPER_METHODS)})" in " ".join(section.split())
    assert f"seeds 0-{max(grid.seeds)} paired" in section


def test_the_pendulum_deviations_table_is_the_presets():
    from tcmdp.deep.sweep.presets import PENDULUM, PENDULUM_L

    text = PROTOCOL.read_text()
    table = text[text.index("<!-- deviations-table") : text.index("## Sizes on Hopper-v5")]
    rows = {r[0]: r[2] for r in re.findall(r"^\| ([^|]+?) \| ([^|]+?) \| ([^|]+?) \|", table, re.M)}
    main = PENDULUM.grids[0]
    ev = PENDULUM.eval
    budgets = "; ".join(
        f"{g.train['steps']:,} for {' and '.join(g.methods)}" for g in PENDULUM.grids[1:] if g.report == "main"
    )
    assert rows["training steps"] == f"{main.train['steps']:,}; {budgets}"
    assert rows["`learning_starts`"] == f"{main.td3['learning_starts']:,}"
    assert rows["episode length"] == str(ev["horizon"]) == "200"
    assert rows["training and TC radius"] == f"{PENDULUM_L:g} normalised" == f"{ev['adversary_radius']:g} normalised"
    assert rows["static grid"] == f"{ev['grid_size']} per parameter (10^2), {ev['episodes']} episodes"
    assert rows["fixed adversaries"] == f"5 x {ev['fixed_episodes']} of {ev['horizon']} steps"
    cap, starts = f"{ev['adversary_steps']:,}", f"{ev['adversary_learning_starts']:,}"
    assert f"at most {cap} steps, `learning_starts` {starts}" in rows["TC adversary"]
    # The archive's natures, pinned in the preset; the default has since gained the natures that plan to the end.
    assert (
        ev["natures"] == "learned,planning,zero"
        and ProtocolSettings().flat()["natures"] == "learned,planning,horizon,search,zero"
    )
    points = ev["adversary_start_grid"] ** 2
    assert rows["TC evaluation episodes"].startswith(f"{points * ev['adversary_episodes']}: the static grid's first")
    assert "its 10^2 points" in rows["TC evaluation episodes"] and ev["adversary_start_grid"] == ev["grid_size"]
    assert rows["seeds"].startswith(f"{len(main.seeds)} (0-{max(main.seeds)},") and main.seeds == tuple(range(10))
