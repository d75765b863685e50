"""Throughput of ``tcmdp sweep`` on a local Ray instance, against one worker and against one process.

    python benchmarks/bench_sweep.py --steps 3000 --rounds 3 --grid-size 4          # the status table's run
    python benchmarks/bench_sweep.py --steps 300 --rounds 1 --grid-size 2 --smoke   # a quick check

Each round runs, one after another: the same 4 Hopper-v5 TD3 runs through the sweep with 1 worker and with 2
workers (torch on 1 thread per task), and one by one in this process with torch on every core (what the old
pipeline did); then the static grid of one trained run as shards through the sweep with 1 and with 2 workers.
Ratios are paired round by round. Ray's own cost: the local instance's start-up (to the first task's answer)
and the per-task cost of a sweep whose tasks have nothing to do, against a 2-minute run. Writes a JSON record
(commit, machine, threads, every round's raw numbers) to ``benchmarks/results/bench_sweep.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import ray
import records
import torch

from tcmdp.deep.sweep.engine import Options, Sweep
from tcmdp.deep.sweep.spec import Grid, SweepSpec
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir

ENV, RUNS = "Hopper-v5", 4


def spec(steps: int, starts: int, grid_size: int, protocols: tuple[str, ...]) -> SweepSpec:
    train = {"steps": steps, "checkpoint_every": steps, "log_every": max(1, steps // 4)}
    grid = Grid("main", (ENV,), ("TD3",), tuple(range(RUNS)), train, {"learning_starts": starts})
    # n_envs = one grid row's worth of points per shard: enough shards for 2 workers at any grid size.
    return SweepSpec("bench", (grid,), {"grid_size": grid_size, "episodes": 1, "n_envs": grid_size**2}, protocols)


def timed_sweep(s: SweepSpec, out: Path, workers: int) -> float:
    t0 = time.perf_counter()
    assert Sweep(s, out, Options(workers=workers, progress=False)).run(), f"a task failed, see {out}/sweep.json"
    return time.perf_counter() - t0


def one_process(s: SweepSpec, out: Path) -> float:
    """The runs one after another in this process, torch on every core (the old pipeline's default)."""
    torch.set_num_threads(len(os.sched_getaffinity(0)))
    t0 = time.perf_counter()
    for run in s.unique_runs():
        cfg = TrainConfig(**run.config)
        Trainer(cfg, prepare_run_dir(out / run.key, cfg), progress=False).run()
    return time.perf_counter() - t0


def _warm() -> None:
    import tcmdp.deep.sweep.tasks  # noqa: F401
    import tcmdp.deep.train.loop  # noqa: F401

    time.sleep(1.0)  # long enough that the two calls land on two workers


def reset_static(out: Path) -> None:
    for path in out.glob("runs/*/*/*/eval"):
        shutil.rmtree(path)
    (out / "sweep.json").unlink(missing_ok=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="env steps per run (default 3000)")
    parser.add_argument("--learning-starts", type=int, default=None, help="default: steps // 10")
    parser.add_argument("--grid-size", type=int, default=4, help="static grid points per psi dimension (default 4)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--record-dir", type=Path, help="where the record goes (default benchmarks/results)")
    args = parser.parse_args()
    starts = args.learning_starts if args.learning_starts is not None else args.steps // 10
    cores = len(os.sched_getaffinity(0))
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))

    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    ray.get(ray.remote(num_cpus=1)(lambda: None).remote())
    startup_s = time.perf_counter() - t0
    # Both workers up, with the trainer imported, before anything is timed (a second worker starting inside
    # the 2-worker configuration would be charged to it).
    ray.get([ray.remote(num_cpus=1)(_warm).remote() for _ in range(2)])

    train_spec = spec(args.steps, starts, args.grid_size, ())
    static_spec = spec(args.steps, starts, args.grid_size, ("static",))
    total_steps = RUNS * args.steps
    episodes = args.grid_size**3
    rounds = []
    for r in range(args.rounds):
        row: dict[str, float] = {}
        # The order alternates between rounds, so a drift of the machine's load favours no configuration.
        for name in ("sweep_1_worker", "sweep_2_workers", "one_process")[:: 1 if r % 2 == 0 else -1]:
            if name == "one_process":
                row["one_process_s"] = one_process(train_spec, tmp / f"{r}-one-process")
            else:
                row[f"{name}_s"] = timed_sweep(train_spec, tmp / f"{r}-{name}", 1 if name == "sweep_1_worker" else 2)
        trained = tmp / f"{r}-sweep_2_workers"
        for name, workers in (("static_1_worker", 1), ("static_2_workers", 2))[:: 1 if r % 2 == 0 else -1]:
            reset_static(trained)
            row[f"{name}_s"] = timed_sweep(static_spec, trained, workers)
        # Every task has nothing left to do: what is left is Ray's and the driver's cost per task.
        (trained / "sweep.json").unlink()
        row["idle_tasks"] = len(Sweep(static_spec, trained, Options()).tasks)
        row["idle_sweep_s"] = timed_sweep(static_spec, trained, 2)
        rounds.append(row)
        print(json.dumps({"round": r, **{k: round(v, 3) for k, v in row.items()}}), flush=True)
    ray.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)

    def per_round(num: str, den: str) -> list[float]:
        return [row[den] / row[num] for row in rounds]

    per_task = [row["idle_sweep_s"] / row["idle_tasks"] for row in rounds]
    tasks_per_run = rounds[0]["idle_tasks"] / RUNS
    overhead = [(startup_s / RUNS + t * tasks_per_run) / 120.0 for t in per_task]
    ratios = {
        "sweep_2_vs_1_worker": per_round("sweep_2_workers_s", "sweep_1_worker_s"),
        "sweep_2_workers_vs_one_process": per_round("sweep_2_workers_s", "one_process_s"),
        "static_2_vs_1_worker": per_round("static_2_workers_s", "static_1_worker_s"),
    }
    rates = {
        "env-steps/s, 2 workers": total_steps / statistics.median(r["sweep_2_workers_s"] for r in rounds),
        "env-steps/s, 1 worker": total_steps / statistics.median(r["sweep_1_worker_s"] for r in rounds),
        f"env-steps/s, one process on {cores} threads": total_steps
        / statistics.median(r["one_process_s"] for r in rounds),
        "static episodes/s, 2 workers": episodes / statistics.median(r["static_2_workers_s"] for r in rounds),
        "static episodes/s, 1 worker": episodes / statistics.median(r["static_1_worker_s"] for r in rounds),
        "Ray start-up s": startup_s,
        "per-task overhead s": statistics.median(per_task),
    }
    for key, value in rates.items():
        print(f"{key:>40}: {value:.2f}")
    targets = [
        records.target(
            f"sweep aggregate env-steps/s, 2 workers vs 1, {RUNS} {ENV} runs",
            measured=statistics.median(ratios["sweep_2_vs_1_worker"]),
            per_round=ratios["sweep_2_vs_1_worker"],
            goal=1.7,
            op=">=",
        ),
        records.target(
            f"sweep 2 workers vs one process on {cores} threads, {RUNS} {ENV} runs",
            measured=statistics.median(ratios["sweep_2_workers_vs_one_process"]),
            per_round=ratios["sweep_2_workers_vs_one_process"],
            goal=1.25,
            op=">=",
        ),
        records.target(
            f"sharded static grid episodes/s, 2 workers vs 1, {ENV}",
            measured=statistics.median(ratios["static_2_vs_1_worker"]),
            per_round=ratios["static_2_vs_1_worker"],
            goal=1.7,
            op=">=",
        ),
        records.target(
            "Ray start-up and per-task overhead, share of a 2-minute run",
            measured=statistics.median(overhead),
            per_round=overhead,
            goal=0.05,
            op="<",
            fmt="percent",
        ),
    ]
    for t in targets:
        print(f"{t['name']}: {t['measured']:.3f} (target {t['op']} {t['goal']}; {'met' if t['met'] else 'not met'})")
    records.write_record(
        "bench_sweep",
        args={k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        threads={"torch per sweep task": 1, "torch in the one process": cores},
        rounds={"rounds": rounds, "ray_startup_s": startup_s},
        targets=targets,
        unit="seconds of wall time per configuration and round",
        out=args.record_dir,
        extra={"rates": rates, "env_steps_per_config": total_steps, "static_episodes": episodes},
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
