"""``tcmdp sweep SPEC --estimate``: the arithmetic of the cost model, what it prints (the rates' machine and
threads, an env whose rates stand in for another's), the shipped rates record covering every method of the
``paper`` preset, and that nothing starts (no Ray, no ``--out``)."""

from __future__ import annotations

import json
import re

import pytest

from tcmdp.cli import main as cli_main
from tcmdp.deep.methods import METHODS
from tcmdp.deep.sweep.estimate import estimate, format_estimate, load_lookahead_rates, load_rates, shipped_rates
from tcmdp.deep.sweep.presets import PRESETS
from tcmdp.deep.sweep.spec import Grid, SweepSpec

RATES = {
    "Pendulum-v1": {
        "warmup_sps": 1000.0,
        "learning_sps": {"TD3": 100.0, "M2TD3": 50.0},
        "static_episode_s": 0.5,
        "rollout_sps": 2000.0,
        "adversary_sps": 200.0,
    }
}
EVAL = {
    "grid_size": 4,
    "episodes": 2,
    "n_envs": 8,
    "horizon": 200,
    "fixed_episodes": 3,
    "adversary_steps": 1000,
    "natures": "learned",
}


@pytest.fixture
def record(tmp_path):
    path = tmp_path / "sweep_rates.json"
    machine = {"cpu": "Test CPU 9000", "cores": 2, "load_average": [0.1, 0.1, 0.1]}
    extra = {"rates": RATES, "task_overhead_s": 1.0, "smoke": False}
    data = {"commit": "abcdef0123", "date": "2026-01-01T00:00:00", "machine": machine, "extra": extra}
    path.write_text(json.dumps({**data, "threads": {"torch per sweep task": 1, "tasks side by side": 2}}))
    return path


def spec(env: str = "Pendulum-v1", **evaluation) -> SweepSpec:
    grid = Grid("main", (env,), ("TD3", "M2TD3"), (0, 1), {"steps": 2100}, {"learning_starts": 100})
    return SweepSpec("est", (grid,), {**EVAL, **evaluation})


def test_the_planning_nature_costs_its_lookaheads_at_the_rollout_rate(record):
    learned = estimate(spec(), load_rates(record), workers=2).methods["TD3"].eval_s
    both = estimate(spec(natures="learned,planning"), load_rates(record), workers=2).methods["TD3"].eval_s
    planning = estimate(spec(natures="planning"), load_rates(record), workers=2).methods["TD3"].eval_s
    # Pendulum (d = 2): 1 + 4 corners + 4 faces + 4 samples = 13 candidates, each a 10-step lookahead, at every
    # step of 10 episodes of 200 steps: 260,000 steps at 2000/s = 130 s per run, and 1 s to play the episodes.
    assert both - learned == pytest.approx(2 * 131.0)
    assert planning - learned == pytest.approx(2 * (130.0 - 5.0))  # no adversary training (1000 steps at 200/s)
    # On a 3 x 3 start grid with 2 episodes at each point the planning nature plays 18 episodes, not 10.
    grid = spec(natures="planning", adversary_start_grid=3, adversary_episodes=2)
    on_grid = estimate(grid, load_rates(record), workers=2).methods["TD3"].eval_s
    assert on_grid - planning == pytest.approx(2 * 131.0 * (18 - 10) / 10)


def test_the_horizon_and_search_natures_cost_their_futures_at_the_lookahead_rates(record):
    rates = {"Pendulum-v1": {"sim_step_s": 1e-4, "policy_call_s": 1e-3, "policy_row_s": 1e-5}}
    learned = estimate(spec(), load_rates(record), workers=2, lookahead=rates).methods["TD3"].eval_s
    horizon = estimate(spec(natures="learned,horizon"), load_rates(record), 2, rates).methods["TD3"].eval_s
    search = estimate(spec(natures="learned,search"), load_rates(record), 2, rates).methods["TD3"].eval_s
    # Horizon, 200 steps, re-plans at 0, 50, 100, 150 with 1 + 4 + 4 + 2 candidates, one more after the first:
    # 11 * 200 + 12 * (150 + 100 + 50) = 5800 steps, 199 + 149 + 99 + 49 = 496 calls of 11 or 12 rows.
    steps, calls, rows = 5800, 496, 11 * 199 + 12 * (149 + 99 + 49)
    per_episode = steps * 1e-4 + calls * 1e-3 + rows * 1e-5
    # Each run: its 10 episodes' futures, and the nature's own 10 episodes at the rollout rate.
    assert horizon - learned == pytest.approx(2 * (10 * per_episode + 1.0))
    # Search: 64 // 16 = 4 generations of 16 episodes of 200 steps, one call a step but the first.
    per_episode = 4 * 16 * 200 * 1e-4 + 4 * 199 * 1e-3 + 4 * 16 * 199 * 1e-5
    assert search - learned == pytest.approx(2 * (10 * per_episode + 1.0))
    assert estimate(spec(natures="learned,horizon"), load_rates(record), 2).methods["TD3"].eval_s > learned


def test_the_shipped_lookahead_rates_cover_the_envs_the_natures_are_measured_on():
    rates = load_lookahead_rates()
    assert {"Hopper-v5", "Walker2d-v5", "Pendulum-v1"} <= set(rates)
    assert all(v > 0 for entry in rates.values() for v in entry.values())


def test_a_lookahead_rates_file_of_the_wrong_shape_is_refused_by_name(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"extra": {"rates": {"Hopper-v5": {"sim_step_s": -1}}}}))
    with pytest.raises(ValueError, match="Hopper-v5 needs positive"):
        load_lookahead_rates(bad)
    bad.write_text("[]")
    with pytest.raises(ValueError, match="has no extra.rates"):
        load_lookahead_rates(bad)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ([], "has no extra.rates (an object of rates by env)"),
        ({"extra": []}, "has no extra.rates (an object of rates by env)"),
        ({"extra": {"rates": {"Hopper-v5": 3}}}, "Hopper-v5 needs learning_sps, an object of rates by method"),
        ({"extra": {"rates": {"Hopper-v5": {"learning_sps": [1]}}}}, "Hopper-v5 needs learning_sps, an object"),
        (
            {"extra": {"rates": {"Hopper-v5": {"learning_sps": {"TD3": True}, "warmup_sps": 1}}}},
            "the rates of Hopper-v5 must all be positive numbers",
        ),
    ],
)
def test_a_rates_file_of_the_wrong_shape_is_refused_by_name(tmp_path, content, message):
    bad = tmp_path / "rates.json"
    bad.write_text(json.dumps(content))
    with pytest.raises(ValueError, match=re.escape(message)):
        load_rates(bad)


def test_the_estimate_adds_up_every_task_of_the_spec(record):
    est = estimate(spec(), load_rates(record), workers=2)
    # A TD3 run: warm-up 100 / 1000 + learning 2000 / 100 + 1 s overhead. Its evaluations: a 4x4 grid x 2
    # episodes at 0.5 s in 2 shards of 8 points (8 s + 1 each) and their merge (1); 5 schedules x 3 episodes x
    # 200 steps at 2000/s (1.5 + 1); 1000 adversary steps at 200/s, then its 10 episodes of 200 steps (5 + 1 + 1).
    evals = 2 * 9.0 + 1.0 + 2.5 + 7.0
    assert est.methods["TD3"].runs == 2
    assert est.methods["TD3"].train_s == pytest.approx(2 * 21.1)
    assert est.methods["TD3"].eval_s == pytest.approx(2 * evals)
    assert est.methods["M2TD3"].train_s == pytest.approx(2 * (0.1 + 40.0 + 1.0))  # learns at 50/s
    assert est.total_s == pytest.approx(2 * (21.1 + evals) + 2 * (41.1 + evals))
    assert est.wall_s == pytest.approx(est.total_s / 2)
    # On many workers, the wall time is the longest run: M2TD3's training, then its longest task (a shard).
    assert estimate(spec(), load_rates(record), workers=100).wall_s == pytest.approx(41.1 + 9.0)
    assert est.stand_ins == {}


def test_the_estimate_says_where_its_rates_come_from(record):
    text = format_estimate(estimate(spec("Hopper-v5"), load_rates(record), workers=4))
    assert f"on 4 workers, from the rates in {record}" in text
    assert "Test CPU 9000 (2 cores" in text and "torch per sweep task 1, tasks side by side 2" in text
    assert "Hopper-v5 was not measured: the rates of Pendulum-v1 stand in" in text
    assert "smoke size" not in text
    rows = {line.split()[0]: line.split() for line in text.splitlines() if line.split()[:1] in (["TD3"], ["total"])}
    assert rows["TD3"][1] == "2" and rows["total"][1] == "4"


def test_a_record_without_a_method_or_with_a_bad_rate_is_refused(record, tmp_path):
    one = Grid("main", ("Pendulum-v1",), ("RARL",), (0,), {"steps": 2100}, {"learning_starts": 100})
    with pytest.raises(ValueError, match="has no learning rate of RARL on Pendulum-v1"):
        estimate(SweepSpec("x", (one,), EVAL), load_rates(record), workers=1)
    bad = json.loads(record.read_text())
    bad["extra"]["rates"]["Pendulum-v1"]["rollout_sps"] = 0
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="the rates of Pendulum-v1 must all be positive numbers"):
        load_rates(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="cannot be read"):
        load_rates(tmp_path / "missing.json")


def test_the_shipped_rates_cover_every_method_of_the_paper_preset():
    record = load_rates(shipped_rates())
    assert all(set(METHODS) <= set(r["learning_sps"]) for r in record["extra"]["rates"].values())
    est = estimate(PRESETS["paper"], record, workers=64)
    assert sum(m.runs for m in est.methods.values()) == 5 * 12 * 10
    assert est.wall_s >= est.total_s / 64


def test_cli_estimate_needs_no_out_and_starts_nothing(record, tmp_path, capsys):
    import ray

    path = tmp_path / "est.toml"
    path.write_text(
        'envs = ["Pendulum-v1"]\nmethods = ["TD3"]\nseeds = [0, 1, 2]\nsteps = 2100\n[td3]\nlearning_starts = 100\n'
    )
    assert cli_main(["sweep", str(path), "--estimate", "--workers", "3", "--rates", str(record)]) == 0
    printed = capsys.readouterr().out
    assert "Estimate of sweep 'est' on 3 workers" in printed and "wall time on 3 workers" in printed
    assert [line.split()[1] for line in printed.splitlines() if line.startswith("TD3 ")] == ["3"]
    assert not ray.is_initialized() and not list(tmp_path.glob("*/sweep.json"))
    with pytest.raises(SystemExit) as exit_:
        cli_main(["sweep", str(path)])
    assert exit_.value.code == 2 and "--out DIR is required unless --estimate" in capsys.readouterr().err
