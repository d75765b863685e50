"""benchmarks/bench_sweep.py at its smoke size: the throughput run and the rates run each leave a complete record,
and ``tcmdp sweep --estimate`` reads the rates one (never a speed check)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tcmdp.deep.sweep.estimate import estimate, load_rates
from tcmdp.deep.sweep.spec import Grid, SweepSpec

ROOT = Path(__file__).resolve().parents[3]
pytestmark = pytest.mark.slow


def bench(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "TCMDP_BENCH_RECORDS": str(tmp_path), "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "bench_sweep.py"), "--smoke", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_bench_sweep_smoke(tmp_path):
    proc = bench(tmp_path)
    assert "Traceback" not in proc.stderr, proc.stderr
    record = json.loads((tmp_path / "bench_sweep.json").read_text())
    assert record["benchmark"] == "bench_sweep" and record["commit"] and record["extra"]["smoke"] is True
    (row,) = record["rounds"]["rounds"]
    keys = ["sweep_1_worker_s", "sweep_2_workers_s", "one_process_s", "static_1_worker_s", "static_2_workers_s"]
    keys += ["local_startup_s", "cluster_startup_s", "two_nodes_s", "two_nodes_losing_one_s", "idle_sweep_s"]
    assert all(row[key] > 0 for key in keys)
    assert row["idle_tasks"] == 2 * 4  # per run: train, 2 static shards (a 2^3 grid in rows of 4), their merge
    names = [t["name"] for t in record["targets"]]
    assert len(names) == 6 and all(t["per_round"] for t in record["targets"])
    assert "two nodes (1 + 1 workers) vs one node (2 workers)" in names[3] and "node lost" in names[5]
    met = all(t["met"] for t in record["targets"] if t["op"] is not None)
    assert proc.returncode == (0 if met else 1), proc.stdout + proc.stderr


def test_bench_sweep_rates_smoke_feeds_the_estimate(tmp_path):
    proc = bench(tmp_path, "--rates", "--methods", "TD3", "M2TD3")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    record = load_rates(tmp_path / "sweep_rates.json")
    assert record["benchmark"] == "sweep_rates" and record["extra"]["smoke"] is True
    assert set(record["extra"]["rates"]["Hopper-v5"]["learning_sps"]) == {"TD3", "M2TD3"}
    assert record["extra"]["task_overhead_s"] > 0
    grid = Grid("main", ("Hopper-v5",), ("TD3", "M2TD3"), (0,), {"steps": 2000}, {"learning_starts": 100})
    est = estimate(SweepSpec("s", (grid,)), record, workers=2)
    assert est.total_s > 0 and est.source["smoke"] is True
