"""Files tcmdp reads are checked in shape, not only in syntax: a run's ``config.json`` and a sweep's
``sweep.json`` with an unknown key, a missing one or a value of the wrong kind give one ``ValueError`` naming the
file and the key (unknown keys are named, never dropped), from every command that reads them."""

from __future__ import annotations

import json

import pytest
from tiny_runs import tiny_config, trained

from tcmdp.cli import main
from tcmdp.deep.sweep.engine import read_state
from tcmdp.deep.train import TrainConfig

FIX = "do this"


def _edited(path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


CONFIG_EDITS = {
    "an unknown key": (lambda d: d.update(extra=1), "unknown key(s) ['extra'] (a run's config has ["),
    "an unknown td3 key": (lambda d: d["td3"].update(bogus=2), "unknown key(s) ['bogus'] in td3 (TD3Config has ["),
    "no env": (lambda d: d.pop("env"), "missing key(s) ['env']"),
    "no env, no seed": (lambda d: (d.pop("env"), d.pop("seed")), "missing key(s) ['env', 'seed']"),
    "td3 a list": (lambda d: d.update(td3=[1]), "td3 must be an object of TD3Config fields, got list"),
    "steps a string": (lambda d: d.update(steps="many"), "steps must be a positive integer, got 'many'"),
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("schema") / "run"
    trained(out, tiny_config(), until=150)
    return out


@pytest.mark.parametrize("edit", list(CONFIG_EDITS))
@pytest.mark.parametrize(
    "command", [["train", "--resume", "RUN"], ["evaluate", "RUN", "--protocol", "static"], ["report", "RUN"]]
)
def test_every_command_names_what_is_wrong_with_a_config(run, tmp_path, capsys, edit, command):
    change, message = CONFIG_EDITS[edit]
    path = run / "config.json"
    good = path.read_text()
    try:
        _edited(path, change)
        extra = ["--out", str(tmp_path / "report")] if command[0] == "report" else []
        with pytest.raises(SystemExit) as exc:
            main([str(run) if a == "RUN" else a for a in command] + extra)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and "Traceback" not in err
        assert f"{path}: " in err and message in err
    finally:
        path.write_text(good)


def test_a_good_config_reads_as_written(run):
    cfg = TrainConfig.from_json(run / "config.json")
    assert cfg == tiny_config()


STATES = {
    "a list": ([], "a sweep's state must be a JSON object, got list"),
    "tasks a list": ({"spec": "demo", "tasks": [1]}, "tasks must be an object of task states by task id, got list"),
    "an unknown key": ({"spec": "demo", "tasks": {}, "zzz": 1}, "unknown key(s) ['zzz'] (a sweep's state has ["),
    "a task not an object": ({"tasks": {"t": 3}}, "tasks['t'] must be an object, got int"),
    "a task without its state": ({"tasks": {"t": {"run": "r"}}}, "tasks['t'] lacks ['state']"),
    "invocations an object": ({"tasks": {}, "invocations": {}}, "invocations must be a list of objects"),
}


@pytest.mark.parametrize("case", list(STATES))
def test_a_sweep_state_of_the_wrong_shape_is_named(tmp_path, case):
    data, message = STATES[case]
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError) as exc:
        read_state(path, FIX)
    assert str(exc.value).startswith(f"{path}: ") and message in str(exc.value) and str(exc.value).endswith(FIX)


def test_many_bad_tasks_are_counted_not_listed(tmp_path):
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps({"tasks": {f"t{i}": {} for i in range(8)}}))
    with pytest.raises(ValueError, match=r"tasks\['t4'\] lacks .*; and 3 more tasks; do this"):
        read_state(path, FIX)


def test_the_sweep_command_names_a_damaged_state_before_it_starts(tmp_path, capsys):
    (tmp_path / "sweep.json").write_text("[]")
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "demo", "--out", str(tmp_path), "--workers", "1", "--no-progress"])
    assert exc.value.code == 2
    assert "sweep.json: a sweep's state must be a JSON object, got list" in capsys.readouterr().err


def test_the_archived_pendulum_state_reads():
    from pathlib import Path

    archive = Path(__file__).resolve().parents[2] / "paper_figures" / "results" / "pendulum" / "sweep.json"
    assert len(read_state(archive, FIX)["tasks"]) > 1000


def test_a_run_trained_on_a_gpu_is_evaluated_and_reported_on_the_cpu(run, tmp_path, capsys):
    # Its config says cuda; reading what the run is must not ask for the device it trained on.
    path = run / "config.json"
    good = path.read_text()
    try:
        _edited(path, lambda d: d.update(device="cuda"))
        sizes = ["--grid-size", "2", "--episodes", "1", "--n-envs", "4", "--horizon", "20"]
        assert main(["evaluate", str(run), "--protocol", "static", *sizes, "--no-progress"]) == 0
        assert main(["report", str(run), "--out", str(tmp_path / "report")]) == 0
    finally:
        path.write_text(good)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.pop("worst"), "static.json: worst is None, not a finite number: left out"),
        (lambda d: d.update(worst=float("nan")), "static.json: worst is nan, not a finite number: left out"),
        (lambda d: d.update(average="high"), "static.json: average is 'high', not a finite number: left out"),
    ],
)
def test_a_result_without_its_number_is_left_out_with_a_warning(tmp_path, edit, message):
    from tcmdp.deep.report.runs import collect_runs
    from tests.fake_runs import make_run

    runs = [make_run(tmp_path, "TD3", "Pendulum-v1", seed, -150.0 - seed) for seed in (0, 1)]
    _edited(runs[1] / "eval" / "static.json", edit)
    evaluated, warnings = collect_runs(runs)
    by_seed = {r.seed: r.metrics for r in evaluated}
    key = "static_worst" if "worst" in message else "static_average"
    assert key in by_seed[0] and key not in by_seed[1]
    assert [w for w in warnings if message in w] and all(str(runs[1]) in w for w in warnings if message in w)


def test_a_nature_without_a_finite_mean_is_named(tmp_path):
    from tcmdp.deep.report.runs import collect_runs
    from tests.fake_runs import make_run

    run = make_run(tmp_path, "TC-M2TD3", "Pendulum-v1", 0, -200.0, natures={"zero": -150.0, "horizon": -200.0})
    _edited(run / "eval" / "tc_worst.json", lambda d: d["natures"]["zero"].update(mean=None))
    (evaluated,), warnings = collect_runs([run])
    assert "tc_worst.zero" not in evaluated.metrics and evaluated.metrics["tc_worst.horizon"] == -200.0
    assert any("tc_worst.json: natures.zero.mean is not a finite number: left out" in w for w in warnings)


@pytest.mark.parametrize("content", [[], [1], {"settings": [1], "worst": 1.0}, {"settings": "x"}])
def test_a_result_file_that_is_not_a_result_is_left_out_by_name(tmp_path, content):
    from tcmdp.deep.report.runs import collect_runs
    from tests.fake_runs import make_run

    runs = [make_run(tmp_path, "TD3", "Pendulum-v1", seed, -150.0) for seed in (0, 1)]
    (runs[1] / "eval" / "static.json").write_text(json.dumps(content))
    evaluated, warnings = collect_runs(runs)
    assert "static_worst" not in {r.seed: r.metrics for r in evaluated}[1]
    assert any(
        f"{runs[1]}/eval/static.json is not a result (a JSON object with a settings object)" in w for w in warnings
    )


def _sealed(path, obj) -> None:
    import torch

    from tcmdp.io import atomic_write_sealed

    atomic_write_sealed(path, lambda f: torch.save(obj, f))


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda good: [1, 2], "it holds a list, not an agent's state"),
        (lambda good: {"nocore": 1}, "KeyError 'core'"),
        (
            lambda good: {
                **good,
                "core": {**good["core"], "actor": {k: v[:1] for k, v in good["core"]["actor"].items()}},
            },
            "RuntimeError Error(s) in loading state_dict for Actor: size mismatch for l1.weight",
        ),
    ],
)
def test_a_sealed_agent_file_of_the_wrong_structure_is_named(run, capsys, make, message):
    import torch

    good = torch.load(sorted((run / "agents").glob("agent-*.pt"))[-1], weights_only=True)
    bad = run / "agents" / "agent-000000001.pt"
    _sealed(bad, make(good))
    try:
        with pytest.raises(SystemExit) as exc:
            main(["evaluate", str(run), "--step", "1", "--protocol", "static", "--grid-size", "2", "--no-progress"])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and "Traceback" not in err and err.count("\n") == 1
        assert f"{bad}: not an agent file of this run (TD3 on Pendulum-v1): " in err and message in err
    finally:
        bad.unlink()
