"""``tcmdp evaluate``: the paper's evaluation protocols on a trained run or on any saved policy.

- ``tcmdp evaluate RUN_DIR``: a ``tcmdp train`` run; results in ``RUN_DIR/eval/``.
- ``tcmdp evaluate --policy sb3:PATH.zip --env Hopper-v5 [--variant V] [--out DIR]``: a Stable-Baselines3 model;
  results in ``DIR`` (default ``PATH-eval/`` beside the file).

Results go to ``{static,fixed,tc_worst}.json`` (with the settings they were computed under); each protocol
resumes from its partial results, and a protocol already finished with the same settings is not redone. The
options are the fields of :class:`~tcmdp.deep.evaluation.api.Evaluation` and
:class:`~tcmdp.deep.evaluation.api.ProtocolSettings` (:mod:`tcmdp.options`); the work is
:func:`tcmdp.deep.evaluation.api.evaluate_run`, the Python API.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from tcmdp.ball import UNITS
from tcmdp.deep.evaluation.api import Evaluation, ProtocolSettings, evaluate_run
from tcmdp.deep.evaluation.protocol import PROTOCOLS
from tcmdp.options import add_options, field_docs, given_options, path_arg, plain


@dataclass(frozen=True)
class EvaluateCommand:
    """The options of ``tcmdp evaluate`` beside :class:`Evaluation` and :class:`ProtocolSettings`."""

    progress: bool = True
    """Progress bars (--no-progress for logs)."""


# The help's groups of ProtocolSettings fields; a field in none of them is listed with the general options.
_GROUPS = {
    "static": ("grid_size", "episodes", "n_envs"),
    "fixed adversaries": ("fixed_radius", "fixed_units", "horizon", "fixed_episodes"),
    "tc worst case": (
        "adversary_steps",
        "adversary_learning_starts",
        "adversary_score_every",
        "adversary_score_episodes",
        "adversary_patience",
        "adversary_tolerance",
        "adversary_radius",
        "adversary_units",
        "adversary_episodes",
        "adversary_start_grid",
        "natures",
        "planning_horizon",
        "planning_samples",
        "horizon_replan_every",
        "horizon_samples",
        "search_segments",
        "search_rollouts",
    ),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``tcmdp evaluate`` options: one per field of ``Evaluation`` and of ``ProtocolSettings``."""
    parser.add_argument("run_dir", type=path_arg, nargs="?", help=plain(field_docs(Evaluation)["run_dir"]))
    add_options(
        parser, Evaluation, exclude=("run_dir", "static_chunk"), extra={"protocol": {"choices": (*PROTOCOLS, "all")}}
    )
    add_options(parser, EvaluateCommand)
    grouped = [name for names in _GROUPS.values() for name in names]
    add_options(parser, ProtocolSettings, exclude=grouped)
    for title, names in _GROUPS.items():
        group = parser.add_argument_group(title)
        add_options(
            group,
            ProtocolSettings,
            only=names,
            extra={
                "adversary_units": {"choices": UNITS},
                "fixed_units": {"choices": ("normalized",)},
                # TD3Config's own help speaks of the agent's training.
                "adversary_learning_starts": {
                    "help": "The adversary's random steps before it learns (at most a quarter of its steps)."
                },
            },
        )
        if title == "static":
            add_options(group, Evaluation, only=("static_chunk",), extra={"static_chunk": {"metavar": "START"}})


def main(args: argparse.Namespace) -> int:
    # Every size is checked, whichever protocols run, so a bad one is an error before any work starts.
    sizes = ProtocolSettings(**given_options(ProtocolSettings, args))
    command = EvaluateCommand(**given_options(EvaluateCommand, args))
    evaluate_run(Evaluation(**given_options(Evaluation, args)), sizes, progress=command.progress, log=print)
    return 0
