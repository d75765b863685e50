"""Command-line options generated from dataclass fields: names, types, defaults, help and what was given."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import pytest

from tcmdp.options import Nest, add_options, field_docs, flat_fields, flatten, given_options, nest, plain, unflatten


@dataclasses.dataclass
class Settings:
    """A settings class as the commands have them."""

    steps: int = 1_000
    """Env steps in total.

    A second paragraph stays out of the help."""
    rate: float = 3e-4
    """Step size, in ``units`` (50% of a :class:`~x.Thing`)."""
    out: Path | None = None
    """Where the results go."""
    fast: bool = False
    """Skip the slow part."""
    progress: bool = True
    """A progress bar."""
    undocumented: str = "x"


def parser_for(cls=Settings, **kwargs) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="demo", exit_on_error=False)
    add_options(parser, cls, **kwargs)
    return parser


def test_field_docs_reads_the_string_under_each_field():
    docs = field_docs(Settings)
    assert docs["steps"] == "Env steps in total.\n\nA second paragraph stays out of the help."
    assert docs["fast"] == "Skip the slow part."
    assert "undocumented" not in docs


def test_plain_keeps_the_first_paragraph_without_markup():
    assert plain(field_docs(Settings)["rate"]) == "Step size, in units (50% of a x.Thing)."
    assert plain(field_docs(Settings)["steps"]) == "Env steps in total."


def test_each_field_is_an_option_with_its_type_and_the_dataclass_default_in_its_help():
    parser = parser_for()
    help_ = " ".join(parser.format_help().split())
    assert "--steps STEPS Env steps in total. (default: 1000)" in help_
    assert "(50% of a x.Thing). (default: 0.0003)" in help_
    assert "--out OUT Where the results go." in help_ and "(default: None)" not in help_
    assert "--fast Skip the slow part." in help_ and "(default: False)" not in help_
    assert "--progress, --no-progress A progress bar. (default: True)" in help_
    args = parser.parse_args(["--steps", "7", "--out", "here", "--fast", "--no-progress"])
    assert (args.steps, args.out, args.fast, args.progress) == (7, Path("here"), True, False)


def test_given_options_are_only_those_on_the_command_line():
    parser = parser_for()
    assert given_options(Settings, parser.parse_args([])) == {"fast": False, "progress": True}
    given = given_options(Settings, parser.parse_args(["--rate", "0.1"]), exclude=("fast",))
    assert given == {"rate": 0.1, "progress": True}
    assert Settings(**given) == Settings(rate=0.1)


def test_only_exclude_and_extra():
    parser = parser_for(only=("rate", "steps"), extra={"steps": {"choices": (1, 2), "help": "How many."}})
    help_ = " ".join(parser.format_help().split())
    assert "--steps {1,2} How many. (default: 1000)" in help_
    assert "--out" not in help_ and help_.index("--rate") < help_.index("--steps")
    with pytest.raises(argparse.ArgumentError, match="invalid choice: 3"):
        parser.parse_args(["--steps", "3"])
    assert "--steps" not in parser_for(exclude=("steps",)).format_help()
    with pytest.raises(ValueError, match=r"Settings has no fields \['nope'\]"):
        parser_for(exclude=("nope",))


def test_a_tuple_field_takes_one_or_more_values_and_comes_back_a_tuple():
    @dataclasses.dataclass(frozen=True)
    class Many:
        radii: tuple[float, ...] = (0.0, 0.1)
        """TC radii L."""

    parser = parser_for(Many)
    assert "--radii RADII [RADII ...] TC radii L. (default: 0.0 0.1)" in " ".join(parser.format_help().split())
    assert given_options(Many, parser.parse_args([])) == {}
    given = given_options(Many, parser.parse_args(["--radii", "0.5", "2"]))
    assert given == {"radii": (0.5, 2.0)} and Many(**given) == Many(radii=(0.5, 2.0))


def test_an_extra_type_picks_the_form_a_command_takes_of_a_field_of_several():
    @dataclasses.dataclass
    class Grid:
        n_psi: int | tuple[int, int] = 11
        """Grid points per dimension."""

    with pytest.raises(TypeError, match="Grid.n_psi: a command-line option needs"):
        parser_for(Grid)
    args = parser_for(Grid, extra={"n_psi": {"type": int}}).parse_args(["--n-psi", "5"])
    assert given_options(Grid, args) == {"n_psi": 5}


@dataclasses.dataclass(frozen=True)
class Inner:
    """A nested config."""

    rate: float = 0.5
    """Step size."""
    seed: int = 0
    """Seed."""

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"rate must be > 0, got {self.rate!r}")


@dataclasses.dataclass(frozen=True)
class Middle:
    """A config holding one in turn."""

    steps: int = 10
    """Steps in total."""
    episodes: int = 2
    """Evaluation episodes."""
    kinds: tuple[str, ...] = ("a", "b")
    """Kinds played."""
    inner: Inner = dataclasses.field(default_factory=lambda: Inner(rate=0.25))
    """The inner settings."""


@dataclasses.dataclass(frozen=True)
class Outer:
    """Settings nesting a config under flat names."""

    size: int = 3
    """Grid points."""
    middle: Middle = dataclasses.field(
        default_factory=Middle,
        metadata=nest(
            Nest(
                "mid_",
                names={"episodes": "mid_evals", "kinds": "kinds"},
                joined=("kinds",),
                nests={"inner": Nest("inner_", exclude=("seed",))},
            )
        ),
    )
    """The nested config."""


def test_a_nested_config_is_options_under_its_flat_names_with_its_own_docs_and_defaults():
    assert list(flat_fields(Outer)) == ["size", "mid_steps", "mid_evals", "kinds", "inner_rate"]
    parser = parser_for(Outer)
    help_ = " ".join(parser.format_help().split())
    assert "--mid-evals MID_EVALS Evaluation episodes. (default: 2)" in help_
    assert "--kinds KINDS Kinds played. (default: a,b)" in help_
    assert "--inner-rate INNER_RATE Step size. (default: 0.25)" in help_  # the nested default's value
    assert "--inner-seed" not in help_
    args = parser.parse_args(["--mid-evals", "5", "--kinds", "b,a", "--inner-rate", "2"])
    outer = Outer(**given_options(Outer, args))
    assert outer == Outer(middle=Middle(episodes=5, kinds="b,a", inner=Inner(rate=2.0)))
    assert Outer(**given_options(Outer, parser.parse_args([]))) == Outer()


def test_flat_names_map_to_the_nested_settings_and_back():
    values = {"size": 4, "mid_steps": 7, "kinds": "a", "inner_rate": 1.5}
    outer = Outer(**unflatten(Outer, values))
    assert outer == Outer(size=4, middle=Middle(steps=7, kinds="a", inner=Inner(rate=1.5)))
    assert Outer(**unflatten(Outer, {"size": 4})).middle == Middle()  # a nested config given nothing keeps its default
    assert flatten(Outer()) == {"size": 3, "mid_steps": 10, "mid_evals": 2, "kinds": "a,b", "inner_rate": 0.25}
    assert Outer(**unflatten(Outer, flatten(outer))) == outer


def test_a_nested_configs_error_names_the_flat_name():
    with pytest.raises(ValueError, match=r"^inner_rate must be > 0, got -1$"):
        unflatten(Outer, {"inner_rate": -1})
    with pytest.raises(ValueError, match=r"Outer has no settings \['middle'\]"):
        unflatten(Outer, {"middle": Middle()})


def test_a_field_of_a_type_the_command_line_cannot_parse_is_an_error():
    @dataclasses.dataclass
    class Bad:
        sizes: list = dataclasses.field(default_factory=list)

    with pytest.raises(TypeError, match="Bad.sizes: a command-line option needs int, float, str, Path or bool"):
        parser_for(Bad)


def test_the_deep_commands_have_an_option_for_every_field():
    pytest.importorskip("torch")
    from tcmdp.deep.agents import TD3Config
    from tcmdp.deep.evaluation import cli as evaluate_cli
    from tcmdp.deep.evaluation.api import Evaluation, ProtocolSettings
    from tcmdp.deep.train import TrainConfig
    from tcmdp.deep.train import cli as train_cli

    for module, classes in ((train_cli, (TrainConfig, TD3Config)), (evaluate_cli, (Evaluation, ProtocolSettings))):
        parser = argparse.ArgumentParser()
        module.add_arguments(parser)
        dests = {a.dest for a in parser._actions}
        fields = {name for cls in classes for name in flat_fields(cls)}
        assert fields <= dests, fields - dests
    assert {"adversary_steps", "adversary_episodes", "natures", "planning_horizon", "search_rollouts"} <= dests
