"""The sweep driver: one Ray task per unit of work, in dependency order, with the sweep's state in ``sweep.json``.

Units: a run's training; once it is trained, each evaluation protocol (the static grid as one shard task per
chunk of ``n_envs`` points, then a merge into ``eval/static.json``); the report when everything is done.
The driver keeps at most as many tasks in flight as the cluster has slots (1 CPU, or ``gpus_per_run`` of a
GPU, per task) and hands a free slot to an evaluation before a new training, so trained runs are evaluated
as they come. Before the first task, a probe task on every node checks that the node shares ``--out`` with the
driver (:func:`check_nodes_share_out`), and every task checks it too (a node may join later). A task whose
worker dies (a lost node included) is retried by Ray (``max_retries``), on any node, and resumes from its files;
a training stopped by SIGTERM (``ray stop``, Slurm, a spot preemption) checkpoints and raises
:class:`~tcmdp.deep.sweep.tasks.Preempted`, and the driver submits it again (at most ``max_retries`` times),
resuming from that checkpoint. A task that raises anything else (a run directory of another config, a NaN loss)
is not retried: it is reported in ``sweep.json`` and on the console, the others go on, and the sweep's exit code
says whether everything finished.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import os
import re
import socket
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tcmdp.deep.sweep import tasks
from tcmdp.deep.sweep.spec import SweepRun, SweepSpec
from tcmdp.env_registry import param_space
from tcmdp.io import atomic_write_json, read_json

STATE_FILE = "sweep.json"
_LOCKS_EVAL = ("static", "fixed", "tc-worst")
RESULT_FILE = {"static": "static.json", "fixed": "fixed.json", "tc-worst": "tc_worst.json"}


@dataclass
class Task:
    """One unit of work and what the driver knows of it."""

    id: str
    kind: str  # "train" | "static-chunk" | "static" | "fixed" | "tc-worst"
    run: SweepRun
    chunk: int | None = None
    fingerprint: str = ""
    state: str = "pending"  # pending | running | done | failed | blocked
    attempts: int = 0
    preempted: int = 0  # times this invocation resubmitted it after a Preempted
    wall_s: float | None = None
    # Where and when its latest attempt ran, from the task's own record (tasks.where): the Ray node id, host,
    # process id, the GPU ids Ray gave it, and its start and end times (epoch seconds) in the worker.
    node: str | None = None
    host: str | None = None
    pid: int | None = None
    gpus: list[str] | None = None
    started: float | None = None
    ended: float | None = None
    error: str | None = None
    finished_before: bool = False  # done by an earlier invocation of the sweep
    submitted: float | None = field(default=None, repr=False)

    def as_json(self) -> dict[str, Any]:
        return {"run": self.run.key, "chunk": self.chunk, **{k: getattr(self, k) for k in SAVED}}

    def take_record(self, record: dict[str, Any]) -> None:
        """Where and when the attempt of the task's record ran (:func:`~tcmdp.deep.sweep.tasks.begin`)."""
        for key in WHERE:
            setattr(self, key, record.get(key, getattr(self, key)))


WHERE = ("node", "host", "pid", "gpus", "started", "ended")
SAVED = ("kind", "state", "attempts", "preempted", "wall_s", *WHERE, "error", "fingerprint")


# The keys of sweep.json (Sweep.write_state; an archive's keeps spec, invocations and tasks) and of a task's state.
STATE_KEYS = ("spec", "out", "updated", "counts", "nodes", "invocations", "tasks")
TASK_KEYS = ("run", "chunk", *SAVED)
TASK_REQUIRED = ("run", "state")  # a done task without its fingerprint is run again, not taken over


def read_state(path: Path, fix: str) -> dict[str, Any]:
    """A sweep's ``sweep.json``, its shape checked: an object of :data:`STATE_KEYS`, ``tasks`` an object of task
    states (each with :data:`TASK_REQUIRED`, no key outside :data:`TASK_KEYS`), ``invocations`` a list of objects.

    Parameters
    ----------
    path
        The file.
    fix
        What the user can do about a damaged file, appended to the message.

    Returns
    -------
    dict
        The state as saved.

    Raises
    ------
    ValueError
        Naming the file and every key that is wrong (the first five tasks' problems at most).
    """
    state = read_json(path, fix)
    if not isinstance(state, dict):
        raise ValueError(f"{path}: a sweep's state must be a JSON object, got {type(state).__name__}; {fix}")
    problems = []
    if unknown := sorted(set(state) - set(STATE_KEYS)):
        problems.append(f"unknown key(s) {unknown} (a sweep's state has {list(STATE_KEYS)})")
    tasks = state.get("tasks", {})
    if not isinstance(tasks, dict):
        problems.append(f"tasks must be an object of task states by task id, got {type(tasks).__name__}")
        tasks = {}
    bad = []
    for task_id, task in tasks.items():
        if not isinstance(task, dict):
            bad.append(f"tasks[{task_id!r}] must be an object, got {type(task).__name__}")
        elif missing := [k for k in TASK_REQUIRED if k not in task]:
            bad.append(f"tasks[{task_id!r}] lacks {missing}")
        elif unknown := sorted(set(task) - set(TASK_KEYS)):
            bad.append(f"tasks[{task_id!r}] has unknown key(s) {unknown}")
    problems += bad[:5] + ([f"and {len(bad) - 5} more tasks"] if len(bad) > 5 else [])
    invocations = state.get("invocations", [])
    if not isinstance(invocations, list) or not all(isinstance(i, dict) for i in invocations):
        problems.append("invocations must be a list of objects")
    if problems:
        raise ValueError(f"{path}: " + "; ".join(problems) + f"; {fix}")
    return state


@dataclass
class Options:
    """How to run a sweep. Each field's docstring is also its ``tcmdp sweep`` option's help (:mod:`tcmdp.options`)."""

    workers: int | None = None
    """Tasks side by side at most; a local instance gets N CPUs (default: the cores)."""
    address: str | None = None
    """Join a running Ray cluster: 'auto' or HOST:PORT (see 'ray start')."""
    device: str = "cpu"
    """cpu or cuda."""
    gpus_per_run: float = 0.0
    """GPU share of a task, e.g. 0.25 (cuda)."""
    max_retries: int = 3
    """Retries of a task whose worker died or was stopped by SIGTERM (ray stop, Slurm, a spot preemption)."""
    connect_timeout: float = 10.0
    """Seconds to wait for the cluster at --address to answer."""
    progress: bool = True
    """A progress line."""

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if not 0 <= self.gpus_per_run <= 1:
            raise ValueError(f"gpus_per_run must be in [0, 1], got {self.gpus_per_run}")
        if self.gpus_per_run and not self.device.startswith("cuda"):
            raise ValueError(f"gpus_per_run {self.gpus_per_run} needs device cuda, got device {self.device!r}")
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {self.max_retries}")
        if not (math.isfinite(self.connect_timeout) and self.connect_timeout > 0):
            raise ValueError(f"connect_timeout must be a finite number of seconds > 0, got {self.connect_timeout}")
        # Its syntax only: the driver's machine may have no GPU that the workers' have.
        if not isinstance(self.device, str) or not re.fullmatch(r"cpu|cuda(:\d+)?", self.device):
            raise ValueError(f"device must be 'cpu' or 'cuda[:N]', got {self.device!r}")


def fingerprint(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def build_tasks(spec: SweepSpec, out: Path, device: str) -> list[Task]:
    """Every task of the sweep, each run's training first, then its protocols.

    Runs come in waves of seeds (every run's first seed, then every run's second, ...; the spec's order within a
    wave), and trainings start in this order: a sweep stopped early has every method at the same number of seeds.
    """
    options = spec.evaluation()
    result: list[Task] = []
    for run in sorted(spec.unique_runs(), key=lambda r: r.config["seed"]):
        config = {**run.config, "device": device}
        result.append(Task(f"train:{run.key}", "train", dataclasses.replace(run, config=config)))
        result[-1].fingerprint = fingerprint(config)
        for protocol in spec.protocols:
            fp = fingerprint(config, options, protocol)
            if protocol == "static":
                points = options["grid_size"] ** param_space(run.config["env"]).d
                size = min(options["n_envs"], points)
                for start in range(0, points, size) if points > size else ():
                    result.append(Task(f"static[{start}]:{run.key}", "static-chunk", run, start, fp))
            result.append(Task(f"{protocol}:{run.key}", protocol, run, None, fp))
    return result


def count_tasks(tasks: Iterable[dict[str, Any]]) -> dict[str, int]:
    """Runs trained and protocols evaluated (a static grid's shards aside), tasks running, failed and blocked, of
    task states as ``sweep.json`` keeps them."""
    tasks = list(tasks)
    trains = [t for t in tasks if t.get("kind") == "train"]
    evals = [t for t in tasks if t.get("kind") not in ("train", "static-chunk")]
    return {
        "runs": len(trains),
        "trained": sum(t.get("state") == "done" for t in trains),
        "protocols": len(evals),
        "evaluated": sum(t.get("state") == "done" for t in evals),
        "running": sum(t.get("state") == "running" for t in tasks),
        "failed": sum(t.get("state") == "failed" for t in tasks),
        "blocked": sum(t.get("state") == "blocked" for t in tasks),
    }


def output_exists(task: Task, out: Path) -> bool:
    """Whether the file a finished task leaves behind is there (a restart redoes a task whose output was lost)."""
    from tcmdp.deep.evaluation.static import chunk_path
    from tcmdp.deep.train.rundir import DONE

    run_dir = out / "runs" / task.run.key
    if task.kind == "train":
        return (run_dir / DONE).is_file()
    if task.kind == "static-chunk":
        static = run_dir / "eval" / RESULT_FILE["static"]
        return chunk_path(static, task.chunk).is_file() or static.is_file()
    return (run_dir / "eval" / RESULT_FILE[task.kind]).is_file()


def result_replaced(task: Task, out: Path) -> str | None:
    """Why the result file of the finished protocol ``task`` is no longer the one the task computed (a ``tcmdp
    evaluate`` of the run at other sizes, or of another agent, wrote it since), naming each setting that differs;
    ``None`` when it is, or when the task's record predates recording the result's settings.

    Parameters
    ----------
    task
        A ``static``, ``fixed`` or ``tc-worst`` task.
    out
        The sweep's ``--out``.

    Returns
    -------
    str or None
        E.g. ``"runs/K/eval/static.json holds a result under other settings than this sweep's (grid_size 3, the
        sweep's 2)"``.
    """
    computed = tasks.read_record(out, task.id).get("settings")
    path = out / "runs" / task.run.key / "eval" / RESULT_FILE[task.kind]
    try:
        held = read_json(path).get("settings")
    except (OSError, ValueError, AttributeError):
        held = None  # unreadable or not a result: the protocol's own reader names it when it runs again
    if not isinstance(computed, dict) or held == computed:
        return None
    held = held if isinstance(held, dict) else {}
    diffs = ", ".join(
        f"{k} {held.get(k)!r}, the sweep's {computed.get(k)!r}"
        for k in sorted(held.keys() | computed.keys())
        if held.get(k) != computed.get(k)
    )
    return f"{path} holds a result under other settings than this sweep's ({diffs})"


def depends_on(task: Task, by_id: dict[str, Task]) -> list[Task]:
    """The tasks that must be done before ``task`` starts."""
    if task.kind == "train":
        return []
    train = by_id[f"train:{task.run.key}"]
    if task.kind != "static":
        return [train]
    chunks = [t for t in by_id.values() if t.kind == "static-chunk" and t.run.key == task.run.key]
    return [train, *chunks]


class Sweep:
    """A sweep of ``spec`` into ``out``: its tasks, their state, and the loop that runs them on Ray."""

    def __init__(self, spec: SweepSpec, out: Path, options: Options) -> None:
        # Absolute: a worker's working directory is not the driver's.
        self.spec, self.out, self.options = spec, Path(out).absolute(), options
        self.tasks = build_tasks(spec, self.out, options.device)
        self.by_id = {t.id: t for t in self.tasks}
        self.nodes: dict[str, str] = {}  # node id -> host of the nodes that passed the probe
        # Every invocation that ran tasks into this folder: its command, commit, start and wall time.
        self.invocations: list[dict[str, Any]] = []
        # Why no new task is started (a node that does not share --out took one); None while all is well.
        self.halted: str | None = None
        # The saved states of the spec's tasks this invocation leaves out (other waves, --seeds/--grids), kept.
        self.other_tasks: dict[str, dict[str, Any]] = {}
        # {task id: why} of the finished protocols whose result file was replaced since (result_replaced): redone.
        self.replaced: dict[str, str] = {}
        # perf_counter() at the start of the invocation under way (see invocation()), None between invocations.
        self._open_invocation: float | None = None
        self._restore()
        self._last_write = 0.0

    # --- state ----------------------------------------------------------------------------------------------
    def _restore(self) -> None:
        """Take over what an earlier invocation finished (same fingerprint, output still there), and keep the
        saved states of the same spec's tasks this invocation does not run (another wave's), so that a study
        swept wave by wave keeps every wave's record (its wall times are the study's cost)."""
        path = self.out / STATE_FILE
        if not path.is_file():
            return
        saved = read_state(path, "remove it: the sweep then reruns its tasks, reusing finished runs and results")
        self.invocations = list(saved.get("invocations", []))
        same_spec = saved.get("spec") == self.spec.name
        saved = saved.get("tasks", {})
        if same_spec:
            self.other_tasks = {k: v for k, v in saved.items() if k not in self.by_id}
        for task in self.tasks:
            old = saved.get(task.id)
            if old and old["state"] == "done" and old.get("fingerprint") == task.fingerprint:
                if output_exists(task, self.out):
                    task.state, task.finished_before = "done", True
                    task.attempts, task.wall_s = old.get("attempts", 1), old.get("wall_s")
                    task.take_record(old)
        for task in self.tasks:
            why = result_replaced(task, self.out) if task.kind in RESULT_FILE and task.state == "done" else None
            if why is not None:  # its shards too, so that the grid is spread over the workers again
                self.replaced[task.id] = why
                for redo in [task, *(t for t in depends_on(task, self.by_id) if t.kind == "static-chunk")]:
                    redo.state, redo.finished_before = "pending", False

    @contextlib.contextmanager
    def invocation(self, command: str | None) -> Iterator[None]:
        """Record, around the work it encloses, an invocation that runs tasks: ``command`` (its command line), the
        commit of this tcmdp, its start and its wall time, kept current at every state write and written at once
        when it ends. A driver killed without unwinding (SIGKILL, or SIGTERM, which the handler Ray installs in
        the driver answers by exiting at once) keeps the wall time of its last write: about a second short once
        tasks run."""
        import datetime

        from tcmdp.io import git_commit

        started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        record = {"command": command, **git_commit(Path(__file__).resolve().parents[2]), "started": started}
        self.invocations.append({**record, "wall_s": 0.0})
        self._open_invocation = time.perf_counter()
        self.write_state(force=True)  # on disk before Ray starts: a kill from here on leaves the record
        try:
            yield
        finally:
            self.write_state(force=True)
            self._open_invocation = None

    def counts(self) -> dict[str, int]:
        return count_tasks(t.as_json() for t in self.tasks)

    def write_state(self, force: bool = False) -> None:
        """``DIR/sweep.json``, atomically; at most once a second unless ``force``."""
        now = time.time()
        if not force and now - self._last_write < 1.0:
            return
        self._last_write = now
        if self._open_invocation is not None:
            self.invocations[-1]["wall_s"] = time.perf_counter() - self._open_invocation
        state = {
            "spec": self.spec.name,
            "out": str(self.out),
            "updated": now,
            "counts": self.counts(),
            "nodes": self.nodes,
            "invocations": self.invocations,
            "tasks": {**self.other_tasks, **{t.id: t.as_json() for t in self.tasks}},
        }
        atomic_write_json(self.out / STATE_FILE, state)

    # --- work -----------------------------------------------------------------------------------------------
    def total_steps(self) -> int:
        """Env steps the progress bar counts: every run's training and every TC worst-case adversary's."""
        adversary = self.spec.evaluation()["adversary_steps"] if "tc-worst" in self.spec.protocols else 0
        return sum(t.run.steps + adversary for t in self.tasks if t.kind == "train")

    def done_steps(self) -> int:
        steps = 0
        adversary = self.spec.evaluation()["adversary_steps"]
        for t in self.tasks:
            if t.kind == "train":
                if t.state == "done":
                    steps += t.run.steps
                elif t.state == "running":
                    steps += tasks.read_record(self.out, t.id).get("step", 0)
            elif t.kind == "tc-worst" and t.state == "done":
                steps += adversary
        return steps

    def run(self) -> bool:
        """Run every task not yet done; returns whether all are done. Ray must be initialised.

        The invocation's :func:`~tcmdp.deep.sweep.tasks.share_mark` stays in ``--out`` while it runs: every task
        checks it sees it, so a node that joins after the probe with a disk of its own there refuses its task at
        once; the task goes back to pending and the sweep starts no new task (:attr:`halted` says why), since Ray
        would keep sending tasks to that node. Marks an earlier driver left (killed) are removed: one driver at a
        time holds ``--out``."""
        import uuid

        if all(t.state == "done" for t in self.tasks):
            return True
        token = uuid.uuid4().hex
        probes = tasks.share_mark(self.out, token).parent
        for stale in probes.iterdir() if probes.is_dir() else ():
            stale.unlink(missing_ok=True)
        mark = tasks.write_share_mark(self.out, token)
        try:
            return self._run(token)
        finally:
            mark.unlink(missing_ok=True)

    def _run(self, token: str) -> bool:
        import ray
        from tqdm import tqdm

        needs = {"GPU": self.options.gpus_per_run} if self.options.gpus_per_run else {"CPU": 1}
        self.nodes = {n["node"]: n["host"] for n in check_nodes_share_out(self.out, needs, token=token)}
        train_fn = ray.remote(tasks.train)
        eval_fn = ray.remote(tasks.evaluate)
        resources = {"num_cpus": 1, "max_retries": self.options.max_retries, "retry_exceptions": False}
        if self.options.gpus_per_run:
            resources["num_gpus"] = self.options.gpus_per_run
        in_flight: dict[Any, Task] = {}
        bar = tqdm(
            total=self.total_steps(),
            initial=self.done_steps(),
            unit="step",
            disable=not self.options.progress,
            smoothing=0.1,
        )
        sizes = self.spec.evaluation()
        try:
            while True:
                self._block_failed_dependents()
                ready = [t for t in self.tasks if t.state == "pending" and self._deps_done(t)]
                # An evaluation first (the longest, the TC adversary, before the others), then a training.
                order = {"tc-worst": 0, "static-chunk": 1, "static": 2, "fixed": 3, "train": 4}
                ready.sort(key=lambda t: order[t.kind])
                # 'tcmdp evaluate' locks a run's eval/ (its static shards excepted): one such task per run at once.
                locked = {t.run.key for t in in_flight.values() if t.kind in _LOCKS_EVAL}
                chosen = []
                for task in ready:
                    if task.kind in _LOCKS_EVAL:
                        if task.run.key in locked:
                            continue
                        locked.add(task.run.key)
                    chosen.append(task)
                for task in [] if self.halted else chosen[: max(0, self._slots() - len(in_flight))]:
                    out = str(self.out)
                    if task.kind == "train":
                        ref = train_fn.options(**resources).remote(out, task.id, task.run.key, task.run.config, token)
                    else:
                        protocol = "static" if task.kind == "static-chunk" else task.kind
                        ref = eval_fn.options(**resources).remote(
                            out, task.id, task.run.key, protocol, sizes, self.options.device, task.chunk, token
                        )
                    task.state, task.submitted = "running", time.time()
                    in_flight[ref] = task
                if not in_flight:
                    break
                done, _ = ray.wait(list(in_flight), num_returns=1, timeout=0.5)
                for ref in done:
                    self._finish(in_flight.pop(ref), ref)
                for task in in_flight.values():
                    task.take_record(tasks.read_record(self.out, task.id))
                bar.update(self.done_steps() - bar.n)
                c = self.counts()
                bar.set_postfix_str(
                    f"trained {c['trained']}/{c['runs']} evaluated {c['evaluated']}/{c['protocols']} "
                    f"failed {c['failed']} running {c['running']}",
                    refresh=False,
                )
                self.write_state()
        finally:
            bar.close()
            self.write_state(force=True)
        return all(t.state == "done" for t in self.tasks)

    def _slots(self) -> int:
        import ray

        resources = ray.cluster_resources()
        if self.options.gpus_per_run:
            slots = max(1, int(resources.get("GPU", 0) / self.options.gpus_per_run + 1e-9))
        else:
            slots = max(1, int(resources.get("CPU", 1)))
        return min(slots, self.options.workers or slots)

    def _deps_done(self, task: Task) -> bool:
        return all(d.state == "done" for d in depends_on(task, self.by_id))

    def _block_failed_dependents(self) -> None:
        for task in self.tasks:
            if task.state == "pending":
                bad = [d for d in depends_on(task, self.by_id) if d.state in ("failed", "blocked")]
                if bad:
                    task.state, task.error = "blocked", f"not run: {bad[0].id} {bad[0].state}"

    def _finish(self, task: Task, ref: Any) -> None:
        import ray

        record = tasks.read_record(self.out, task.id)
        task.attempts = record.get("attempt", task.attempts + 1)
        task.take_record(record)
        task.wall_s = round(time.time() - (task.submitted or time.time()), 3)
        try:
            ray.get(ref)
        except ray.exceptions.RayError as exc:
            self.settle(task, exc)
        else:
            self.settle(task, None)

    def settle(self, task: Task, error: Exception | None) -> None:
        """Record how an attempt of ``task`` ended: ``error`` is ``None`` (done), the ``RayTaskError`` of an
        exception the task raised (failed, but a :class:`~tcmdp.deep.sweep.tasks.Preempted` training goes back
        to ``pending`` while it has been preempted at most ``max_retries`` times, and one refused by a node that
        does not share ``--out`` goes back to ``pending`` and halts the sweep), or another ``RayError`` (its
        worker died more often than Ray's own ``max_retries``: failed)."""
        import ray

        if error is None:
            task.state, task.error = "done", None
            return
        if isinstance(error, ray.exceptions.RayTaskError):  # the task raised: its own fault, unless preempted
            cause = error.cause if getattr(error, "cause", None) is not None else error
            task.state, task.error = "failed", f"{type(cause).__name__}: {cause}"
            if isinstance(cause, tasks.OutNotShared):  # the node's fault, not the task's: it runs again later
                task.state = "pending"
                self.halted = self.halted or (
                    f"{cause}; no new task was started: take that node out of the cluster or mount --out there, "
                    "then run the same command again"
                )
                logging.getLogger("tcmdp.sweep").error("task %s: %s", task.id, task.error)
                return
            if isinstance(cause, tasks.Preempted):
                if task.preempted < self.options.max_retries:
                    task.preempted += 1
                    task.state = "pending"  # submitted again; it resumes from the checkpoint it wrote
                    logging.getLogger("tcmdp.sweep").warning("task %s preempted, submitted again", task.id)
                    return
                times, most = task.preempted + 1, self.options.max_retries
                task.error = f"Preempted {times} times, more than --max-retries {most}: {cause}"
        else:
            first = str(error).strip().splitlines()[0] if str(error).strip() else ""
            task.state, task.error = "failed", f"{type(error).__name__} after {task.attempts} attempts: {first}"
        logging.getLogger("tcmdp.sweep").error("task %s failed: %s", task.id, task.error)


def check_out_writable(out: Path) -> None:
    """Fail early, with a clear message, when the driver itself cannot write ``out``."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-probe-{socket.gethostname()}-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out {str(out)!r} cannot be written: {exc.strerror or exc}") from exc


PROBE_TIMEOUT_S = 120.0  # a node's first worker process starts in seconds, more on a loaded machine


def check_nodes_share_out(
    out: Path, needs: dict[str, float], timeout: float = PROBE_TIMEOUT_S, token: str | None = None
) -> list[dict]:
    """Run :func:`~tcmdp.deep.sweep.tasks.probe` on every live node that can take a sweep task (``needs``: the
    resources of one, ``{"CPU": 1}`` or ``{"GPU": 0.25}``) and check that each shares ``out`` with the driver.

    The probe needs no CPU (it runs beside busy tasks) and is pinned to its node
    (``NodeAffinitySchedulingStrategy``). A node that joins the cluster later is not probed; its tasks fail at
    once, naming its host, if it cannot write ``out`` or (given the driver's ``token``, whose
    :func:`~tcmdp.deep.sweep.tasks.share_mark` it leaves in place) does not see that mark; one that leaves (dies)
    before its probe runs is left out with a warning (the cluster may list a lost node as alive for some seconds).

    Returns
    -------
    list of dict
        Each node's answer (:func:`~tcmdp.deep.sweep.tasks.where`).

    Raises
    ------
    ValueError
        One line per node that cannot write ``out``, does not see what the driver wrote there, wrote a file the
        driver does not see, or did not answer within ``timeout`` seconds: each names the node, its host and the
        path.
    """
    import uuid

    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    nodes = [n for n in ray.nodes() if n["Alive"] and all(n["Resources"].get(k, 0) >= v for k, v in needs.items())]
    own = token is None
    if own:
        token = uuid.uuid4().hex
        tasks.write_share_mark(out, token)
    folder = tasks.share_mark(out, token).parent
    probe = ray.remote(num_cpus=0, max_retries=0)(tasks.probe)
    refs = {}
    for node in nodes:
        pin = NodeAffinitySchedulingStrategy(node["NodeID"], soft=False)
        refs[probe.options(scheduling_strategy=pin).remote(str(out), token)] = node
    problems, answers = [], []
    try:
        ready, late = ray.wait(list(refs), num_returns=len(refs), timeout=timeout)
        for ref in late:
            node = refs[ref]
            problems.append(f"node {node['NodeID']} ({node['NodeManagerAddress']}): no answer within {timeout:g} s")
        for ref in ready:
            node = refs[ref]
            try:
                answer = ray.get(ref)
            except ray.exceptions.TaskUnschedulableError:  # it left the cluster (died) since ray.nodes()
                logging.getLogger("tcmdp.sweep").warning("node %s left before its probe", node["NodeID"])
                continue
            except ray.exceptions.RayError as exc:
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                problems.append(f"node {node['NodeID']} ({node['NodeManagerAddress']}): the probe failed: {first}")
                continue
            name = f"node {answer['node']} (host {answer['host']})"
            written = folder / f"{token}.{answer['node']}"
            if answer["error"]:
                problems.append(f"{name} {answer['error']}")
            elif not written.is_file():
                problems.append(f"{name} wrote {written}, which the driver does not see")
            else:
                answers.append(answer)
    finally:
        for path in folder.glob(f"{token}.*"):  # the nodes' answers
            path.unlink(missing_ok=True)
        if own:
            tasks.share_mark(out, token).unlink(missing_ok=True)
    if problems:
        raise ValueError(
            f"--out {out} is not shared by every node of the cluster; it must be a directory on a filesystem every "
            "node sees (NFS, Lustre, GPFS). Nothing has run.\n" + "\n".join(problems)
        )
    return answers


# What a gRPC server (Ray's GCS, a Ray client server) answers at once to an HTTP/2 client's first bytes: its own
# SETTINGS frame (a 9-byte frame header of type 4).
_HTTP2_HELLO = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
_SETTINGS = 0x04


def check_reachable(address: str, timeout: float) -> None:
    """``ValueError`` (naming ``address``) unless a gRPC server, as Ray's GCS is, answers at its HOST:PORT within
    ``timeout`` seconds: ``ray.init`` itself waits minutes for an address that does not answer, or that answers
    as something else (the dashboard's HTTP port).

    Parameters
    ----------
    address
        ``HOST:PORT`` or ``ray://HOST:PORT`` (an IPv6 host in brackets).
    timeout
        Seconds to wait for the connection and for the answer.
    """
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--address must be 'auto' or HOST:PORT, got {address!r}")
    answer = b""
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout) as conn:
            conn.sendall(_HTTP2_HELLO)
            while len(answer) < 9 and (more := conn.recv(9 - len(answer))):
                answer += more
    except OSError as exc:
        reason = f"no answer within {timeout:g} s" if isinstance(exc, TimeoutError) else exc.strerror or str(exc)
        raise ValueError(
            f"--address {address}: no Ray cluster there ({reason}); check the address, or start the cluster there "
            "with 'ray start --head'"
        ) from None
    if len(answer) < 9 or answer[3] != _SETTINGS:
        raise ValueError(
            f"--address {address}: something answers there, but not a Ray cluster (not gRPC); give the port of "
            "'ray start --head --port' (6379 by default), not the dashboard's"
        )


def start_ray(options: Options, dashboard: bool = False) -> bool:
    """Connect to ``options.address`` or start a local instance; returns whether this call started Ray (and so
    must shut it down). An instance already initialised in this process (tests) is used as it is."""
    import ray

    if ray.is_initialized():
        return False
    quiet = {"log_to_driver": False, "logging_level": logging.WARNING}
    if options.address is not None:
        if options.address != "auto":  # 'auto' finds a local cluster's address itself, or fails at once
            check_reachable(options.address, options.connect_timeout)
        ray.init(address=options.address, **quiet)
        return True
    workers = options.workers or len(os.sched_getaffinity(0))
    gpus = None
    if options.device.startswith("cuda"):
        import torch

        gpus = torch.cuda.device_count()
    # address="local": always a fresh instance of our own, never a cluster someone started on this machine.
    ray.init(address="local", num_cpus=workers, num_gpus=gpus, include_dashboard=dashboard, **quiet)
    return True
