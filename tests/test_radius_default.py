"""One default L, with its units, at every entry point that takes a radius (docs/protocol.md#one-unit-for-l)."""

import argparse
import importlib
import inspect

import gymnasium
import pytest

from tcmdp import Ball, make_schedule
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS
from tcmdp.cli import SUBCOMMANDS

DEFAULT = (DEFAULT_RADIUS, DEFAULT_UNITS)


def parsed(subcommand, argv):
    parser = argparse.ArgumentParser()
    importlib.import_module(SUBCOMMANDS[subcommand][0]).add_arguments(parser)
    return parser.parse_args(argv)


def entry_points():
    """(name, (radius, units)) of every entry point's default radius."""
    from tcmdp.deep.envs import make_env
    from tcmdp.deep.evaluation.api import ProtocolSettings
    from tcmdp.deep.evaluation.fixed import evaluate_fixed
    from tcmdp.deep.train import TrainConfig
    from tcmdp.deep.train.cli import config_from_args
    from tcmdp.options import given_options
    from tcmdp.theory.cli import command_of

    def ball_of(env):
        ball = env.get_wrapper_attr("ball")
        env.close()
        return ball.radius, ball.units

    fixed = inspect.signature(evaluate_fixed).parameters
    # The CLIs build their configs as their main() does: an option left out takes the field's default.
    train = config_from_args(parsed("train", []))
    evaluate = ProtocolSettings(**given_options(ProtocolSettings, parsed("evaluate", ["run"])))
    sizes = ProtocolSettings()
    yield "Ball", (DEFAULT_RADIUS, Ball(DEFAULT_RADIUS).units)
    yield "make_env", ball_of(make_env("Pendulum-v1", nature="tc"))
    yield "gymnasium id", ball_of(gymnasium.make("tcmdp/Pendulum-v1", nature="tc"))
    yield "make_schedule", (inspect.signature(make_schedule).parameters["radius"].default, DEFAULT_UNITS)
    yield "tcmdp schedules", (parsed("schedules", []).radius, DEFAULT_UNITS)
    yield "TrainConfig", (TrainConfig().radius, TrainConfig().radius_units)
    yield "tcmdp train", (train.radius, train.radius_units)
    yield "evaluate_fixed", (fixed["radius"].default, fixed["units"].default)
    yield "ProtocolSettings.fixed", (sizes.fixed_radius, sizes.fixed_units)
    # ProtocolSettings holds an AdversaryConfig: its default is the adversary's own.
    yield "ProtocolSettings.adversary", (sizes.adversary.radius, sizes.adversary.units)
    yield "tcmdp evaluate --fixed-*", (evaluate.fixed_radius, evaluate.fixed_units)
    yield "tcmdp evaluate --adversary-*", (evaluate.adversary.radius, evaluate.adversary.units)
    # tcmdp theory solve solves at a list of radii by default: the shared default L must be among them (the
    # list itself, when it is not, fails the comparison), in the shared units.
    theory = command_of(parsed("theory", ["solve"]))
    yield "tcmdp theory solve", (DEFAULT_RADIUS if DEFAULT_RADIUS in theory.radii else theory.radii, theory.units)


@pytest.mark.parametrize(("name", "default"), list(entry_points()))
def test_every_entry_point_shares_one_default_radius_with_its_units(name, default):
    assert default == DEFAULT, name


def test_the_paper_presets_keep_the_papers_radius():
    from tcmdp.deep.sweep.presets import PRESETS

    for name in ("paper", "pendulum-paper-radius"):
        spec = PRESETS[name]
        assert (spec.eval["adversary_radius"], spec.eval["adversary_units"]) == (0.001, "raw"), name
        for run in spec.runs():
            assert run.config["radius_units"] == "raw", run.key
            if run.grid != "radius-ablation":
                assert run.config["radius"] == 0.001, run.key


def test_the_pendulum_preset_matches_the_papers_reach_per_episode():
    import numpy as np

    from tcmdp import param_space
    from tcmdp.deep.sweep.presets import PAPER_ENVS, PRESETS

    paper = Ball(0.001, units="raw")
    median = np.median(np.concatenate([paper.reach(param_space(e), 1000) for e in PAPER_ENVS]))
    spec = PRESETS["pendulum"]
    L, units = spec.eval["adversary_radius"], spec.eval["adversary_units"]
    assert units == "normalized"
    np.testing.assert_allclose(Ball(L).reach(param_space("Pendulum-v1"), 200), median, rtol=5e-3)
    radii = {(run.grid, run.config["radius"], run.config["radius_units"]) for run in spec.runs()}
    main = {r for r in radii if r[0] == "main"}
    assert main == {("main", L, "normalized")}
    ablation = sorted(r[1] for r in radii if r[0] == "radius-ablation")
    np.testing.assert_allclose(ablation, [L, 10 * L, 100 * L], rtol=5e-3)


def test_the_schedules_refuse_a_radius_in_raw_units():
    from tcmdp import param_space
    from tcmdp.deep.evaluation.api import ProtocolSettings

    with pytest.raises(ValueError, match="fixed_units must be 'normalized'"):
        ProtocolSettings(fixed_units="raw")
    with pytest.raises(ValueError, match="ball units must be 'normalized' for the cosine schedule"):
        make_schedule("cosine", param_space("Pendulum-v1"), ball=Ball(0.1, units="raw"))
