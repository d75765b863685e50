"""A truncated or edited JSON file tcmdp reads (a run's config, ``done.json``, evaluation results and partial files,
``sweep.json``) gives one error naming the file and what to do, or, for what tcmdp can compute again, a warning
naming it and a recomputation; never a bare parser error, never a command stuck on the file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tcmdp.cli import main
from tcmdp.deep.evaluation.protocol import run_protocol
from tcmdp.deep.report.runs import load_run
from tcmdp.deep.train import TrainConfig
from tcmdp.deep.train.rundir import is_done, run_id
from tcmdp.io import read_json
from tests.fake_runs import make_run

GOOD = json.dumps({"env": "Pendulum-v1", "method": "TD3", "steps": 300, "seed": 0})
# What a kill, a full disk or an editor leaves, and what the error says about it.
DAMAGE = {
    "empty": (b"", "it is empty"),
    "blank": (b"  \n", "it is empty"),
    "cut in half": (GOOD[: len(GOOD) // 2].encode(), "line 1 column"),
    "cut after a comma": (GOOD[:10].encode(), "line 1 column"),
    "zero bytes of a lost write": (b"\0" * 64, "line 1 column 1"),
    "not UTF-8": (b'{"env": "\xff"}', "byte 9 is not UTF-8"),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_read_json_names_the_file_where_it_breaks_and_what_to_do(tmp_path, damage):
    data, where = DAMAGE[damage]
    path = tmp_path / "x.json"
    path.write_bytes(data)
    with pytest.raises(ValueError, match="x.json: not ") as exc:
        read_json(path, "do this")
    assert str(exc.value).startswith(f"{path}: not ") and where in str(exc.value)
    assert str(exc.value).endswith("; do this")


def _damaged(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(GOOD[:17])
    return path


@pytest.mark.parametrize(
    ("read", "remedy"),
    [
        (lambda d: TrainConfig.from_json(d / "config.json"), "restore it, or train a new run in another directory"),
        (lambda d: run_id(d), "restore it, or train a new run in another directory"),
        (lambda d: load_run(d), "restore it (the run's training config)"),
    ],
)
def test_a_damaged_config_is_named_by_every_reader(tmp_path, read, remedy):
    config = _damaged(tmp_path / "config.json")
    with pytest.raises(ValueError, match="not valid JSON, truncated or edited") as exc:
        read(tmp_path)
    assert str(exc.value).startswith(str(config)) and remedy in str(exc.value)


def test_a_damaged_done_marker_is_named(tmp_path):
    _damaged(tmp_path / "done.json")
    with pytest.raises(ValueError, match=r"done.json: not valid JSON.*remove it; the run resumes from its checkpoint"):
        is_done(tmp_path, TrainConfig(env="Pendulum-v1"))


@pytest.mark.parametrize(
    "argv",
    [
        lambda d: ["train", "--resume", str(d)],
        lambda d: ["evaluate", str(d), "--protocol", "static"],
        lambda d: ["report", str(d), "--out", str(d / "report")],
    ],
)
def test_commands_on_a_run_with_a_damaged_config_give_one_line_naming_it(tmp_path, capsys, argv):
    run = tmp_path / "run"
    config = _damaged(run / "config.json")
    (run / "agents").mkdir()
    (run / "agents" / "agent-000000100.pt").write_bytes(b"x")
    with pytest.raises(SystemExit) as exc:
        main(argv(run))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{config}: not valid JSON, truncated or edited" in err


def test_a_damaged_result_or_partial_file_is_computed_again_after_a_warning(tmp_path, capsys):
    out = tmp_path / "eval" / "static.json"
    runs = []

    def compute(partial):
        runs.append(dict(partial.done))
        partial.save("a", 1)
        return {"value": 1}

    settings = {"n": 1}
    assert run_protocol("static", out, settings, compute)["value"] == 1
    assert run_protocol("static", out, settings, compute)["value"] == 1 and len(runs) == 1  # finished: reused
    _damaged(out)
    _damaged(out.with_suffix(".partial.json"))
    assert run_protocol("static", out, settings, compute)["value"] == 1
    err = capsys.readouterr().err
    assert f"warning: {out}: not valid JSON, truncated or edited" in err and "the protocol runs again" in err
    assert f"{out.with_suffix('.partial.json')}: not valid JSON" in err and "its chunks are computed again" in err
    assert runs == [{}, {}] and json.loads(out.read_text())["value"] == 1


def test_the_report_leaves_out_a_damaged_result_and_says_so(tmp_path):
    run = make_run(tmp_path, "TD3", "Pendulum-v1", 0, -500.0)
    _damaged(run / "eval" / "static.json")
    warnings: list[str] = []
    loaded = load_run(run, warnings)
    assert "static.json" not in loaded.evals and "tc_worst.json" in loaded.evals
    assert any(f"{run / 'eval' / 'static.json'}: not valid JSON" in w and "tcmdp evaluate" in w for w in warnings)


def test_a_damaged_sweep_state_is_named_with_what_to_do(tmp_path, capsys):
    from tcmdp.deep.sweep.engine import STATE_FILE

    state = _damaged(tmp_path / STATE_FILE)
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "demo", "--out", str(tmp_path), "--report-only"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"{state}: not valid JSON, truncated or edited" in err and "remove it: the sweep then reruns" in err
