"""The run directory's life cycle: preparing a fresh one (the one step that removes a previous run's files, and only
when told to), and the one marker of a finished training, ``done.json``."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

from tcmdp.deep.train.checkpoint import AGENTS, CHECKPOINT
from tcmdp.deep.train.config import TrainConfig
from tcmdp.deep.train.metrics import METRIC_FORMATS
from tcmdp.io import RunLock, atomic_write_json

# The marker of a finished training: the config it finished, written once the last checkpoint is on disk.
DONE = "done.json"
# What a run writes into its directory (evaluation adds eval/); overwrite removes exactly these.
RUN_FILES = ("config.json", CHECKPOINT, DONE, *(f"metrics.{fmt}" for fmt in METRIC_FORMATS))
RUN_DIRS = (AGENTS, "tb", "eval")


def prepare_run_dir(out: str | os.PathLike, cfg: TrainConfig, overwrite: bool = False) -> Path:
    """Make ``out`` a fresh run directory for ``cfg``: it then holds only ``config.json``.

    Parameters
    ----------
    out
        The run directory; created if absent.
    cfg
        The run's config, written to ``out/config.json``.
    overwrite
        Remove a previous run's files (config, metrics, checkpoint, agent files, TensorBoard events,
        evaluation results) first. Without it a directory holding anything refuses with ``ValueError``.

    Returns
    -------
    Path
        ``out``.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"run directory {str(out)!r} is a file, not a directory")
    held = sorted(p.name for p in out.iterdir() if p.name != RunLock.FILE) if out.is_dir() else []
    if held and not overwrite:
        raise ValueError(
            f"run directory {str(out)!r} is not empty (holds {', '.join(held[:5])}{', ...' if len(held) > 5 else ''});"
            " resume it, pick another directory, or pass overwrite=True to replace its run"
        )
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    for name in RUN_DIRS:
        shutil.rmtree(out / name, ignore_errors=True)
    atomic_write_json(out / "config.json", dataclasses.asdict(cfg))
    return out


def check_fresh(out: Path, cfg: TrainConfig) -> None:
    """``ValueError`` unless ``out`` was prepared by :func:`prepare_run_dir` for ``cfg`` and holds no run yet."""
    path = out / "config.json"
    if not path.is_file() or json.loads(path.read_text()) != cfg.to_json():
        raise ValueError(
            f"run directory {str(out)!r} is not prepared for this config: call prepare_run_dir(out, cfg) first"
            " (or resume=True to continue the run it holds)"
        )
    written = [name for name in (*RUN_FILES[1:], *RUN_DIRS) if (out / name).exists()]
    if written:
        raise ValueError(
            f"run directory {str(out)!r} already holds a run ({', '.join(written)}): resume it, or prepare it"
            " again with overwrite=True"
        )


def _trained_as(cfg: TrainConfig) -> dict:
    # Where a run was trained (its device) does not change what was trained.
    return {k: v for k, v in cfg.to_json().items() if k != "device"}


def mark_done(out: str | os.PathLike, cfg: TrainConfig) -> None:
    """Record that the run in ``out`` finished training ``cfg`` (``out/done.json``, written atomically).

    Parameters
    ----------
    out
        The run directory, whose training has returned ``"done"``.
    cfg
        The config it finished.
    """
    atomic_write_json(Path(out) / DONE, _trained_as(cfg))


def is_done(out: str | os.PathLike, cfg: TrainConfig) -> bool:
    """Whether ``out`` holds a finished training of ``cfg`` (every field but the device equal).

    Parameters
    ----------
    out
        A run directory.
    cfg
        The config asked for.

    Returns
    -------
    bool
        True iff ``out/done.json`` records exactly this config; a run trained further, or under another config, is
        not done for ``cfg``.
    """
    path = Path(out) / DONE
    return path.is_file() and json.loads(path.read_text()) == _trained_as(cfg)
