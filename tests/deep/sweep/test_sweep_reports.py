"""The sweep's reports (no Ray: the run directories are planted as a finished sweep leaves them) use only results
made under the spec's current settings: a changed training field, changed [eval] sizes or a failed retraining
leaves the old results out, named in the report and on stderr; swept fields are rows, never seeds."""

from __future__ import annotations

import json

import pytest

from tcmdp.cli import main as cli_main
from tcmdp.deep.sweep.engine import RESULT_FILE, Options, Sweep
from tcmdp.deep.sweep.grid_reports import current_runs, write_reports
from tcmdp.deep.sweep.presets import load_spec
from tcmdp.deep.sweep.tasks import record_path
from tcmdp.deep.train import TrainConfig
from tcmdp.deep.train.rundir import DONE
from tcmdp.io import atomic_write_json
from tests.fake_runs import make_run

pytest.importorskip("ray")

SPEC = """
envs = ["Pendulum-v1"]
methods = ["TD3", "M2TD3", "TC-RARL"]
seeds = [0, 1]
steps = 300
[td3]
learning_starts = {starts}
[eval]
grid_size = {grid_size}
"""


def _spec(tmp_path, name="s", starts="100", grid_size=3):
    path = tmp_path / f"{name}.toml"
    path.write_text(SPEC.format(starts=starts, grid_size=grid_size))
    return path


def _finished_sweep(tmp_path, spec_path):
    """``DIR`` as a sweep of ``spec_path`` leaves it once every task is done."""
    out = tmp_path / "sweep"
    spec = load_spec(str(spec_path))
    for i, run in enumerate(spec.unique_runs()):
        config, method, seed = TrainConfig(**run.config).to_json(), run.config["method"], run.config["seed"]
        run_dir = make_run(out / "runs", method, "Pendulum-v1", seed, -100.0 * i, name=run.key, config=config)
        (run_dir / DONE).write_text("{}")
    sweep = Sweep(spec, out, Options())
    for task in sweep.tasks:
        task.state = "done"
    sweep.write_state(force=True)
    return out


def _report_only(spec_path, out, capsys):
    assert cli_main(["sweep", str(spec_path), "--out", str(out), "--report-only"]) == 0
    captured = capsys.readouterr()
    summary = json.loads((out / "report" / "summary.json").read_text())
    return summary, captured.err.splitlines(), (out / "report" / "tables.md").read_text()


def test_a_report_of_current_results_has_every_run_and_no_warning(tmp_path, capsys):
    spec = _spec(tmp_path)
    out = _finished_sweep(tmp_path, spec)
    summary, err, _ = _report_only(spec, out, capsys)
    assert len(summary["runs"]) == 6 and summary["warnings"] == [] and err == []
    assert set(summary["raw"]["tc_worst"]) == {"TD3", "M2TD3", "TC-RARL"}


@pytest.mark.parametrize(
    ("changed", "why"),
    [
        ({"starts": "150"}, "trained under settings the spec no longer has (td3.learning_starts 100 -> 150)"),
        ({"grid_size": 4}, "not recorded in sweep.json as evaluated under the spec's current settings"),
    ],
)
def test_report_only_after_the_spec_changed_leaves_the_old_results_out(tmp_path, capsys, changed, why):
    out = _finished_sweep(tmp_path, _spec(tmp_path))
    summary, err, tables = _report_only(_spec(tmp_path, "changed", **changed), out, capsys)
    assert summary["runs"] == [] and len(summary["warnings"]) == 6 and len(err) == 6
    for line in err:
        assert line.startswith("tcmdp sweep: warning: report: Pendulum-v1/") and why in line
        assert line.endswith("left out; run the sweep again to redo it")
    assert tables.count("> warning:") == 6 and "has results under the spec's current settings" in tables


def test_a_rerun_whose_trainings_all_fail_reports_none_of_the_old_runs(tmp_path):
    spec = _spec(tmp_path)
    out = _finished_sweep(tmp_path, spec)
    sweep = Sweep(load_spec(str(spec)), out, Options())
    for task in sweep.tasks:
        failed = ("failed", "ValueError: holds a run of another config")
        task.state, task.error = failed if task.kind == "train" else ("blocked", "not run")
    (warnings,) = write_reports(sweep).values()
    assert len(warnings) == 6 and all(
        "its training failed in this sweep (ValueError: holds a run" in w for w in warnings
    )
    assert json.loads((out / "report" / "summary.json").read_text())["runs"] == []
    # Only the runs that failed are left out.
    sweep.by_id["train:Pendulum-v1/TD3/seed-0"].state = "done"
    for task in sweep.tasks:
        if task.run.key == "Pendulum-v1/TD3/seed-0":
            task.state = "done"
    (warnings,) = write_reports(sweep).values()
    assert len(warnings) == 5 + 3  # the 5 runs left out, then the report's own: no M2TD3 for 3 normalised scores
    assert all("its training failed" in w for w in warnings[:5]) and "normalised score needs" in warnings[5]
    summary = json.loads((out / "report" / "summary.json").read_text())
    assert [r.rsplit("/", 3)[-3:] for r in summary["runs"]] == [["Pendulum-v1", "TD3", "seed-0"]]


def test_a_swept_field_is_a_row_of_its_own_not_a_seed(tmp_path, capsys):
    spec = _spec(tmp_path, starts="[100, 150]")
    out = _finished_sweep(tmp_path, spec)
    summary, err, _ = _report_only(spec, out, capsys)
    cells = {row: {env: c["n"] for env, c in per_env.items()} for row, per_env in summary["raw"]["tc_worst"].items()}
    assert cells == {
        f"{m} learning_starts={n}": {"Pendulum-v1": 2} for m in ("TD3", "M2TD3", "TC-RARL") for n in (100, 150)
    }


def _record_results(out, sweep) -> None:
    """Each protocol task's record as the sweep's worker leaves it: the settings of the result it computed."""
    for task in sweep.tasks:
        if task.kind in RESULT_FILE:
            held = json.loads((out / "runs" / task.run.key / "eval" / RESULT_FILE[task.kind]).read_text())
            atomic_write_json(record_path(out, task.id), {"task": task.id, "settings": held["settings"]})


def _evaluated_again(out, key, grid_size) -> None:
    """``tcmdp evaluate`` of one run at another grid size, as it rewrites ``eval/static.json``."""
    path = out / "runs" / key / "eval" / "static.json"
    result = json.loads(path.read_text())
    result["settings"]["grid_size"] = grid_size
    path.write_text(json.dumps(result))


KEY = "Pendulum-v1/TC-RARL/seed-0"


def test_a_result_replaced_by_another_evaluation_is_redone_by_the_sweep(tmp_path):
    spec = _spec(tmp_path)
    out = _finished_sweep(tmp_path, spec)
    _record_results(out, Sweep(load_spec(str(spec)), out, Options()))
    _evaluated_again(out, KEY, 2)
    sweep = Sweep(load_spec(str(spec)), out, Options())
    todo = [t.id for t in sweep.tasks if t.state != "done"]
    assert todo == [t.id for t in sweep.tasks if t.run.key == KEY and t.kind in ("static", "static-chunk")]
    assert sweep.replaced == {
        f"static:{KEY}": f"{out / 'runs' / KEY / 'eval' / 'static.json'} holds a result under other settings than"
        " this sweep's (grid_size 2, the sweep's 3)"
    }


def test_the_report_leaves_a_replaced_result_out_naming_the_setting(tmp_path):
    """--report-only reads the sweep as this does (no task run): the replaced result is not the spec's."""
    spec = _spec(tmp_path)
    out = _finished_sweep(tmp_path, spec)
    _record_results(out, Sweep(load_spec(str(spec)), out, Options()))
    _evaluated_again(out, KEY, 2)
    current, stale = current_runs(Sweep(load_spec(str(spec)), out, Options()))
    assert KEY not in current and len(current) == 5
    assert stale == {
        KEY: f"{out / 'runs' / KEY / 'eval' / 'static.json'} holds a result under other settings than"
        " this sweep's (grid_size 2, the sweep's 3)"
    }


def test_a_result_whose_record_predates_its_settings_is_taken_as_finished(tmp_path):
    spec = _spec(tmp_path)
    out = _finished_sweep(tmp_path, spec)
    _evaluated_again(out, KEY, 2)  # no record of what the sweep computed: nothing to compare with
    sweep = Sweep(load_spec(str(spec)), out, Options())
    assert all(t.state == "done" for t in sweep.tasks) and sweep.replaced == {}
