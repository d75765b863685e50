"""benchmarks/training_budget.py: the rule that turns a held-out curve into a training budget, and the script on
two tiny trained runs laid out as the ``pendulum-budget`` sweep leaves them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_benchmarks import load, read_record, run

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir
from tcmdp.deep.train.rundir import mark_done

budget = load("training_budget")
STEPS = list(range(1000, 11_000, 1000))


def test_a_curve_that_rises_then_plateaus_has_the_plateau_s_start_as_budget():
    curve = [-1200, -900, -600, -320, -210, -200, -195, -205, -200, -200]
    result = budget.flat_budget(STEPS, curve, window=3, tolerance=0.1)
    # final -201.7, rise 998.3, tolerance 99.8: -320 (at 4k) is outside, -210 (at 5k) and after inside.
    assert result["final"] == pytest.approx(-605 / 3)
    assert result["tol"] == pytest.approx(0.1 * (1200 - 605 / 3))
    assert result["budget"] == 5000 and result["flat"]


def test_a_curve_still_rising_in_its_last_quarter_is_not_flat():
    curve = [-1200, -1100, -1000, -900, -800, -700, -600, -500, -300, -100]
    result = budget.flat_budget(STEPS, curve, window=3, tolerance=0.1)
    assert result["budget"] > 0.75 * STEPS[-1] and not result["flat"]


def test_one_late_dip_moves_the_budget_past_it():
    curve = [-1200, -300, -200, -200, -200, -200, -600, -200, -200, -200]
    assert budget.flat_budget(STEPS, curve, window=3, tolerance=0.1)["budget"] == 8000


def test_too_few_scorings_are_refused():
    with pytest.raises(ValueError, match="more than window=3 scorings, got 3"):
        budget.flat_budget([1, 2, 3], [0.0, 1.0, 2.0], window=3, tolerance=0.1)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-2000, 0), min_size=5, max_size=30), st.integers(1, 4), st.floats(0.01, 0.5))
def test_the_budget_is_the_first_step_after_which_every_scoring_is_in_the_band(curve, window, tolerance):
    steps = [1000 * (i + 1) for i in range(len(curve))]
    result = budget.flat_budget(steps, curve, window, tolerance)
    i = steps.index(result["budget"])
    inside = np.abs(np.asarray(curve) - result["final"]) <= result["tol"]
    assert inside[i + 1 :].all()  # every scoring after the budget is in the band...
    assert i == 0 or not inside[i - 1] or i == len(curve) - 1  # ...and the one before it is not
    assert result["flat"] == (result["budget"] <= 0.75 * steps[-1])


def tiny_run(root, method: str, seed: int, env: str = "Pendulum-v1"):
    """A finished 400-step run with an agent every 100 steps, where the pendulum-budget sweep puts it."""
    cfg = TrainConfig(
        env=env,
        method=method,
        steps=400,
        seed=seed,
        checkpoint_every=100,
        log_every=100,
        metrics="jsonl",
        td3=TD3Config(learning_starts=100, batch_size=32, hidden=32),
    )
    out = prepare_run_dir(root / "runs" / env / method / f"seed-{seed}", cfg)
    assert Trainer(cfg, out, progress=False).run() == "done"
    mark_done(out, cfg)


@pytest.mark.slow
def test_the_script_scores_every_kept_agent_and_writes_its_record(tmp_path):
    sweep = tmp_path / "sweep"
    for method in ("TD3", "TC-RARL"):
        tiny_run(sweep, method, 0)
    (sweep / "runs" / "Pendulum-v1" / "TD3" / "seed-1").mkdir()  # a run not finished: left out
    args = (str(sweep), "--out", str(tmp_path / "scores"), "--grid", "2", "--episodes", "1", "--window", "2")
    proc = run("training_budget.py", *args, "--no-doc", "--no-progress", records=tmp_path)
    assert "Traceback" not in proc.stderr, proc.stderr
    record = read_record(tmp_path / "pendulum_budget.json")
    runs = record["rounds"]["runs"]
    assert [(r["method"], r["seed"], r["steps"]) for r in runs] == [
        ("TD3", 0, [100, 200, 300, 400]),
        ("TC-RARL", 0, [100, 200, 300, 400]),
    ]
    assert all(len(r["scores"]) == 4 and all(-2000 < s <= 0 for s in r["scores"]) for r in runs)
    methods = {m["method"]: m for m in record["rounds"]["methods"]}
    assert methods["TD3"]["curve"] == runs[0]["scores"]  # one seed: the curve is its scores
    flat = [m["flat"] for m in methods.values()]
    assert proc.returncode == (0 if all(flat) else 1), proc.stdout + proc.stderr
    budgets = {m: x["budget"] for m, x in methods.items() if x["flat"]}
    assert record["extra"]["budgets"] == budgets  # each flat method's own budget
    # Training time from each run's metrics: every logged window's 100 steps over its steps per second.
    for r in runs:
        metrics = sweep / "runs" / "Pendulum-v1" / r["method"] / "seed-0" / "metrics.jsonl"
        sps = [json.loads(line)["sps"] for line in metrics.read_text().splitlines()]
        assert r["train_s"] == pytest.approx(sum(100 / x for x in sps))
    assert f"Training took {sum(r['train_s'] for r in runs):.0f} worker-seconds" in proc.stdout
    # The scores are kept per agent: a second run scores nothing again and gives the same numbers.
    files = sorted((tmp_path / "scores").rglob("agent-*.json"))
    assert len(files) == 8
    stamps = [f.stat().st_mtime_ns for f in files]
    again = run("training_budget.py", *args, "--no-doc", "--no-progress", records=tmp_path)
    assert again.returncode == proc.returncode and [f.stat().st_mtime_ns for f in files] == stamps
    again_runs = read_record(tmp_path / "pendulum_budget.json")["rounds"]["runs"]
    assert [r["scores"] for r in again_runs] == [r["scores"] for r in runs]


def test_a_folder_without_finished_runs_is_a_clear_error(tmp_path):
    proc = run("training_budget.py", str(tmp_path), "--out", str(tmp_path / "s"), "--no-doc", records=tmp_path)
    assert proc.returncode == 2
    assert f"{tmp_path} holds no finished Pendulum-v1 run under runs/Pendulum-v1/METHOD/seed-S" in proc.stderr


@pytest.mark.slow
def test_another_env_s_runs_get_a_record_and_page_of_their_own(tmp_path):
    sweep = tmp_path / "sweep"
    tiny_run(sweep, "TC-M2TD3", 0, env="Hopper-v5")
    args = (str(sweep), "--env", "Hopper-v5", "--out", str(tmp_path / "scores"), "--grid", "2", "--episodes", "1")
    proc = run("training_budget.py", *args, "--window", "2", "--no-doc", "--no-progress", records=tmp_path)
    assert "Traceback" not in proc.stderr, proc.stderr
    record = read_record(tmp_path / "hopper_budget.json")
    assert [(r["method"], r["steps"]) for r in record["rounds"]["runs"]] == [("TC-M2TD3", [100, 200, 300, 400])]
    # Scored on the 2^3 corners of Hopper-v5's Psi, and said so.
    scores = sorted((tmp_path / "scores").rglob("agent-100.json"))
    assert len(json.loads(scores[0].read_text())["returns"]) == 8
    assert "over a 2x2x2 grid of (world_friction, torso_mass, thigh_mass)" in proc.stdout
    assert "# Where does training flatten on Hopper-v5?" in proc.stdout
    assert not (tmp_path / "pendulum_budget.json").exists()
