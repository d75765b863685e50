"""A finished sweep kept as an archive: each run's small files, what the results are rebuilt from.

A run's archive holds its ``config.json``, ``done.json``, metrics file, the agent its results were evaluated on
cut to the actor's weights (:func:`~tcmdp.deep.train.checkpoint.write_actor_file`, under the agent file's own
name) and the protocols' result files (``eval/static.json``, ``fixed.json``, ``tc_worst.json``) as compact JSON,
without the fixed adversaries' psi path of their first episode (``psi_path_episode0``, which no report reads and
which is most of ``fixed.json``); not the checkpoints, replay buffers, the TC worst-case adversary's state,
TensorBoard logs or the sweep's own ``sweep.json`` and ``tasks/``: a small fraction of the run (docs/sweep.md
gives the size).

Sweeping a spec into an archive (``tcmdp sweep SPEC --out ARCHIVE``) treats its runs as finished: their trainings
are recorded done (``done.json``), their results name the archived agent (the actor file reports the hash of the
agent file it was cut from), so only runs the archive lacks train and evaluate, and no archived file is
rewritten. The archive's ``sweep.json`` (:func:`archive_state`) keeps the archived tasks' records, so a sweep
folder made of the archive's ``runs/`` and that file extends the study without running them again.

:func:`archive_sweep` does all of it for a sweep folder and writes the study's record ``run.json``: commands,
commits, wall times, worker-seconds and the cost per method (:func:`study_cost`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from tcmdp.deep.sweep.engine import RESULT_FILE, count_tasks, read_state
from tcmdp.deep.sweep.grid_reports import REFERENCES
from tcmdp.deep.train.checkpoint import AGENTS, agent_digest, agent_file, write_actor_file
from tcmdp.deep.train.metrics import training_seconds
from tcmdp.deep.train.rundir import DONE
from tcmdp.io import atomic_write, atomic_write_json, file_sha256, git_commit, portable_path

SMALL_FILES = ("config.json", DONE, "metrics.csv", "metrics.jsonl")


def evaluated_agent(run_dir: Path) -> str | None:
    """The agent file name every result file of ``run_dir`` names (``settings.agent``, ``NAME:HASH``), or
    ``None`` when the run has no result; ``ValueError`` when its results name different agents."""
    names = set()
    for name in RESULT_FILE.values():
        path = run_dir / "eval" / name
        if path.is_file():
            agent = json.loads(path.read_text()).get("settings", {}).get("agent", "")
            names.add(agent)
    if len(names) > 1:
        raise ValueError(f"{run_dir}: its results were evaluated on different agents {sorted(names)}; evaluate again")
    return next(iter(names)).partition(":")[0] if names else None


def archive_run(run_dir: str | Path, dest: str | Path) -> list[Path]:
    """Copy the small files of the finished run ``run_dir`` into ``dest`` (see the module docstring).

    A file ``dest`` already holds with the same content is left as it is (an archive is extended, not
    rewritten); one with other content is an error, as is a run that has not finished training.

    Parameters
    ----------
    run_dir
        A run directory whose training finished (``done.json``).
    dest
        The run's folder in the archive.

    Returns
    -------
    list of Path
        The files written (empty when the archive had them all).
    """
    run_dir, dest = Path(run_dir), Path(dest)
    if not (run_dir / DONE).is_file():
        raise ValueError(f"{run_dir} has not finished training (no {DONE}): only finished runs are archived")
    written = [p for name in SMALL_FILES if (run_dir / name).is_file() for p in _copy(run_dir / name, dest / name)]
    for name in RESULT_FILE.values():
        if (run_dir / "eval" / name).is_file():
            written += _put(archived_result(run_dir / "eval" / name), dest / "eval" / name, run_dir / "eval" / name)
    name = evaluated_agent(run_dir) or agent_file(run_dir).name
    if Path(name).name != name or name in ("", ".", ".."):
        raise ValueError(f"{run_dir}: its results name the agent {name!r}, which is not a file name in {AGENTS}/")
    source, target = run_dir / AGENTS / name, dest / AGENTS / name
    if source.is_symlink():
        raise ValueError(f"{source} is a symbolic link; an archived agent is the run's own file")
    if target.is_symlink() or target.parent.is_symlink():
        raise ValueError(f"{target if target.is_symlink() else target.parent} is a symbolic link; archive elsewhere")
    if not source.is_file():
        raise ValueError(f"{run_dir}: its results name the agent {name}, which {run_dir / AGENTS} no longer holds")
    if target.is_file():
        if agent_digest(target) != agent_digest(source):
            raise ValueError(f"{target} holds another agent than {source}; archive into another folder")
    else:
        if agent_digest(source) == file_sha256(source.read_bytes()):
            write_actor_file(source, target)
        else:  # already an actor file (a run of another archive)
            _copy(source, target)
        written.append(target)
    return written


def archive_runs(runs: Iterable[str], sweep_dir: str | Path, archive: str | Path) -> list[Path]:
    """:func:`archive_run` for each run key of ``runs`` from ``SWEEP_DIR/runs/KEY`` into ``ARCHIVE/runs/KEY``;
    returns the files written."""
    sweep_dir, archive = Path(sweep_dir), Path(archive)
    for folder in (sweep_dir / "runs", archive / "runs", archive):
        if folder.is_symlink():
            raise ValueError(f"{folder} is a symbolic link; archive from and into real folders")
    written = []
    for key in runs:
        source = inside(sweep_dir / "runs", key, "the run")
        written += archive_run(source, inside(archive / "runs", key, "the run"))
    return written


def archive_state(state: dict[str, Any], runs: Iterable[str], archive: str | Path) -> Path:
    """Write ``ARCHIVE/sweep.json``: the spec's name, the invocations of ``state`` (a sweep's ``sweep.json``, its
    commands already portable) and the states of the tasks of ``runs``; not the sweep's absolute ``out`` or
    its nodes. A sweep into a folder that holds the archive's ``runs/`` and this file takes those tasks over as
    finished (same settings, outputs there), wall times and all, instead of running them again as no-ops, so
    the cost of an extended study still counts every wave.

    Returns
    -------
    Path
        The file written.
    """
    keys = set(runs)
    tasks = {k: t for k, t in state.get("tasks", {}).items() if t.get("run") in keys}
    kept = {"spec": state.get("spec"), "invocations": state.get("invocations", []), "tasks": tasks}
    path = Path(archive) / "sweep.json"
    atomic_write_json(path, kept)
    return path


def archived_result(path: Path) -> bytes:
    """A protocol's result file as the archive keeps it: compact JSON, the fixed adversaries' schedules without
    ``psi_path_episode0``."""
    result = json.loads(path.read_text())
    for schedule in (result.get("schedules") or {}).values():
        if isinstance(schedule, dict):
            schedule.pop("psi_path_episode0", None)
    return (json.dumps(result, separators=(",", ":")) + "\n").encode()


def inside(root: Path, key: str, what: str) -> Path:
    """``root / key`` where ``key`` (read from a file) is a relative path that stays inside ``root``, through no
    symbolic link; ``ValueError`` naming ``what`` otherwise."""
    parts = Path(key).parts
    if not key or Path(key).is_absolute() or any(p in ("..", ".") for p in parts):
        raise ValueError(f"{what} {key!r} is not a relative path inside {root} (no '..', '.' or leading '/')")
    path = root
    for part in parts:
        path = path / part
        if path.is_symlink():
            raise ValueError(f"{path} is a symbolic link: {what} {key!r} must stay inside {root}; remove the link")
    return path


def _copy(src: Path, dst: Path) -> list[Path]:
    if src.is_symlink():
        raise ValueError(f"{src} is a symbolic link; an archived run's files are its own: copy the file there")
    return _put(src.read_bytes(), dst, src)


def _put(data: bytes, dst: Path, src: Path) -> list[Path]:
    """Write ``data`` (made from ``src``) to ``dst``, unless ``dst`` already holds it; other content there is an
    error."""
    if dst.is_symlink() or dst.parent.is_symlink():
        raise ValueError(f"{dst if dst.is_symlink() else dst.parent} is a symbolic link; archive into a real folder")
    if dst.is_file():
        if dst.read_bytes() != data:
            raise ValueError(f"{dst} differs from {src}; archive into another folder")
        return []
    atomic_write(dst, lambda f: f.write(data))
    return [dst]


def archive_sweep(
    sweep_dir: Path,
    out: Path,
    command: str | None = None,
    commit: str | None = None,
    wall_seconds: float | None = None,
    bridge: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Archive the finished runs of a sweep into ``out/runs`` and write the study's record ``out/run.json``.

    Parameters
    ----------
    sweep_dir : Path
        The folder of ``tcmdp sweep SPEC --out SWEEP_DIR`` (its ``sweep.json`` and ``runs/``).
    out : Path
        The archive.
    command, commit, wall_seconds
        The sweep's command line, commit and measured wall time, when its ``sweep.json`` lacks them (by
        default the last invocation's command and commit, and the sum of the invocations' wall times).
    bridge : dict or None
        The settings of the exact bridge (:func:`tcmdp.bridge.tables.run_bridge`) the study's rebuild solves.

    Returns
    -------
    dict
        The record written to ``run.json``: the command, commit and wall time, every invocation, the
        worker-seconds summed from ``sweep.json``, the cost per method (:func:`study_cost`), the task counts,
        the main runs, the runs of each report (:func:`report_runs`), the bridge's settings and the warnings
        (runs the sweep had not trained).
    """
    state = sweep_dir / "sweep.json"
    if not state.is_file():
        raise ValueError(f"{str(sweep_dir)!r} has no sweep.json (is it a 'tcmdp sweep' output?)")
    sweep = read_state(state, "run the sweep again to rewrite it")
    keys = sorted({t["run"] for t in sweep["tasks"].values() if t.get("run")})
    # A sweep stopped early: the runs it had not trained are named and left out.
    trained = [k for k in keys if (sweep_dir / "runs" / k / DONE).is_file()]
    main_runs = [k for k in trained if "=" not in k]
    untrained = [k for k in keys if "=" not in k and k not in trained]
    warnings = [f"not trained, left out: {', '.join(untrained)}"] if untrained else []
    archive_runs(trained, sweep_dir, out)
    worker_s = sum(t.get("wall_s") or 0.0 for t in sweep["tasks"].values())
    cost = study_cost(out / "runs", trained, sweep["tasks"])
    # The sweep records each invocation that ran tasks (command, commit, wall time); options override them.
    # Their command lines name the sweep folder as this machine has it: committed, they name it portably.
    invocations = [
        {**i, "command": portable_command(i.get("command"), sweep_dir)} for i in sweep.get("invocations") or []
    ]
    archive_state({**sweep, "invocations": invocations}, trained, out)
    walls = [i["wall_s"] for i in invocations if i.get("wall_s") is not None]
    record = {
        "command": command or (invocations[-1]["command"] if invocations else None),
        "commit": commit
        or (invocations[-1].get("commit") if invocations else None)
        or git_commit(Path(__file__).resolve().parent)["commit"],
        "wall_seconds": wall_seconds if wall_seconds is not None else (sum(walls) if walls else None),
        "invocations": invocations,
        "worker_seconds": worker_s,
        "cost": cost,
        "tasks": count_tasks(sweep["tasks"].values()),  # every wave's
        "runs": main_runs,
        "reports": report_runs(trained),
        "bridge": bridge,
        "warnings": warnings,
    }
    atomic_write_json(out / "run.json", record)
    return record


def portable_command(command: str | None, sweep_dir: Path) -> str | None:
    """``command`` with every word that names ``sweep_dir`` (absolute or not) replaced by its
    :func:`~tcmdp.io.portable_path` from the current directory: ``--out /home/me/runs/pendulum`` becomes ``--out
    .../runs/pendulum``, ``--out runs/pendulum`` stays as it is."""
    if command is None:
        return None
    target = Path(sweep_dir).resolve()
    words = command.split(" ")
    return " ".join(portable_path(w, Path.cwd()) if w and Path(w).resolve() == target else w for w in words)


def study_cost(runs: Path, keys: Sequence[str], tasks: dict[str, dict]) -> dict[str, Any]:
    """What the study cost, in worker-seconds, per method and in all: each run's training from its metrics
    (:func:`~tcmdp.deep.train.metrics.training_seconds`, so a run trained by an earlier sweep and reused, or
    trained on from a shorter one, counts whole) and its evaluation from ``tasks`` (``sweep.json``'s records)."""
    eval_s: dict[str, float] = {}  # run key -> the wall time of its evaluation tasks
    for t in tasks.values():
        if t.get("run") and t.get("kind") != "train":
            eval_s[t["run"]] = eval_s.get(t["run"], 0.0) + (t.get("wall_s") or 0.0)
    per_method: dict[str, dict[str, float]] = {}
    for key in keys:
        row = per_method.setdefault(key.split("/")[1], {"runs": 0, "train_s": 0.0, "eval_s": 0.0})
        row["runs"] += 1
        row["train_s"] += training_seconds(runs / key)
        row["eval_s"] += eval_s.get(key, 0.0)
    total = {k: sum(r[k] for r in per_method.values()) for k in ("runs", "train_s", "eval_s")}
    return {"per_method": dict(sorted(per_method.items())), "total": total}


def report_runs(keys: Sequence[str]) -> dict[str, list[str]]:
    """The runs of each report: ``report`` the main runs (no swept field in the key), ``report-FIELD-ablation``
    the runs of each swept field (``radius=...``) with the main grid's runs of the normalised scores'
    references (TD3, M2TD3), as the sweep's own reports borrow them."""
    main_runs = [k for k in keys if "=" not in k]
    reports = {"report": main_runs}
    for key in keys:
        for part in key.split("/"):
            if "=" in part:
                name = f"report-{part.partition('=')[0]}-ablation"
                reports.setdefault(name, [k for k in main_runs if k.split("/")[1] in REFERENCES])
                reports[name].append(key)
    return reports
