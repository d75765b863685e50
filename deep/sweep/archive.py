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
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from tcmdp.deep.sweep.engine import RESULT_FILE
from tcmdp.deep.train.checkpoint import AGENTS, agent_digest, agent_file, write_actor_file
from tcmdp.deep.train.rundir import DONE
from tcmdp.io import atomic_write, atomic_write_json, file_sha256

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
