"""Env steps/s with psi rewritten every step vs the same env without the wrapper.

For each env, four configurations step the same pre-drawn action sequence (reset on termination or
truncation), interleaved over ``--repeats`` rounds so that load from other processes hits all of them alike;
the script reports medians:

- ``raw``: ``gym.make(name)`` with the nominal psi written into its model once, no wrapper;
- ``psi``: ``make_env(name, psi0="nominal")`` (vanilla observations) with ``set_psi(nominal)`` called before
  every step: every step pays the whole rewrite (validation, model fields, subtree masses, info, the
  wrappers' layers) while the physics stays exactly that of ``raw``. This is the measure the target is set on;
- ``moving``: the same, but psi alternates between the nominal and a point 1e-6 of the box's width away.
  The extra time over ``psi`` is physics, not wrapper: MuJoCo's solver warm-starts from the previous step's
  solution, which fits a changed model less well, so it iterates more;
- ``tc``: ``make_env(name, nature="tc", ball=Ball(0))`` with nature actions of +-1 in turn: the whole game
  step, including ``tcmdp.Ball.action_to_b`` and ``Ball.step``, at constant physics.

Overhead = median step time / median raw step time - 1. The target: ``psi`` overhead < 10% on Hopper-v5.

    python benchmarks/bench_envs.py --steps 1000 --repeats 15     # writes benchmarks/results/bench_envs.json
    python benchmarks/bench_envs.py --steps 20 --repeats 2 --envs Hopper-v5 --record-dir /tmp   # smoke run
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

import gymnasium as gym
import numpy as np
import records
from tqdm import tqdm

from tcmdp import PARAM_SPACES, Ball
from tcmdp.deep.envs import ENV_NAMES, make_env
from tcmdp.deep.envs.physics import make_writer

TARGET_ENV, TARGET_OVERHEAD = "Hopper-v5", 0.10


def _timed(env: gym.Env, step, steps: int) -> float:
    """CPU seconds of this process per step of ``step(i)`` over ``steps`` steps from ``reset(seed=0)``.

    CPU time rather than wall time: the machine is shared, and time spent descheduled is nobody's overhead."""
    env.reset(seed=0)
    start = time.process_time()
    for i in range(steps):
        _, _, terminated, truncated, _ = step(i)
        if terminated or truncated:
            env.reset()
    return (time.process_time() - start) / steps


def bench_env(name: str, steps: int, repeats: int, bar: tqdm) -> dict[str, list[float]]:
    """Every round's CPU seconds per step of the raw, psi, moving and tc configurations of one env."""
    space = PARAM_SPACES[name]
    raw = gym.make(name)
    make_writer(name, raw).write(space.nominal)
    psi_env = make_env(name, psi0="nominal")
    set_psi = psi_env.get_wrapper_attr("set_psi")
    tc_env = make_env(name, nature="tc", psi0="nominal", ball=Ball(0.0))
    near = space.nominal + 1e-6 * space.width * np.where(space.nominal < space.high, 1.0, -1.0)
    same = [space.nominal, space.nominal]
    moving = [space.nominal, near]
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, *raw.action_space.shape)).astype(np.float32)
    signs = [np.ones(space.d, np.float32), -np.ones(space.d, np.float32)]

    def rewriting(psis: list[np.ndarray]):
        def step(i: int):
            set_psi(psis[i % 2])
            return psi_env.step(actions[i])

        return step

    configs = {
        "raw": (raw, lambda i: raw.step(actions[i])),
        "psi": (psi_env, rewriting(same)),
        "moving": (psi_env, rewriting(moving)),
        "tc": (tc_env, lambda i: tc_env.step((actions[i], signs[i % 2]))),
    }
    times: dict[str, list[float]] = {key: [] for key in configs}
    for _ in range(repeats):
        for key, (env, step) in configs.items():
            times[key].append(_timed(env, step, steps))
        bar.update()
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=15, help="interleaved rounds; medians are reported")
    parser.add_argument("--envs", nargs="+", default=list(ENV_NAMES), choices=ENV_NAMES)
    parser.add_argument("--record-dir", default=None, help="where the JSON record goes (default benchmarks/results)")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", category=UserWarning)
    rounds = {}
    with tqdm(total=len(args.envs) * args.repeats, desc="bench_envs", unit="round") as bar:
        for name in args.envs:
            rounds[name] = bench_env(name, args.steps, args.repeats, bar)
    results = {name: {key: statistics.median(v) for key, v in times.items()} for name, times in rounds.items()}
    keys = ("psi", "moving", "tc")
    print(f"{'env':<20}{'raw steps/s':>12}" + "".join(f"{k + ' steps/s':>16}{'overhead':>10}" for k in keys))
    for name, t in results.items():
        cells = "".join(f"{1 / t[k]:>16.0f}{t[k] / t['raw'] - 1:>10.1%}" for k in keys)
        print(f"{name:<20}{1 / t['raw']:>12.0f}{cells}")
    targets = []
    if TARGET_ENV in results:  # the headline numbers; every env's raw rounds are in the record
        raw = rounds[TARGET_ENV]["raw"]
        for key, label, goal, op in (
            ("psi", "psi-rewrite overhead", TARGET_OVERHEAD, "<"),
            ("tc", "full TC game step overhead", None, None),
        ):
            paired = [t / r - 1 for t, r in zip(rounds[TARGET_ENV][key], raw)]
            overhead = results[TARGET_ENV][key] / results[TARGET_ENV]["raw"] - 1
            title = f"{label}, {TARGET_ENV}"
            targets.append(records.target(title, measured=overhead, per_round=paired, goal=goal, op=op, fmt="percent"))
    records.write_record(
        "bench_envs",
        args=vars(args),
        threads={"simulator": 1},
        rounds=rounds,
        targets=targets,
        unit="CPU seconds per env step, per round and configuration",
        out=args.record_dir,
    )
    if TARGET_ENV in results:
        overhead = results[TARGET_ENV]["psi"] / results[TARGET_ENV]["raw"] - 1
        verdict = "met" if overhead < TARGET_OVERHEAD else "NOT met"
        print(f"target: psi overhead on {TARGET_ENV} < {TARGET_OVERHEAD:.0%}: {overhead:.1%} ({verdict})")
        return 0 if overhead < TARGET_OVERHEAD else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
