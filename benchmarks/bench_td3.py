"""TD3 training speed against an in-run eager reference, and replay-buffer memory.

The reference is a plain eager-torch TD3 loop of the same shape as CleanRL's ``td3_continuous_action.py``
(``benchmarks/eager_td3.py``): ``gymnasium.make("Hopper-v5")``, two separate ``nn.Sequential``-style Q-networks,
default Adam, a numpy replay buffer sampled into fresh tensors every step, one update per env step, the actor every
second step, parameter-by-parameter Polyak copies, and a loss read back every 100 steps for logging.
Ours is ``tcmdp.deep.train.Trainer`` (the code ``tcmdp train`` runs) with TD3 and every TC method.

Both use the paper's hyper-parameters (256-256 MLPs, batch 256). Every configuration lives in this one
process: each first plays ``--learning-starts`` random steps and one untimed chunk, then the configurations
take turns, ``--repeats`` rounds of ``--chunk`` env-steps each *after* learning starts (env step, action
inference, buffer write, sample, update). The CPU is shared with other jobs whose load comes and goes, so
fine interleaving keeps every configuration under the same conditions; medians are reported, of the rates
and of the per-round ratios to the reference.

    python benchmarks/bench_td3.py          # the table of docs/training.md (a few minutes); benchmarks/results/*.json
    python benchmarks/bench_td3.py --chunk 50 --repeats 2 --methods TD3 --no-memory --record-dir /tmp   # smoke run
    python benchmarks/bench_td3.py --optimiser       # FusedAdam against torch.optim.Adam(fused=True) and foreach
    python benchmarks/bench_td3.py --devices cpu cuda --methods TD3 TC-M2TD3   # the GPU against the CPU

``--optimiser`` times only the optimiser: one Adam step on TD3's actor and one on its twin critic (the env's
sizes, fixed gradients), ``--opt-steps`` of them per round, each implementation in turn and the order alternating
between rounds; it prints the median and range of the per-round ratios to ``torch.optim.Adam(fused=True)``
and records every round in ``bench_td3_optimiser.json``.

``--thread-counts 1 2 --load 1`` times one TD3 trainer with each torch thread count in turn (``torch.set_num_threads``
between chunks, the order alternating between rounds) while ``--load`` busy-looping processes occupy cores, as other
jobs do on a shared machine; it prints the median paired ratio of each count to the first and records every round
in ``bench_td3_threads.json``.

``--devices cpu cuda`` trains each of ``--methods`` once per device in this one process, the trainers taking turns
chunk by chunk (the order reversing between rounds; a CUDA chunk ends with ``torch.cuda.synchronize``), and
records each device's median paired ratio to the first in ``bench_td3_devices.json``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path
from tempfile import TemporaryDirectory

import records
import torch
from eager_td3 import EagerTD3

from tcmdp import PARAM_SPACES
from tcmdp.deep.agents import METHODS, ReplayBuffer, TD3Config
from tcmdp.deep.envs import make_env
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir

TC_METHODS = [name for name, m in METHODS.items() if m.nature == "tc"]


# --- ours ----------------------------------------------------------------------------------------------------
class Ours:
    """``tcmdp.deep.train.Trainer`` (what ``tcmdp train`` runs) for one method, advanced ``n`` steps at a time."""

    def __init__(
        self, env_id: str, method: str, learning_starts: int, capacity: int, seed: int, tmp: str, device: str = "cpu"
    ) -> None:
        cfg = TrainConfig(
            env=env_id,
            method=method,
            device=device,
            steps=capacity,
            seed=seed,
            log_every=10**9,
            checkpoint_every=10**9,
            td3=TD3Config(learning_starts=learning_starts),
        )
        self.trainer = Trainer(cfg, prepare_run_dir(Path(tmp) / f"{method}-{device}", cfg), progress=False)

    def run(self, n: int) -> None:
        self.trainer.run(until=self.trainer.step + n)


# --- memory ------------------------------------------------------------------------------------------------
def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024


def buffer_memory(env_id: str, variant: str, capacity: int) -> tuple[float, float]:
    """(MiB of the storage, MiB of resident memory it adds once every row is written)."""
    env = make_env(env_id, variant=variant)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    before = _rss_mib()
    buf = ReplayBuffer(capacity, obs_dim, act_dim, PARAM_SPACES[env_id], torch.device("cpu"))
    buf.storage.fill_(1.0)
    grown, nbytes = _rss_mib() - before, buf.nbytes
    del buf
    return nbytes / 2**20, grown


def optimiser_rounds(env_id: str, repeats: int, steps: int, seed: int) -> dict[str, list[float]]:
    """Optimiser steps per second of each Adam, round by round (see the module docstring)."""
    from tcmdp.deep.agents.nets import Actor, TwinCritic
    from tcmdp.deep.agents.td3 import FusedAdam, PublicAdam

    env = make_env(env_id)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    torch.manual_seed(seed)

    def networks() -> list[list[torch.nn.Parameter]]:
        bound = torch.ones(act_dim)
        groups = [
            list(Actor(obs_dim, act_dim, -bound, bound).parameters()),
            list(TwinCritic(obs_dim + act_dim).parameters()),
        ]
        for p in groups[0] + groups[1]:
            p.grad = torch.randn_like(p) * 1e-2
        return groups

    makers = {
        "torch.optim.Adam(fused=True)": lambda ps: torch.optim.Adam(ps, lr=3e-4, fused=True),
        "ours: FusedAdam": lambda ps: FusedAdam(ps, 3e-4),
        "ours: PublicAdam (foreach fallback)": lambda ps: PublicAdam(ps, 3e-4),
    }
    opts = {name: [make(ps) for ps in networks()] for name, make in makers.items()}

    def rate(group: list, n: int) -> float:
        start = time.perf_counter()
        for _ in range(n):
            for opt in group:
                opt.step()
        return n / (time.perf_counter() - start)

    for group in opts.values():
        rate(group, max(1, steps // 5))  # warm-up
    rates: dict[str, list[float]] = {name: [] for name in opts}
    for rep in range(repeats):
        order = list(opts) if rep % 2 == 0 else list(reversed(opts))
        for name in order:
            rates[name].append(rate(opts[name], steps))
    return rates


def _busy() -> None:
    while True:
        pass


def run_thread_counts(args: argparse.Namespace) -> int:
    import multiprocessing

    counts = args.thread_counts
    loaders = [multiprocessing.Process(target=_busy, daemon=True) for _ in range(args.load)]
    for proc in loaders:
        proc.start()
    try:
        with TemporaryDirectory() as tmp:
            steps = args.learning_starts + args.chunk * (len(counts) * (args.repeats + 1))
            run = Ours(args.env, "TD3", args.learning_starts, steps, args.seed, tmp)
            run.run(args.learning_starts + args.chunk)  # random phase and a warm-up chunk
            rates: dict[int, list[float]] = {n: [] for n in counts}
            for rep in range(args.repeats):
                for n in counts if rep % 2 == 0 else list(reversed(counts)):
                    torch.set_num_threads(n)
                    start = time.perf_counter()
                    run.run(args.chunk)
                    rates[n].append(args.chunk / (time.perf_counter() - start))
                print(
                    f"  round {rep}: " + ", ".join(f"{n} thread(s) {r[-1]:.0f}" for n, r in rates.items()), flush=True
                )
    finally:
        for proc in loaders:
            proc.terminate()
    head = f"torch threads ({os.cpu_count()} cores, {args.load} busy)"
    print(f"\n| {head} | env-steps/s (median) | vs {counts[0]} (paired) |")
    print("|---|---|---|")
    targets = []
    for n, r in rates.items():
        per_round = [a / b for a, b in zip(r, rates[counts[0]])]
        print(f"| {n} | {statistics.median(r):.0f} | {statistics.median(per_round):.2f}x |")
        if n != counts[0]:
            label = f"TD3 training, {n} vs {counts[0]} torch threads, {args.load} core(s) busy, {args.env}"
            targets.append(records.target(label, measured=statistics.median(per_round), per_round=per_round))
    records.write_record(
        "bench_td3_threads",
        args=vars(args),
        threads={"torch": counts},
        rounds={str(n): r for n, r in rates.items()},
        targets=targets,
        unit="env-steps per second (after learning starts), per round and torch thread count",
        out=args.record_dir,
        extra={"min_per_count": {str(n): min(r) for n, r in rates.items()}},
    )
    return 0


def run_devices(args: argparse.Namespace) -> int:
    """Each of ``--methods`` trained on each of ``--devices`` in turn, chunk by chunk; ratios to the first device."""
    devices = args.devices
    if len(set(devices)) != len(devices):
        raise SystemExit(f"bench_td3: error: --devices must differ, got {devices}")
    with TemporaryDirectory() as tmp:
        steps = args.learning_starts + args.chunk * (args.repeats + 1)
        runs = {
            (m, d): Ours(args.env, m, args.learning_starts, steps, args.seed, tmp, device=d)
            for m in args.methods
            for d in devices
        }
        for run in runs.values():  # the random phase, then one untimed chunk (warm-up, CUDA's first kernels)
            run.run(args.learning_starts + args.chunk)
        rates: dict[tuple[str, str], list[float]] = {key: [] for key in runs}
        for rep in range(args.repeats):
            for key in runs if rep % 2 == 0 else list(reversed(runs)):
                start = time.perf_counter()
                runs[key].run(args.chunk)
                if key[1].startswith("cuda"):
                    torch.cuda.synchronize()
                rates[key].append(args.chunk / (time.perf_counter() - start))
            print(f"  round {rep}: " + ", ".join(f"{m} on {d} {r[-1]:.0f}" for (m, d), r in rates.items()), flush=True)
    print(f"\n| method | device | env-steps/s (median) | vs {devices[0]} (median paired) |")
    print("|---|---|---|---|")
    targets = []
    for (m, d), r in rates.items():
        per_round = [a / b for a, b in zip(r, rates[(m, devices[0])])]
        print(f"| {m} | {d} | {statistics.median(r):.0f} | {statistics.median(per_round):.2f}x |")
        if d != devices[0]:
            label = f"{m} training speed on {d} vs {devices[0]} ({args.threads} torch thread(s)), {args.env}"
            targets.append(records.target(label, measured=statistics.median(per_round), per_round=per_round))
    cuda = torch.cuda.get_device_name() if torch.cuda.is_available() else None
    records.write_record(
        "bench_td3_devices",
        args=vars(args),
        threads={"torch": args.threads},
        rounds={f"{m} on {d}": r for (m, d), r in rates.items()},
        targets=targets,
        unit="env-steps per second (after learning starts), per round, method and device",
        out=args.record_dir,
        extra={"cuda_device": cuda},
    )
    return 0


def run_optimiser(args: argparse.Namespace) -> int:
    rates = optimiser_rounds(args.env, args.repeats, args.opt_steps, args.seed)
    ref = "torch.optim.Adam(fused=True)"
    print(f"\n| Adam ({args.env} TD3 actor + twin critic) | steps/s (median) | paired ratio (median, min-max) |")
    print("|---|---|---|")
    targets = []
    for name, r in rates.items():
        ratios = [a / b for a, b in zip(r, rates[ref])]
        spread = f"{min(ratios):.2f}-{max(ratios):.2f}"
        print(f"| {name} | {statistics.median(r):.0f} | {statistics.median(ratios):.2f}x ({spread}) |")
        if name == "ours: FusedAdam":
            # Kept only while it beats the public optimiser by more than the rounds' noise.
            label = f"FusedAdam vs torch.optim.Adam(fused=True), {args.env} TD3 networks"
            targets.append(
                records.target(label, measured=statistics.median(ratios), per_round=ratios, goal=1.1, op=">=")
            )
    records.write_record(
        "bench_td3_optimiser",
        args=vars(args),
        threads={"torch": args.threads},
        rounds=rates,
        targets=targets,
        unit="optimiser steps (actor and critic) per second, per round and implementation",
        out=args.record_dir,
    )
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--chunk", type=int, default=200, help="env-steps per timed chunk")
    parser.add_argument("--repeats", type=int, default=8, help="timed chunks per configuration, interleaved")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--methods", nargs="+", default=["TD3", *TC_METHODS])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: the CPU is shared)")
    parser.add_argument("--capacity", type=int, default=1_000_000, help="buffer size for the memory table")
    parser.add_argument("--no-memory", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--record-dir", default=None, help="where the JSON record goes (default benchmarks/results)")
    parser.add_argument("--optimiser", action="store_true", help="time only the Adam implementations")
    parser.add_argument("--opt-steps", type=int, default=300, help="optimiser steps per round (--optimiser)")
    parser.add_argument("--thread-counts", type=int, nargs="+", help="compare these torch thread counts (TD3)")
    parser.add_argument("--load", type=int, default=0, help="busy processes beside --thread-counts (default 0)")
    parser.add_argument("--devices", nargs="+", help="time --methods on each device, e.g. cpu cuda (first: baseline)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.optimiser:
        return run_optimiser(args)
    if args.thread_counts:
        return run_thread_counts(args)
    if args.devices:
        return run_devices(args)
    print(
        f"torch {torch.__version__}, {args.threads} thread(s), {args.env}, {args.learning_starts} random steps, "
        f"then {args.repeats} interleaved chunks of {args.chunk} env-steps per configuration (medians)"
    )
    steps = args.learning_starts + args.chunk * (args.repeats + 1)
    with TemporaryDirectory() as tmp:
        runs = {"reference": EagerTD3(args.env, args.learning_starts, steps, args.seed)}
        runs.update({m: Ours(args.env, m, args.learning_starts, steps, args.seed, tmp) for m in args.methods})
        for run in runs.values():  # the random phase, then one untimed chunk (warm-up)
            run.run(args.learning_starts + args.chunk)
        rates: dict[str, list[float]] = {name: [] for name in runs}
        for rep in range(args.repeats):
            for name, run in runs.items():
                start = time.perf_counter()
                run.run(args.chunk)
                rates[name].append(args.chunk / (time.perf_counter() - start))
            print(f"  round {rep}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in rates.items()), flush=True)
    # Paired ratios: each round's rate over the reference's rate in the same round (the load moves between rounds).
    ref = statistics.median(rates["reference"])
    print("\n| method | env-steps/s (median) | vs reference (medians) | vs reference (median paired) | target |")
    print("|---|---|---|---|---|")
    print(f"| eager reference (CleanRL shape) | {ref:.0f} | 1.00x | 1.00x | |")
    ok = True
    targets = []
    for name in args.methods:
        sps = statistics.median(rates[name])
        per_round = [r / q for r, q in zip(rates[name], rates["reference"])]
        paired = statistics.median(per_round)
        goal = 1.25 if name == "TD3" else 0.6
        ok &= paired >= goal
        print(f"| ours: {name} | {sps:.0f} | {sps / ref:.2f}x | {paired:.2f}x | >= {goal}x |")
        label = f"{name} training speed vs the eager reference, {args.env}"
        targets.append(records.target(label, measured=paired, per_round=per_round, goal=goal, op=">="))
    memory = []
    if not args.no_memory:
        print(f"\n| buffer ({args.capacity:,} transitions) | variant | row floats | storage MiB | RSS growth MiB |")
        print("|---|---|---|---|---|")
        for env_id in ("Hopper-v5", "HumanoidStandup-v5"):
            for variant in ("vanilla", "stacked"):
                nbytes, rss = buffer_memory(env_id, variant, args.capacity)
                floats = nbytes * 2**20 / 4 / args.capacity
                memory.append({"env": env_id, "variant": variant, "storage_mib": nbytes, "rss_growth_mib": rss})
                print(f"| {env_id} | {variant} | {floats:.0f} | {nbytes:.0f} | {rss:.0f} |")
    records.write_record(
        "bench_td3",
        args=vars(args),
        threads={"torch": args.threads},
        rounds=rates,
        targets=targets,
        unit="env-steps per second (after learning starts), per round and configuration",
        out=args.record_dir,
        extra={"buffer_memory": memory},
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
