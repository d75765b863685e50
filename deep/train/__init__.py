"""Training: one TD3-family method on a parametric env, kept in a resumable run directory (``tcmdp train``).

- :mod:`~tcmdp.deep.train.api`: :func:`train_run`, a run directory trained end to end (lock, prepare or resume,
  train, ``done.json``), what ``tcmdp train`` and the sweep's tasks call;
- :mod:`~tcmdp.deep.train.config`: :class:`TrainConfig` and its validation;
- :mod:`~tcmdp.deep.train.rundir`: :func:`prepare_run_dir`, the explicit step that makes a fresh run directory;
- :mod:`~tcmdp.deep.train.loop`: :class:`Trainer`, the training loop;
- :mod:`~tcmdp.deep.train.metrics`: the metrics file, and :func:`read_metrics`, its one reader;
- :mod:`~tcmdp.deep.train.checkpoint`: checkpoints, agent files and :func:`load_agent`;
- :mod:`~tcmdp.deep.train.cli`: the ``tcmdp train`` command line.

A run from Python (called again after any stop, it continues; once done, it does nothing)::

    cfg = TrainConfig(env="Pendulum-v1", method="TC-RARL", steps=10_000)
    train_run(cfg, "runs/x")

Every name is imported on first use: loading an agent (``from tcmdp.deep.train import load_agent``) does not
import the trainer, and reading metrics (:func:`read_metrics`) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # what static tools (type checkers, API docs) see; at run time __getattr__ imports on use
    from tcmdp.deep.train.api import TrainOutcome, train_run
    from tcmdp.deep.train.checkpoint import agent_file, load_agent
    from tcmdp.deep.train.cli import add_arguments, main
    from tcmdp.deep.train.config import TrainConfig
    from tcmdp.deep.train.loop import NonFiniteLoss, Trainer
    from tcmdp.deep.train.metrics import read_metrics
    from tcmdp.deep.train.rundir import prepare_run_dir

_LAZY = {
    "train_run": "api",
    "TrainOutcome": "api",
    "TrainConfig": "config",
    "prepare_run_dir": "rundir",
    "Trainer": "loop",
    "NonFiniteLoss": "loop",
    "read_metrics": "metrics",
    "agent_file": "checkpoint",
    "load_agent": "checkpoint",
    "add_arguments": "cli",
    "main": "cli",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "NonFiniteLoss",
    "TrainConfig",
    "TrainOutcome",
    "Trainer",
    "add_arguments",
    "agent_file",
    "load_agent",
    "main",
    "prepare_run_dir",
    "read_metrics",
    "train_run",
]
