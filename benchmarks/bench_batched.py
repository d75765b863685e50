"""Benchmark of tcmdp.theory.batched: one batched safeguarded solve over many models against the loop over
``tcmdp.theory.solve``, both on one thread (the process is pinned to one core) and to the same tolerance.

Models: ``random_factor_batch(default_rng(0), MODELS, STATES, ACTIONS, d=1, n_psi=PSI, gamma=0.9)``, the TC
formulation at L = 0.25 (L-inf, normalised units: two grid steps of the 9-point grid). Each round times, back to
back in alternating order, :func:`tcmdp.theory.batched.solve_batch` on the whole batch (compiled) and the loop of
``solve(TC(batch.model(b), ball), tol)`` over every model (the models built beforehand, outside the timing); the
target is loop / batched >= 20x in wall-clock time (the CPU times of both, which other processes on a shared
machine disturb less, are recorded beside it). The first batched call traces and compiles; its compile time
(jax's own tracing, lowering and compilation durations, from ``jax.monitoring``) is reported apart, without a
target. Both answers are within ``tol`` of ``v*``, so they must agree to ``2 tol`` (checked every round).

A JSON record goes to ``benchmarks/results/bench_batched.json`` (``$TCMDP_BENCH_RECORDS`` when set); the exit
status is 0 when the target is met, 1 when not.
``--loop-models N`` times the loop on the first N models only (the batch is too large to loop over, as in
``benchmarks/device_check.sh`` at 100,000 models) and compares per model: (loop seconds / N) / (batched seconds /
models); the values are compared on those N. The record says which jax backend ran (``cpu``, ``gpu``).
Run: ``python benchmarks/bench_batched.py`` (10,000 models of 20 states, 3 actions and 9 psi points, tol 1e-8:
minutes); ``python benchmarks/bench_batched.py --models 8 --states 4 --rounds 1`` for a quick smoke run.
"""

from __future__ import annotations

import os

# One thread everywhere, set before numpy and jax load their thread pools.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"
os.environ["XLA_FLAGS"] = " ".join([os.environ.get("XLA_FLAGS", ""), "--xla_cpu_multi_thread_eigen=false"]).strip()

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
import records  # noqa: E402

from tcmdp import Ball  # noqa: E402
from tcmdp.theory import TC, solve  # noqa: E402
from tcmdp.theory.batched import random_factor_batch, solve_batch  # noqa: E402

TARGET = 20.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", type=int, default=10_000, help="models in the batch (default 10000)")
    parser.add_argument("--states", type=int, default=20, help="states per model (default 20)")
    parser.add_argument("--actions", type=int, default=3, help="actions per model (default 3)")
    parser.add_argument("--psi", type=int, default=9, help="psi grid points (default 9)")
    parser.add_argument("--tol", type=float, default=1e-8, help="guaranteed sup-norm error (default 1e-8)")
    parser.add_argument("--rounds", type=int, default=2, help="(batched, loop) rounds (default 2)")
    parser.add_argument("--chunk", type=int, default=1, help="solve_batch's chunk (default 1)")
    parser.add_argument("--loop-models", type=int, default=0, help="loop over the first N models only (0: all)")
    args = parser.parse_args()
    if not 0 <= args.loop_models <= args.models:
        parser.error(f"--loop-models must be in [0, --models={args.models}], got {args.loop_models}")
    looped = args.loop_models or args.models
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    batch = random_factor_batch(np.random.default_rng(0), args.models, args.states, args.actions, 1, args.psi, 0.9)
    ball = Ball(0.25)
    models = [batch.model(b) for b in range(looped)]

    def batched():
        return solve_batch(batch, "tc", tol=args.tol, ball=ball, chunk=args.chunk).v

    def loop():
        return np.stack([solve(TC(m, ball), tol=args.tol).v for m in models])

    compiling: list[float] = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, seconds, **_: compiling.append(seconds) if event.startswith("/jax/core/compile/") else None
    )
    t = time.perf_counter()
    batched()
    first = time.perf_counter() - t
    compile_s = float(sum(compiling))
    raw: dict[str, list[float]] = {
        k: [] for k in ("batched_s", "loop_s", "ratio", "batched_cpu_s", "loop_cpu_s", "gap")
    }
    for r in range(args.rounds):
        runs, seconds, cpu = {}, {}, {}
        for name in ("batched", "loop") if r % 2 == 0 else ("loop", "batched"):
            t, c = time.perf_counter(), time.process_time()
            runs[name] = {"batched": batched, "loop": loop}[name]()
            seconds[name], cpu[name] = time.perf_counter() - t, time.process_time() - c
        for name in ("batched", "loop"):
            raw[f"{name}_s"].append(seconds[name])
            raw[f"{name}_cpu_s"].append(cpu[name])
        raw["ratio"].append(seconds["loop"] / looped / (seconds["batched"] / args.models))
        raw["gap"].append(float(np.abs(runs["batched"][:looped] - runs["loop"]).max()))
        print(
            f"round {r}: batched {seconds['batched']:.2f} s, loop {seconds['loop']:.2f} s, "
            f"loop / batched {raw['ratio'][-1]:.1f}x (CPU time {cpu['loop'] / cpu['batched']:.1f}x), "
            f"max |gap| {raw['gap'][-1]:.1e}",
            flush=True,
        )
    per_model = args.models / looped  # the loop's seconds scaled to the whole batch
    ratio = float(per_model * np.median(raw["loop_s"]) / np.median(raw["batched_s"]))
    cpu_ratio = float(per_model * np.median(raw["loop_cpu_s"]) / np.median(raw["batched_cpu_s"]))
    agree = max(raw["gap"]) <= 2 * args.tol
    label = f"{args.models} models, S={args.states} A={args.actions} G={args.psi}"
    if looped < args.models:
        label += f" (loop on {looped}, per model)"
    if jax.default_backend() != "cpu":
        label += f", jax on {jax.default_backend()}"
    print(
        f"{label}, TC L=0.25, tol {args.tol:g}, one core: batched {np.median(raw['batched_s']):.2f} s "
        f"(first call {first:.2f} s: compile {compile_s:.2f} s), "
        f"loop over solve on {looped} models {np.median(raw['loop_s']):.2f} s "
        f"-> {ratio:.1f}x (target >= {TARGET:g}x; CPU time {cpu_ratio:.1f}x); values agree to 2 tol: {agree}"
    )
    targets = [
        records.target(
            f"loop over solve / batched jax, {label}", measured=ratio, per_round=raw["ratio"], goal=TARGET, op=">="
        ),
        records.target(
            f"batched jax compile seconds, {label}", measured=compile_s, per_round=[compile_s], fmt="number"
        ),
    ]
    records.write_record(
        "bench_batched",
        args=vars(args),
        threads={"jax": 1, "numpy": 1, "cores": 1},
        rounds=raw,
        targets=targets,
        unit="seconds",
        extra={
            "first_call_s": first,
            "cpu_ratio": cpu_ratio,
            "values_agree": agree,
            "jax": jax.__version__,
            "jax_backend": jax.default_backend(),
            "jax_devices": [str(d) for d in jax.devices()],
            "core": core,
        },
    )
    return 0 if ratio >= TARGET and agree else 1


if __name__ == "__main__":
    sys.exit(main())
