"""A sweep's evaluation task records the settings of the result it computed, so that a later ``tcmdp evaluate``
of the run at other sizes (which rewrites the result file) is seen by the sweep, which redoes the protocol under
its own settings, instead of "nothing to do" over a result the spec never asked for (no Ray: the task's function
runs in this process, as a worker runs it)."""

from __future__ import annotations

import dataclasses
import json

from tiny_runs import tiny_config, trained

from tcmdp.cli import main
from tcmdp.deep.sweep import tasks
from tcmdp.deep.sweep.engine import Task, result_replaced
from tcmdp.deep.sweep.spec import SweepRun

KEY = "Pendulum-v1/TD3/seed-0"
SIZES = {"grid_size": 2, "episodes": 1, "n_envs": 4}


def test_a_result_rewritten_at_another_grid_size_is_seen_and_redone(tmp_path, monkeypatch):
    monkeypatch.setattr(tasks, "where", lambda: {"node": None, "host": "here", "pid": 1})  # no Ray to ask
    out = tmp_path / "sweep"
    cfg = tiny_config()
    trained(out / "runs" / KEY, cfg, until=150)
    task = Task(f"static:{KEY}", "static", SweepRun(KEY, dataclasses.asdict(cfg), "main", ()))
    static = out / "runs" / KEY / "eval" / "static.json"

    tasks.evaluate(str(out), task.id, KEY, "static", SIZES, "cpu", None)
    assert tasks.read_record(out, task.id)["settings"]["grid_size"] == 2
    assert result_replaced(task, out) is None

    run_dir = str(out / "runs" / KEY)
    assert main(["evaluate", run_dir, "--protocol", "static", "--grid-size", "3", "--episodes", "1"]) == 0
    assert result_replaced(task, out) == (
        f"{static} holds a result under other settings than this sweep's (grid_size 3, the sweep's 2)"
    )

    tasks.evaluate(str(out), task.id, KEY, "static", SIZES, "cpu", None)  # the redo
    assert json.loads(static.read_text())["settings"]["grid_size"] == 2
    assert result_replaced(task, out) is None
