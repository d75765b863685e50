"""Train one run directory end to end: :func:`train_run`, the counterpart of ``evaluate_run``.

Every caller that trains a run (``tcmdp train``, a sweep's training task, a notebook's small agent) goes through
the same sequence: take the run directory's lock, prepare it (a fresh run) or check what it holds (a resumed
one), train, and record the finished training in ``done.json``, so that a later caller with the same config
finds the run done instead of training it again.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tcmdp.deep.train.checkpoint import AGENTS, CHECKPOINT
from tcmdp.deep.train.config import TrainConfig
from tcmdp.deep.train.loop import Trainer
from tcmdp.deep.train.rundir import DONE, is_done, mark_done, prepare_run_dir, restart_unfinished
from tcmdp.io import RunLock, when_unlocked

MODES = ("fresh", "resume", "auto")


@dataclass(frozen=True)
class TrainOutcome:
    """What :func:`train_run` did.

    Attributes
    ----------
    status : str
        ``"done"`` (trained to ``cfg.steps``, ``done.json`` written), ``"interrupted"`` (SIGINT or SIGTERM: the
        checkpoint is saved and the run resumes) or ``"already done"`` (``done.json`` records this config:
        nothing trained).
    step : int
        The env step the run stands at.
    started_at : int
        The env step this call started from (0 for a fresh run).
    signal : int or None
        The signal that interrupted it.
    """

    status: str
    step: int
    started_at: int
    signal: int | None = None


def train_run(
    cfg: TrainConfig,
    out: str | os.PathLike,
    mode: str = "auto",
    overwrite: bool = False,
    progress: bool = True,
    callback: Callable[[Trainer, dict[str, Any]], None] | None = None,
    holder: str = "train_run",
    lock_wait: float = 0.0,
) -> TrainOutcome:
    """Train the run in ``out`` to ``cfg.steps``, under the directory's lock, and mark it done.

    Parameters
    ----------
    cfg : TrainConfig
        The run's config.
    out : path
        The run directory.
    mode : {"auto", "fresh", "resume"}
        ``"fresh"``: a new run (:func:`~tcmdp.deep.train.rundir.prepare_run_dir`; a directory holding anything
        is refused unless ``overwrite``). ``"resume"``: continue the checkpoint in ``out`` (``tcmdp train
        --resume``; ``cfg`` is the run's saved config, its steps possibly extended). ``"auto"``: what a sweep
        does, so that any stop is resumed by calling again: a run whose ``done.json`` records ``cfg`` is left
        as it is; one with a checkpoint continues when its config matches ``cfg`` (``steps`` may grow, the
        device may differ), else ``ValueError``; one killed before its first checkpoint starts over, unless it
        holds results, which are never deleted without ``overwrite``.
    overwrite : bool
        With ``"fresh"``: replace the run ``out`` holds. With ``"auto"``: replace a run of another config, or
        one that cannot continue, instead of refusing it (a finished or resumable run of ``cfg`` is kept).
    progress : bool
        A progress bar.
    callback : callable or None
        ``callback(trainer, row)`` after each metrics row (a sweep's heartbeat).
    holder : str
        What holds the lock, named to a second writer.
    lock_wait : float
        Seconds to wait for the lock when another process holds it (a retried task whose killed predecessor
        the kernel has not released yet), then :class:`~tcmdp.io.RunLocked` naming the holder.

    Returns
    -------
    TrainOutcome
        The status and the steps.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
    out = Path(out)
    if mode == "resume" and not (out / "config.json").is_file():
        raise ValueError(f"resume directory {out} has no config.json (is it a run directory?)")
    with when_unlocked(RunLock(out, holder, scratch=(AGENTS,)).acquire, lock_wait):
        if mode == "auto" and is_done(out, cfg):  # also when its checkpoints were removed to save disk
            return TrainOutcome("already done", cfg.steps, cfg.steps)
        resume = mode == "resume" or (mode == "auto" and (out / CHECKPOINT).is_file() and same_run(out, cfg, overwrite))
        if mode == "fresh" or (mode == "auto" and overwrite and not resume):
            cfg.check_learns()
            cfg.td3.require_memory()
            prepare_run_dir(out, cfg, overwrite=overwrite)
        elif not resume:  # a run killed before its first checkpoint starts over; one with results is refused
            restart_unfinished(out, cfg)
        (out / DONE).unlink(missing_ok=True)
        trainer = Trainer(cfg, out, resume=resume, progress=progress)
        first = trainer.step
        status = trainer.run(callback=callback)
        if status == "done":
            mark_done(out, cfg)
    return TrainOutcome(status, trainer.step, first, trainer.stop_signal)


def same_run(out: Path, cfg: TrainConfig, overwrite: bool) -> bool:
    """Whether the run ``out`` holds was configured as ``cfg`` (``steps`` may grow, the device may differ), so that
    training continues it; when it was not, ``False`` with ``overwrite`` (the run is replaced), else
    ``ValueError``: training on would mix two runs in one directory."""
    if not (out / "config.json").is_file():
        return True  # a checkpoint without its config: the checkpoint's own checks name what is wrong
    saved = TrainConfig.from_json(out / "config.json")
    mine, theirs = dataclasses.asdict(cfg), dataclasses.asdict(saved)
    differ = sorted(k for k in mine if k not in ("steps", "device") and mine[k] != theirs[k])
    if not differ and cfg.steps >= saved.steps:
        return True
    if overwrite:
        return False
    what = differ or [f"steps {cfg.steps} < {saved.steps}"]
    raise ValueError(f"{out} holds a run of another config ({what}); move it away or use another --out")
