"""The work of one sweep task, run in a Ray worker: train one run, or run one evaluation protocol (or one shard
of the static grid) on a trained run.

Every task first writes its record ``DIR/tasks/<task>.json`` (Ray node, host, process id, GPUs, attempt, start
time, progress, and for a training the step it resumed from; the end time when it finishes): that checks the
worker can write ``--out`` and lets the driver show what runs where. A task retried after its worker died, or
after a training stopped by SIGTERM (:class:`Preempted`), picks up where the run's checkpoint or the protocol's
partial file left it.
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from tcmdp.io import atomic_write_json, no_room, when_unlocked

# How long a retried task waits for the lock of its run directory (a training) or of its eval/ (an evaluation):
# the attempt it replaces may still hold it, a worker of a lost node dying, or (on NFS) a dead client's lock that
# the server keeps until its lease ends.
RETRY_LOCK_WAIT_S = 180.0


class OutNotWritable(RuntimeError):
    """The worker cannot write the sweep's ``--out`` directory."""


class OutNotShared(RuntimeError):
    """The worker's ``--out`` is another directory than the driver's: a node with a disk of its own at that path
    (one that joined the cluster after the driver probed every node)."""


class Preempted(RuntimeError):
    """The training was stopped by a signal (SIGTERM from ``ray stop``, Slurm or a spot preemption; SIGINT) and
    checkpointed: the driver submits the task again, and it resumes from that checkpoint."""


def record_path(out: Path, task_id: str) -> Path:
    """Where the record of ``task_id`` lives (one flat file per task)."""
    return Path(out) / "tasks" / (task_id.replace("/", "__").replace(":", "--") + ".json")


def read_record(out: Path, task_id: str) -> dict[str, Any]:
    """The task's record, or ``{}`` if it has none (or a torn one: records are rewritten atomically)."""
    try:
        return json.loads(record_path(out, task_id).read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def where() -> dict[str, Any]:
    """The Ray node id, host, process id and GPUs (the ids Ray assigned, and ``CUDA_VISIBLE_DEVICES`` as Ray set
    it) of this worker; the node id and GPUs are ``None`` outside a Ray worker."""
    import ray

    in_ray = ray.is_initialized()
    context = ray.get_runtime_context() if in_ray else None
    return {
        "node": context.get_node_id() if in_ray else None,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "gpus": [str(g) for g in context.get_accelerator_ids().get("GPU", [])] if in_ray else None,
        "cuda_visible_devices": os.environ.get("CUDA_VISIBLE_DEVICES"),
    }


def share_mark(out: str | Path, token: str) -> Path:
    """The file ``DIR/.probe/TOKEN`` (its text the token) that the driver writes for a sweep's invocation: a
    worker that reads it shares ``--out`` with the driver."""
    return Path(out) / ".probe" / token


def write_share_mark(out: str | Path, token: str) -> Path:
    """Write the driver's :func:`share_mark` of ``token``; returns its path."""
    path = share_mark(out, token)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(token)
    return path


def mark_problem(out: str | Path, token: str) -> str | None:
    """``None`` when this worker reads the driver's :func:`share_mark` of ``token``; otherwise what is wrong."""
    path = share_mark(out, token)
    try:
        text = path.read_text()
    except FileNotFoundError:
        return f"does not see the file {path} the driver wrote"
    except OSError as exc:
        return f"cannot read the file {path} the driver wrote ({exc.strerror or exc})"
    return None if text == token else f"reads other contents in the file {path} than the driver wrote"


def begin(out: Path, task_id: str, token: str | None = None) -> dict[str, Any]:
    """Start an attempt: bump the task's record (:func:`where` it runs, attempt number, start time), proving this
    worker can write ``out``. Raises :class:`OutNotWritable` (which says ``--out`` must be on a shared filesystem)
    otherwise, but an ``OSError`` naming the file and saying the disk is full when that is why; and, with the
    ``token`` of the driver's invocation, :class:`OutNotShared` before writing anything if this worker does not
    see its :func:`share_mark` (its ``out`` is another disk's)."""
    problem = None if token is None else mark_problem(out, token)
    if problem is not None:
        raise OutNotShared(
            f"worker on host {socket.gethostname()} {problem}: its --out {out} is not the driver's; --out must be a "
            "directory on a filesystem every worker sees"
        )
    record = {
        "task": task_id,
        **where(),
        "attempt": read_record(out, task_id).get("attempt", 0) + 1,
        "started": time.time(),
        "step": 0,
    }
    host = record["host"]
    try:
        atomic_write_json(record_path(out, task_id), record)
    except OSError as exc:
        full = no_room(exc)
        if full is not None:  # the disk filled up: --out is shared (this worker wrote there before), not lost
            raise OSError(exc.errno, f"worker on host {host}: {full}", exc.filename) from exc
        raise OutNotWritable(
            f"worker on host {host} cannot write --out {out}: {exc.strerror or exc}; "
            "--out must be a directory on a filesystem every worker sees"
        ) from exc
    return record


def end(out: Path, task_id: str, record: dict[str, Any]) -> None:
    """Close an attempt that finished: its record gets the end time."""
    record["ended"] = time.time()
    atomic_write_json(record_path(out, task_id), record)


def _one_thread() -> None:
    import torch

    # One CPU per task: torch's extra intra-op threads would only fight the other tasks for the cores.
    torch.set_num_threads(1)


def train(out: str, task_id: str, run_key: str, config: dict[str, Any], token: str | None = None) -> dict[str, Any]:
    """Train the run ``DIR/runs/RUN_KEY`` to its config's steps, resuming from its checkpoint if it has one;
    a trained run (its ``done.json`` records this config) is left as it is. Returns ``{"steps": ...}``, the env
    steps this attempt took. ``token``: the driver's invocation (:func:`begin`)."""
    from tcmdp.deep.train import TrainConfig
    from tcmdp.deep.train.api import train_run

    out_dir = Path(out)
    record = begin(out_dir, task_id, token)
    _one_thread()
    cfg = TrainConfig(**config)
    run_dir = out_dir / "runs" / run_key
    # As 'tcmdp train' does: one writer per run directory (the kernel drops the lock of a killed worker).
    wait = RETRY_LOCK_WAIT_S if record["attempt"] > 1 else 0.0

    def heartbeat(trainer: Any, row: dict[str, Any]) -> None:
        record["step"] = trainer.step
        atomic_write_json(record_path(out_dir, task_id), record)

    done = train_run(
        cfg, run_dir, "auto", progress=False, callback=heartbeat, holder="tcmdp sweep train", lock_wait=wait
    )
    record["resumed_from"] = done.started_at
    if done.status == "interrupted":
        raise Preempted(f"training of {run_dir} stopped at step {done.step} ({done.status}); it resumes when retried")
    result = {"steps": done.step - done.started_at}
    end(out_dir, task_id, record)
    return result


def evaluate(
    out: str,
    task_id: str,
    run_key: str,
    protocol: str,
    sizes: dict[str, Any],
    device: str,
    chunk: int | None,
    token: str | None = None,
) -> dict[str, Any]:
    """Evaluate ``DIR/runs/RUN_KEY`` under ``protocol`` with the sweep's evaluation ``sizes`` (flat names,
    ``ProtocolSettings.from_flat``), as ``tcmdp evaluate`` would (for a shard, its ``--static-chunk CHUNK``). Returns
    the protocol's headline numbers. ``token``: the driver's invocation (:func:`begin`)."""
    from tcmdp.deep.evaluation.api import Evaluation, ProtocolSettings, evaluate_run

    out_dir = Path(out)
    record = begin(out_dir, task_id, token)
    _one_thread()
    evaluation = Evaluation(run_dir=out_dir / "runs" / run_key, protocol=protocol, device=device, static_chunk=chunk)
    # A retry waits for the eval/ lock as a retried training waits for its run's; evaluate_run takes the lock
    # before any work, so a refused call has done none.
    wait = RETRY_LOCK_WAIT_S if record["attempt"] > 1 else 0.0
    settings = ProtocolSettings.from_flat(sizes)
    result = when_unlocked(lambda: evaluate_run(evaluation, settings, progress=False), wait)[protocol]
    if "settings" in result:  # what the result file holds, so that a later sweep sees it replaced
        record["settings"] = result["settings"]
    end(out_dir, task_id, record)
    keys = ("worst", "average", "mean", "std", "chunk")
    return {k: result[k] for k in keys if k in result}


def probe(out: str, token: str) -> dict[str, Any]:
    """Check, on one node before the sweep starts, that this node shares ``--out`` with the driver: it reads the
    file ``DIR/.probe/TOKEN`` the driver wrote (a node that does not see it has another disk at that path), then
    writes ``DIR/.probe/TOKEN.NODE``, which the driver reads back.

    Returns
    -------
    dict
        :func:`where` this ran, and ``error``: ``None``, or why the node cannot share ``--out``.
    """
    here = where()
    folder = share_mark(out, token).parent
    problem = mark_problem(out, token)
    if problem is not None:
        return {**here, "error": f"{problem} there"}
    try:
        atomic_write_json(folder / f"{token}.{here['node']}", here)
    except OSError as exc:
        return {**here, "error": f"cannot write {folder}: {exc.strerror or exc}"}
    return {**here, "error": None}
