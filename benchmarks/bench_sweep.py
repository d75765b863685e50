"""Throughput of ``tcmdp sweep`` at a real sweep's budget, on one node and on two; and the per-method rates that
``tcmdp sweep SPEC --estimate`` reads.

    python benchmarks/bench_sweep.py                   # throughput: runs of 6000 steps, 5000 of them learning
    python benchmarks/bench_sweep.py --rates           # every method's rates (deep/sweep/sweep_rates.json)
    python benchmarks/bench_sweep.py --smoke [--rates] # either at a tiny size: it runs, nothing more

Throughput, each round in alternating order: the same ``--runs`` Hopper-v5 TD3 runs through the sweep on a
local instance with 1 worker and with 2 (torch on 1 thread per task), and one after another in this process
with torch on every core; the static grid of one trained run as shards with 1 and with 2 workers; the per-task
cost of a sweep whose tasks have nothing left to do. Then on a cluster of two nodes of 1 CPU each
(``ray.cluster_utils.Cluster``, the driver joining it as ``--address`` does): the same runs 1 + 1, and again with
the second node killed halfway through its training (its task retried on the other node from its checkpoint).
Ray's start-up (to every node's first answer) is timed for the local instance and the cluster. Ratios are paired
round by round. Writes the record ``benchmarks/results/bench_sweep.json``.

Rates (``--rates``): every method trained once per ``--envs`` env, ``--workers`` side by side as a sweep runs
them (1 CPU, torch on 1 thread each), timing the warm-up (random actions until ``learning_starts``) apart from
the learning steps; then the three protocols of one trained TD3 run (seconds per static-grid episode, the fixed
adversaries' env-steps/s, the TC adversary's training steps/s) and the cost of a task with nothing to do. Writes
the record ``deep/sweep/sweep_rates.json`` (``$TCMDP_BENCH_RECORDS`` or ``--record-dir`` elsewhere), the file
``tcmdp sweep --estimate`` ships with; a ``--smoke`` record says so, and so does every estimate made from it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path

import ray
import records
import torch
from ray import cluster_utils

from tcmdp.deep.methods import METHODS
from tcmdp.deep.sweep.engine import Options, Sweep
from tcmdp.deep.sweep.estimate import RATES_FILE
from tcmdp.deep.sweep.spec import Grid, SweepSpec
from tcmdp.deep.sweep.tasks import read_record
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir

ENV = "Hopper-v5"
RATES_HOME = Path(__file__).resolve().parents[1] / "deep" / "sweep"
QUIET = {"log_to_driver": False, "logging_level": "WARNING"}


def spec(runs: int, steps: int, starts: int, grid_size: int, protocols: tuple[str, ...]) -> SweepSpec:
    train = {"steps": steps, "checkpoint_every": max(1, steps // 4), "log_every": max(1, steps // 20)}
    grid = Grid("main", (ENV,), ("TD3",), tuple(range(runs)), train, {"learning_starts": starts})
    # n_envs = one grid row's worth of points per shard: enough shards for 2 workers at any grid size.
    return SweepSpec("bench", (grid,), {"grid_size": grid_size, "episodes": 1, "n_envs": grid_size**2}, protocols)


def timed_sweep(s: SweepSpec, out: Path, workers: int | None = None) -> float:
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


def _warm() -> str:
    import tcmdp.deep.sweep.tasks  # noqa: F401
    import tcmdp.deep.train.loop  # noqa: F401

    time.sleep(1.0)  # long enough that the calls land on different workers
    return ray.get_runtime_context().get_node_id()


def start_local(workers: int) -> float:
    """A local instance of ``workers`` CPUs, each worker up with the trainer imported; its start-up seconds to the
    first task's answer."""
    t0 = time.perf_counter()
    ray.init(address="local", num_cpus=workers, include_dashboard=False, **QUIET)
    ray.get(ray.remote(num_cpus=1)(lambda: None).remote())
    startup = time.perf_counter() - t0
    ray.get([ray.remote(num_cpus=1)(_warm).remote() for _ in range(workers)])
    return startup


def start_cluster() -> tuple[cluster_utils.Cluster, float]:
    """Two nodes of 1 CPU each and this process as their driver; the start-up seconds until both have answered."""
    t0 = time.perf_counter()
    cluster = cluster_utils.Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    ray.init(address=cluster.address, **QUIET)
    nodes = set(ray.get([ray.remote(num_cpus=1)(_warm).remote() for _ in range(2)]))
    assert len(nodes) == 2, f"the warm-up tasks ran on {len(nodes)} node(s), not 2"
    return cluster, time.perf_counter() - t0


def sweep_losing_a_node(cluster: cluster_utils.Cluster, s: SweepSpec, out: Path) -> float:
    """The sweep of ``s`` with the non-head node killed halfway through its training; its wall seconds. A fresh
    node joins afterwards, so that the cluster has two nodes again."""
    head = cluster.head_node.node_id
    steps = s.unique_runs()[0].steps
    trains = [t.id for t in Sweep(s, out, Options()).tasks if t.kind == "train"]

    def kill_halfway() -> None:
        deadline = time.time() + 3600
        while time.time() < deadline:
            for task in trains:
                record = read_record(out, task)
                if record.get("node") not in (None, head) and record["step"] >= steps // 2:
                    (node,) = [n for n in cluster.worker_nodes if n.node_id == record["node"]]
                    cluster.remove_node(node, allow_graceful=False)
                    return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_halfway, daemon=True)
    killer.start()
    wall = timed_sweep(s, out)
    killer.join(timeout=1)
    assert not killer.is_alive(), "no training ran on the second node"
    cluster.add_node(num_cpus=1)
    return wall


def reset_static(out: Path) -> None:
    for path in out.glob("runs/*/*/*/eval"):
        shutil.rmtree(path)
    (out / "sweep.json").unlink(missing_ok=True)


def throughput(args: argparse.Namespace, tmp: Path) -> int:
    cores = len(os.sched_getaffinity(0))
    train_spec = spec(args.runs, args.steps, args.learning_starts, args.grid_size, ())
    static_spec = spec(args.runs, args.steps, args.learning_starts, args.grid_size, ("static",))
    rounds = []
    for r in range(args.rounds):
        row: dict[str, float] = {"local_startup_s": start_local(2)}
        order = 1 if r % 2 == 0 else -1  # a drift of the machine's load favours no configuration
        for name in ("sweep_1_worker", "sweep_2_workers", "one_process")[::order]:
            if name == "one_process":
                row["one_process_s"] = one_process(train_spec, tmp / f"{r}-one-process")
            else:
                row[f"{name}_s"] = timed_sweep(train_spec, tmp / f"{r}-{name}", 1 if name == "sweep_1_worker" else 2)
        trained = tmp / f"{r}-sweep_2_workers"
        for name, workers in (("static_1_worker", 1), ("static_2_workers", 2))[::order]:
            reset_static(trained)
            row[f"{name}_s"] = timed_sweep(static_spec, trained, workers)
        # Every task has nothing left to do: what is left is Ray's and the driver's cost per task.
        (trained / "sweep.json").unlink()
        row["idle_tasks"] = len(Sweep(static_spec, trained, Options()).tasks)
        row["idle_sweep_s"] = timed_sweep(static_spec, trained, 2)
        ray.shutdown()

        cluster, row["cluster_startup_s"] = start_cluster()
        try:
            for name in ("two_nodes", "two_nodes_losing_one")[::order]:
                out = tmp / f"{r}-{name}"
                row[f"{name}_s"] = (
                    timed_sweep(train_spec, out)
                    if name == "two_nodes"
                    else sweep_losing_a_node(cluster, train_spec, out)
                )
        finally:
            ray.shutdown()
            cluster.shutdown()
        rounds.append(row)
        print(json.dumps({"round": r, **{k: round(v, 3) for k, v in row.items()}}), flush=True)

    def per_round(num: str, den: str) -> list[float]:
        return [row[den] / row[num] for row in rounds]

    per_task = [row["idle_sweep_s"] / row["idle_tasks"] for row in rounds]
    tasks_per_run = rounds[0]["idle_tasks"] / args.runs
    overhead = [(row["local_startup_s"] / args.runs + t * tasks_per_run) / 120.0 for row, t in zip(rounds, per_task)]
    retry = [(row["two_nodes_losing_one_s"] - row["two_nodes_s"]) / row["two_nodes_s"] for row in rounds]
    ratios = {
        "2_vs_1_worker": per_round("sweep_2_workers_s", "sweep_1_worker_s"),
        "2_workers_vs_one_process": per_round("sweep_2_workers_s", "one_process_s"),
        "static_2_vs_1_worker": per_round("static_2_workers_s", "static_1_worker_s"),
        "two_nodes_vs_one": per_round("two_nodes_s", "sweep_2_workers_s"),
    }
    total_steps = args.runs * args.steps
    summary = {
        "env-steps/s, 1 worker": total_steps / statistics.median(r["sweep_1_worker_s"] for r in rounds),
        "env-steps/s, 2 workers on one node": total_steps / statistics.median(r["sweep_2_workers_s"] for r in rounds),
        "env-steps/s, 1 + 1 workers on two nodes": total_steps / statistics.median(r["two_nodes_s"] for r in rounds),
        f"env-steps/s, one process on {cores} threads": total_steps
        / statistics.median(r["one_process_s"] for r in rounds),
        "local Ray start-up s": statistics.median(r["local_startup_s"] for r in rounds),
        "two-node cluster start-up s": statistics.median(r["cluster_startup_s"] for r in rounds),
        "per-task overhead s": statistics.median(per_task),
        "lost node: extra wall s": statistics.median(r["two_nodes_losing_one_s"] - r["two_nodes_s"] for r in rounds),
    }
    for key, value in summary.items():
        print(f"{key:>45}: {value:.2f}")
    what = f"{args.runs} {ENV} runs of {args.steps} steps"
    # (name, per round, goal, op, format); each target reports the median of its rounds.
    wanted = [
        (f"sweep aggregate env-steps/s, 2 workers vs 1, {what}", ratios["2_vs_1_worker"], 1.7, ">=", "ratio"),
        (
            f"sweep 2 workers vs one process on {cores} threads, {what}",
            ratios["2_workers_vs_one_process"],
            1.25,
            ">=",
            "ratio",
        ),
        (f"sharded static grid episodes/s, 2 workers vs 1, {ENV}", ratios["static_2_vs_1_worker"], 1.7, ">=", "ratio"),
        (
            f"sweep on two nodes (1 + 1 workers) vs one node (2 workers), {what}",
            ratios["two_nodes_vs_one"],
            0.9,
            ">=",
            "ratio",
        ),
        ("Ray start-up and per-task overhead, share of a 2-minute run", overhead, 0.05, "<", "percent"),
        (
            f"a node lost halfway through its training: extra wall time, share of the sweep's, {what}",
            retry,
            None,
            None,
            "percent",
        ),
    ]
    targets = [
        records.target(name, measured=statistics.median(values), per_round=values, goal=goal, op=op, fmt=fmt)
        for name, values, goal, op, fmt in wanted
    ]
    verdict(targets)
    records.write_record(
        "bench_sweep",
        args=jsonable(args),
        threads={"torch per sweep task": 1, "torch in the one process": cores},
        rounds={"rounds": rounds},
        targets=targets,
        unit="seconds of wall time per configuration and round",
        out=args.record_dir,
        extra={"summary": summary, "smoke": args.smoke, "env_steps_per_config": total_steps},
    )
    return 0 if all(t["met"] for t in targets if t["op"] is not None) else 1


def measure_training(env: str, method: str, steps: int, starts: int, out: str) -> dict:
    """Train one run ``OUT/runs/ENV/METHOD/seed-0`` as a sweep task does (torch on 1 thread); the seconds of its
    warm-up and of its learning, and its config."""
    torch.set_num_threads(1)
    config = {"env": env, "method": method, "seed": 0, "steps": steps, "log_every": starts, "checkpoint_every": steps}
    cfg = TrainConfig(**config, td3={"learning_starts": starts})
    trainer = Trainer(cfg, prepare_run_dir(Path(out) / "runs" / env / method / "seed-0", cfg), progress=False)
    times = {"start": time.perf_counter()}

    def at_row(trainer: Trainer, row: dict) -> None:
        if trainer.step >= starts:
            times.setdefault("learning", time.perf_counter())

    trainer.run(callback=at_row)
    end = time.perf_counter()
    return {"warmup_s": times["learning"] - times["start"], "learning_s": end - times["learning"]}


def measure_protocol(run_dir: str, protocol: str, sizes: dict) -> float:
    """Seconds of one protocol of a trained run, as a sweep task runs it."""
    from tcmdp.deep.evaluation.api import Evaluation, ProtocolSettings, evaluate_run

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    settings = ProtocolSettings.from_flat(sizes)
    evaluate_run(Evaluation(run_dir=Path(run_dir), protocol=protocol), settings, progress=False)
    return time.perf_counter() - t0


def rates(args: argparse.Namespace, tmp: Path) -> int:
    from tcmdp.deep.sweep import tasks
    from tcmdp.env_registry import param_space

    methods = args.methods or list(METHODS)
    start_local(args.workers)
    train = ray.remote(num_cpus=1)(measure_training)
    protocol = ray.remote(num_cpus=1)(measure_protocol)
    learning = args.steps - args.learning_starts
    found, raw = {}, {}
    for env in args.envs:
        refs = {m: train.remote(env, m, args.steps, args.learning_starts, str(tmp)) for m in methods}
        times = {m: ray.get(ref) for m, ref in refs.items()}
        points = args.grid_size ** param_space(env).d
        sizes = {
            "grid_size": args.grid_size,
            "episodes": 1,
            "n_envs": points,
            "horizon": args.horizon,
            "fixed_episodes": 1,
            "adversary_steps": args.adversary_steps,
            "adversary_score_every": args.adversary_steps,  # one scoring at the end: the cap is what it trains
        }
        # The protocols of the TD3 run, one after another (each locks the run's eval/, as in a sweep).
        td3 = str(tmp / "runs" / env / "TD3" / "seed-0")
        walls = [ray.get(protocol.remote(td3, p, sizes)) for p in ("static", "fixed", "tc-worst")]
        found[env] = {
            "warmup_sps": args.learning_starts / statistics.median(t["warmup_s"] for t in times.values()),
            "learning_sps": {m: learning / t["learning_s"] for m, t in times.items()},
            "static_episode_s": walls[0] / points,
            "rollout_sps": 5 * args.horizon / walls[1],
            "adversary_sps": args.adversary_steps / walls[2],
        }
        raw[env] = {"training": times, "static_s": walls[0], "fixed_s": walls[1], "tc_worst_s": walls[2]}
        print(json.dumps({env: found[env]}), flush=True)
    # A task with nothing left to do (the training of a run that is done) costs Ray's and the task's overhead.
    env = args.envs[0]
    run_dir = tmp / "runs" / env / "TD3" / "seed-0"
    config = TrainConfig.from_json(run_dir / "config.json").to_json()
    idle = ray.remote(num_cpus=1, max_retries=0)(tasks.train)
    overheads = []
    for i in range(5):
        t0 = time.perf_counter()
        ray.get(idle.remote(str(tmp), f"idle-{i}", f"{env}/TD3/seed-0", config))
        overheads.append(time.perf_counter() - t0)
    ray.shutdown()
    records.write_record(
        Path(RATES_FILE).stem,  # the file tcmdp sweep --estimate reads
        args=jsonable(args),
        threads={"torch per sweep task": 1, "tasks side by side": args.workers},
        rounds={"raw": raw, "idle_task_s": overheads},
        targets=[],
        unit="seconds of wall time (raw); rates in env-steps/s",
        out=args.record_dir or os.environ.get("TCMDP_BENCH_RECORDS") or RATES_HOME,
        extra={"rates": found, "task_overhead_s": statistics.median(overheads), "smoke": args.smoke},
    )
    return 0


def verdict(targets: list[dict]) -> None:
    for t in targets:
        goal = f"target {t['op']} {t['goal']}; {'met' if t['met'] else 'not met'}" if t["op"] else "no target"
        print(f"{t['name']}: {t['measured']:.3f} ({goal})")


def jsonable(args: argparse.Namespace) -> dict:
    return {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}


SMOKE = {"steps": 300, "learning_starts": 100, "grid_size": 2, "rounds": 1, "runs": 2, "adversary_steps": 200}
FULL = {"steps": 6000, "learning_starts": 1000, "grid_size": 4, "rounds": 2, "runs": 2, "adversary_steps": 5000}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rates", action="store_true", help="measure every method's rates for --estimate")
    parser.add_argument("--smoke", action="store_true", help=f"a tiny size: {SMOKE}")
    parser.add_argument("--steps", type=int, help=f"env steps per run (default {FULL['steps']})")
    parser.add_argument("--learning-starts", type=int, help=f"default {FULL['learning_starts']}")
    parser.add_argument("--runs", type=int, help=f"runs per configuration (default {FULL['runs']})")
    parser.add_argument(
        "--grid-size", type=int, help=f"static grid points per psi dimension (default {FULL['grid_size']})"
    )
    parser.add_argument("--rounds", type=int, help=f"default {FULL['rounds']}")
    parser.add_argument(
        "--adversary-steps", type=int, help=f"--rates: TC adversary steps (default {FULL['adversary_steps']})"
    )
    parser.add_argument("--horizon", type=int, default=1000, help="--rates: fixed adversaries' episode length")
    parser.add_argument("--envs", nargs="+", default=[ENV], help="--rates: the envs to measure")
    parser.add_argument("--methods", nargs="+", help="--rates: the methods to measure (default: all)")
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)), help="--rates: tasks side by side")
    parser.add_argument("--record-dir", type=Path, help="where the record goes")
    args = parser.parse_args()
    for key, value in (SMOKE if args.smoke else FULL).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    if args.smoke:
        args.horizon = min(args.horizon, 50)
    if not 0 < args.learning_starts < args.steps:
        parser.error(f"--learning-starts must be in (0, --steps {args.steps}), got {args.learning_starts}")
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        return rates(args, tmp) if args.rates else throughput(args, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
