"""The run directory's life cycle: preparing a fresh one (the one step that removes a previous run's files, and only
when told to), its ``config.json`` with the run's id, and the one marker of a finished training, ``done.json``."""

from __future__ import annotations

import dataclasses
import os
import shutil
import uuid
from pathlib import Path

from tcmdp.deep.train.checkpoint import AGENTS, CHECKPOINT, PREVIOUS
from tcmdp.deep.train.config import RUN_ID, TrainConfig
from tcmdp.deep.train.metrics import METRIC_FORMATS
from tcmdp.io import RunLock, atomic_write_json, is_temporary, read_json

# The marker of a finished training: the config it finished, written once the last checkpoint is on disk.
DONE = "done.json"
# What a run writes into its directory (evaluation adds eval/); overwrite removes exactly these.
RUN_FILES = ("config.json", CHECKPOINT, PREVIOUS, DONE, *(f"metrics.{fmt}" for fmt in METRIC_FORMATS))
RUN_DIRS = (AGENTS, "tb", "eval")
# What a run that got past its first checkpoint leaves: results that a restart from step 0 would destroy.
RESULTS = (CHECKPOINT, PREVIOUS, DONE, AGENTS, "eval")


def prepare_run_dir(out: str | os.PathLike, cfg: TrainConfig, overwrite: bool = False) -> Path:
    """Make ``out`` a fresh run directory for ``cfg``: it then holds only ``config.json`` (with a new ``run_id``).

    Parameters
    ----------
    out
        The run directory; created if absent.
    cfg
        The run's config, written to ``out/config.json``.
    overwrite
        Remove a previous run's files (config, metrics, both checkpoints, agent files, TensorBoard events,
        evaluation results) first; other files stay. Without it a directory holding anything (its lock aside)
        refuses with ``ValueError`` and nothing is touched.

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
            f"run directory {str(out)!r} is not empty (holds {', '.join(held[:5])}{', ...' if len(held) > 5 else ''}):"
            " continue its run with --resume (resume=True), replace it with --overwrite (overwrite=True), or pick"
            " another directory"
        )
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    for name in RUN_DIRS:
        shutil.rmtree(out / name, ignore_errors=True)
    write_config(out, cfg, uuid.uuid4().hex)
    return out


def restart_unfinished(out: str | os.PathLike, cfg: TrainConfig) -> Path:
    """:func:`prepare_run_dir` with ``overwrite`` for a run killed before its first checkpoint (its metrics and
    events are all it has, and a restart replays them); ``ValueError`` naming ``out`` when it holds results
    (a checkpoint, agent files, evaluation results, ``done.json``), which a restart would destroy.

    Parameters
    ----------
    out
        The run directory.
    cfg
        The run's config.

    Returns
    -------
    Path
        ``out``.
    """
    out = Path(out)
    kept = [name for name in RESULTS if _holds(out / name)]
    if kept:
        raise ValueError(
            f"run directory {str(out)!r} holds results ({', '.join(kept)}) but no {CHECKPOINT} to continue from:"
            f" training it to steps={cfg.steps} would start over and delete them; move it away to retrain"
        )
    return prepare_run_dir(out, cfg, overwrite=True)


def _holds(path: Path) -> bool:
    """Whether ``path`` holds a result: a file, or a folder with a file in it that is not a temporary (a folder
    made empty by a write that failed, a full disk say, holds nothing a restart would destroy)."""
    if not path.is_dir() or path.is_symlink():
        return path.exists() or path.is_symlink()
    return any(p.is_symlink() or not (p.is_dir() or is_temporary(p.name)) for p in path.rglob("*"))


def write_config(out: str | os.PathLike, cfg: TrainConfig, run: str | None) -> None:
    """Write ``out/config.json``: the fields of ``cfg`` and the run's id ``run`` (``None``: a run from before ids).

    Parameters
    ----------
    out
        The run directory.
    cfg
        The run's config.
    run
        The run's id, as :func:`run_id` reads it back.
    """
    atomic_write_json(Path(out) / "config.json", {**dataclasses.asdict(cfg), RUN_ID: run})


def run_id(out: str | os.PathLike) -> str | None:
    """The id of the run in ``out`` (``config.json``'s ``run_id``), ``None`` for a run written before runs had one.

    Parameters
    ----------
    out
        A run directory.

    Returns
    -------
    str or None
        The id every checkpoint of the run records.
    """
    return read_json(Path(out) / "config.json", "restore it, or train a new run in another directory").get(RUN_ID)


def check_fresh(out: Path, cfg: TrainConfig) -> None:
    """``ValueError`` unless ``out`` was prepared by :func:`prepare_run_dir` for ``cfg`` and holds no run yet."""
    path = out / "config.json"
    saved = read_json(path, "prepare the directory again") if path.is_file() else None
    if not isinstance(saved, dict) or {k: v for k, v in saved.items() if k != RUN_ID} != cfg.to_json():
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
    return path.is_file() and read_json(path, "remove it; the run resumes from its checkpoint") == _trained_as(cfg)
