"""``tcmdp train``: the command line of the trainer (parser, config from the options, resume checks, exit codes)."""

from __future__ import annotations

import argparse
import json
import os
import signal
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from tcmdp.ball import UNITS
from tcmdp.deep.agents import TD3Config
from tcmdp.deep.envs import ENV_NAMES
from tcmdp.deep.methods import METHODS, TC_BASES, VARIANTS, resolve_method
from tcmdp.deep.train.api import train_run
from tcmdp.deep.train.config import TrainConfig
from tcmdp.deep.train.loop import NonFiniteLoss
from tcmdp.deep.train.metrics import METRIC_FORMATS
from tcmdp.options import add_options, given_options


@dataclass(frozen=True)
class TrainCommand:
    """The options of ``tcmdp train`` beside the run's :class:`TrainConfig` and :class:`TD3Config`."""

    variant: str | None = None
    """Observation of a TC-* agent: vanilla (the default), stacked or oracle."""
    out: Path | None = None
    """Run directory (default runs/train/ENV/METHOD/seed-S)."""
    resume: Path | None = None
    """Continue the run in this directory from its checkpoint."""
    overwrite: bool = False
    """Replace the run in --out: delete its config, metrics, checkpoints, agent files, TensorBoard events and
    evaluation results first (other files stay). Without it a --out that holds anything is refused."""
    threads: int = 1
    """Torch CPU threads. One, because more threads stall when other processes share the cores (docs/training.md)."""
    progress: bool = True
    """A progress bar."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``tcmdp train`` options to ``parser``: one per field of :class:`TrainConfig`, :class:`TD3Config` and
    :class:`TrainCommand` (:mod:`tcmdp.options`)."""
    names = ", ".join(m for m in METHODS if not m.startswith(("Stacked-", "Oracle-TC")))
    add_options(
        parser,
        TrainConfig,
        extra={
            "env": {"help": f"One of {', '.join(ENV_NAMES)}."},
            "method": {"help": f"One of {names} (TC-* take --variant), or a full name of {list(METHODS)}; any case."},
            "radius_units": {"choices": UNITS},
            "metrics": {"choices": METRIC_FORMATS},
        },
    )
    add_options(parser.add_argument_group("TD3 hyper-parameters"), TD3Config)
    add_options(
        parser,
        TrainCommand,
        extra={"variant": {"type": str.lower, "choices": VARIANTS}, "resume": {"metavar": "DIR"}},
    )


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """A new run's config from the command line (unset options take the defaults).

    Parameters
    ----------
    args
        The parsed ``tcmdp train`` options.

    Returns
    -------
    TrainConfig
    """
    given = given_options(TrainConfig, args, exclude=("method",))
    method = resolve_method(TrainConfig.method if args.method is None else args.method, args.variant).name
    return TrainConfig(method=method, td3=TD3Config(**given_options(TD3Config, args)), **given)


def resumed_config(args: argparse.Namespace) -> TrainConfig:
    """The saved config of ``--resume DIR``; options given beside it must match it, except ``--steps`` (which
    may extend the run).

    Parameters
    ----------
    args
        The parsed ``tcmdp train`` options, ``args.resume`` set.

    Returns
    -------
    TrainConfig
        The saved config, ``steps`` extended when ``--steps`` asks for more.
    """
    path = args.resume / "config.json"
    if not path.exists():
        raise ValueError(f"resume directory {args.resume} has no config.json")
    cfg = TrainConfig.from_json(path)
    saved = asdict(cfg)
    given = given_options(TrainConfig, args, exclude=("method", "steps"))
    given.update({f"td3.{k}": v for k, v in given_options(TD3Config, args).items()})
    if args.method is not None or args.variant is not None:
        base = args.method
        if base is None:  # only --variant: it applies to the saved method's TC base
            base = cfg.method
            if base.endswith(TC_BASES):
                base = base.removeprefix("Stacked-").removeprefix("Oracle-")
        given["method"] = resolve_method(base, args.variant).name
    for key, value in given.items():
        have = saved["td3"][key[4:]] if key.startswith("td3.") else saved[key]
        if have != value:
            raise ValueError(f"--resume {args.resume}: its config.json has {key}={have!r}, but {value!r} was given")
    if args.out is not None and args.out.resolve() != args.resume.resolve():
        raise ValueError(f"--out {args.out} contradicts --resume {args.resume}")
    if args.steps is not None:
        if args.steps < cfg.steps:
            raise ValueError(f"--steps {args.steps} is below the run's configured steps={cfg.steps}")
        cfg.steps = args.steps
    return cfg


def main(args: argparse.Namespace) -> int:
    """Run ``tcmdp train``; returns the exit code (0 done, 1 non-finite loss, 128 + signal when interrupted)."""
    if args.resume is not None:
        cfg, out = resumed_config(args), args.resume
    else:
        cfg = config_from_args(args)
        out = args.out or Path("runs/train") / cfg.env / cfg.method / f"seed-{cfg.seed}"
    command = TrainCommand(**given_options(TrainCommand, args))
    if command.overwrite and args.resume is not None:
        raise ValueError("--overwrite replaces a run and --resume continues it: give one of them")
    cores = os.cpu_count() or 1
    if not 1 <= command.threads <= cores:  # more threads than cores only fight each other (or fail to start)
        raise ValueError(f"--threads must be in [1, {cores}] (this machine's cores), got {command.threads}")
    torch.set_num_threads(command.threads)
    print(json.dumps(asdict(cfg), indent=2))
    # One writer per run directory: a second 'tcmdp train' on it stops at the lock, before it deletes or appends
    # anything (and the emptiness test of a fresh run cannot race with another process writing there).
    mode = "fresh" if args.resume is None else "resume"
    try:
        done = train_run(cfg, out, mode, overwrite=command.overwrite, progress=command.progress, holder="tcmdp train")
    except NonFiniteLoss as exc:
        print(f"tcmdp train: error: {exc}")
        return 1
    if done.status == "interrupted":
        print(f"interrupted at step {done.step}; checkpoint saved; continue with: tcmdp train --resume {out}")
        return 128 + int(done.signal or signal.SIGINT)
    print(f"finished {done.step} steps; run directory: {out}")
    print(next_commands(out))
    return 0


def next_commands(out: Path) -> str:
    """What to run on a finished run directory: the evaluation protocols, the report, TensorBoard.

    Parameters
    ----------
    out
        The run directory.

    Returns
    -------
    str
        The lines ``tcmdp train`` prints when it finishes.
    """
    return "\n".join(
        [
            "next:",
            f"  tcmdp evaluate {out}   # the paper's three protocols, results in {out / 'eval'}",
            f"  tcmdp report {out} --out {out / 'report'}   # tables and figures",
            f"  tensorboard --logdir {out / 'tb'}",
        ]
    )
