"""paper_figures/hopper.py: a training wave archived, its cost per method and its README generated from the
records, a run still training left out and named, and a second archive into the same folder keeping the CPUs
of the first."""

from __future__ import annotations

import json

import pytest

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir
from tcmdp.deep.train.metrics import read_metrics
from tcmdp.deep.train.rundir import mark_done


def _sweep(root) -> None:
    """Two finished Hopper-v5 runs and one not finished, with the task records a sweep keeps."""
    tasks = {}
    for method in ("TD3", "TC-M2TD3", "DR"):
        key = f"Hopper-v5/{method}/seed-0"
        td3 = TD3Config(learning_starts=100, batch_size=8, hidden=16)
        cfg = TrainConfig(env="Hopper-v5", method=method, steps=300, checkpoint_every=150, log_every=50, td3=td3)
        run = prepare_run_dir(root / "runs" / key, cfg)
        if method != "DR":
            assert Trainer(cfg, run, progress=False).run() == "done"
            mark_done(run, cfg)
        tasks[f"train:{key}"] = {
            "run": key,
            "kind": "train",
            "state": "done" if method != "DR" else "running",
            "fingerprint": "f",
            "attempts": 1,
            "wall_s": 2.5,
        }
    invocation = {"command": "tcmdp sweep hopper-budget --out X", "commit": "abc", "wall_s": 7.0}
    (root / "sweep.json").write_text(json.dumps({"spec": "hopper-budget", "tasks": tasks, "invocations": [invocation]}))


@pytest.mark.slow
def test_a_wave_is_archived_with_its_cost_and_a_generated_readme(tmp_path, monkeypatch):
    from paper_figures import hopper

    sweep, archive = tmp_path / "sweep", tmp_path / "archive"
    _sweep(sweep)
    monkeypatch.setattr(hopper, "BUDGET_RECORD", tmp_path / "no-record.json")
    assert hopper.main([str(sweep), "--out", str(archive), "--note", "tests shared the cores"]) == 0
    record = json.loads((archive / "run.json").read_text())
    assert record["notes"] == ["tests shared the cores"]
    assert record["runs"] == ["Hopper-v5/TC-M2TD3/seed-0", "Hopper-v5/TD3/seed-0"]
    assert record["warnings"] == ["not trained, left out: Hopper-v5/DR/seed-0"]
    assert record["cpus"] == [hopper.cpu()]
    for method in ("TD3", "TC-M2TD3"):
        rows = read_metrics(archive / "runs" / "Hopper-v5" / method / "seed-0")
        # Learning windows only: the rows of steps 150..300 (after learning_starts=100, windows of 50 steps).
        learning = [r for r in rows if r["step"] > 100]
        expected = 200 / sum(50 / r["sps"] for r in learning)
        assert record["training_rates"][method]["learning_sps"] == pytest.approx(expected)
        assert record["training_rates"][method]["steps"] == 300
    text = (archive / "README.md").read_text()
    assert f"| TD3 | 1 | 300 | {record['training_rates']['TD3']['learning_sps']:.0f} |" in text
    assert "not scored" in text and "- not trained, left out: Hopper-v5/DR/seed-0" in text
    assert f"Training took {record['cost']['total']['train_s']:,.0f} worker-seconds" in text
    assert "tcmdp sweep hopper-budget --out X" in text and "- tests shared the cores" in text
    # A second wave into the same archive keeps the CPUs the first recorded.
    record["cpus"] = ["Another CPU"]
    (archive / "run.json").write_text(json.dumps(record))
    assert hopper.main([str(sweep), "--out", str(archive)]) == 0
    again = json.loads((archive / "run.json").read_text())
    assert again["cpus"] == sorted(["Another CPU", hopper.cpu()]) and again["notes"] == ["tests shared the cores"]
