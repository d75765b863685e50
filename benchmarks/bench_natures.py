"""What the simulating natures cost: seconds per simulator step and per policy call, per env, and per episode.

    python benchmarks/bench_natures.py --envs Hopper-v5 Walker2d-v5 Pendulum-v1 --rates

For each env, at the paper's radius (0.001 raw), in one process on one torch thread:

- ``sim_step_s``: seconds per simulator step of a future (:class:`tcmdp.deep.evaluation.lookahead.Rollouts`,
  scratch envs on MuJoCo, the vectorised backend on Pendulum-v1), timed with a policy that costs nothing;
- ``policy_call_s`` and ``policy_row_s``: a batched call of the protocols' policy
  (:func:`tcmdp.deep.evaluation.policy.rowwise_policy`) on the paper's 256-256 actor, ``a + b rows`` fitted from
  calls of 1 and of C rows (C the horizon nature's candidates);
- the model checked: one episode of each simulating nature (``horizon``, ``search``) against an untrained actor,
  its measured seconds beside ``sim_steps * sim_step_s + calls * policy_call_s + rows * policy_row_s`` from its own
  counters;
- per full-length episode (1000 steps on MuJoCo, 200 on Pendulum-v1), the natures' simulator steps and seconds
  from the model (:func:`tcmdp.deep.sweep.estimate.simulated`): an upper bound, as futures that fall stop early.

Rounds are paired: each round times the simulator and the policy in turn. ``--rates`` also writes the rates
into ``tcmdp/deep/sweep/lookahead_rates.json``, which ``tcmdp sweep SPEC --estimate`` reads. The record is
``benchmarks/results/bench_natures.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import records
import torch

from tcmdp import Ball
from tcmdp.deep.agents.nets import Actor
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.horizon import HorizonConfig, HorizonNature
from tcmdp.deep.evaluation.lookahead import Rollouts, fixed_candidates, held
from tcmdp.deep.evaluation.natures import nature_episodes
from tcmdp.deep.evaluation.policy import rowwise_policy
from tcmdp.deep.evaluation.search import SearchConfig, SearchNature
from tcmdp.deep.sweep.estimate import LOOKAHEAD_FILE, simulated
from tcmdp.io import atomic_write_json, atomic_write_text

SHIPPED = records.ROOT / "deep" / "sweep" / LOOKAHEAD_FILE
DOC = records.ROOT / "docs" / "natures_cost.md"
EPISODES = 10  # the TC protocol's episodes per run (the paper's), checked against a run's training below
TRAIN_STEPS = 200_000  # a run's training budget on MuJoCo here (the hopper study's)
PAPER_BALL = Ball(0.001, units="raw")


def actor_for(env) -> Actor:
    """The paper's 256-256 actor for ``env``'s observation and action, seeded."""
    torch.manual_seed(0)
    space = env.get_wrapper_attr("agent_action_space")
    low, high = torch.as_tensor(space.low), torch.as_tensor(space.high)
    return Actor(env.observation_space.shape[0], space.shape[0], low, high)


def time_sim(env, n: int, steps: int) -> float:
    """Seconds per simulator step of ``n`` held futures from ``env``'s reset state, policy free."""
    act = env.get_wrapper_attr("agent_action_space")
    zero = np.zeros((1, *act.shape), dtype=np.float32)
    rollouts = Rollouts(lambda obs: np.repeat(zero, len(obs), axis=0))
    moves = fixed_candidates(env.get_wrapper_attr("param_space").d)[:n].astype(np.float32)
    total = spent = 0
    while spent < steps:
        obs, _ = env.reset(seed=spent)
        start = time.perf_counter()
        rollouts.simulate(env, zero[0], held(moves), len(moves))
        total += time.perf_counter() - start
        spent = rollouts.sim_steps
    return total / spent


def time_policy(policy, obs_dim: int, rows: int, calls: int) -> float:
    obs = np.random.default_rng(0).standard_normal((rows, obs_dim)).astype(np.float32)
    policy(obs)
    start = time.perf_counter()
    for _ in range(calls):
        policy(obs)
    return (time.perf_counter() - start) / calls


def model_seconds(counts: tuple[float, float, float], rates: dict) -> float:
    steps, calls, rows = counts
    return steps * rates["sim_step_s"] + calls * rates["policy_call_s"] + rows * rates["policy_row_s"]


def measure(name: str, rounds: int, sim_steps: int, calls: int) -> tuple[dict, dict]:
    env = make_env(name, nature="tc", ball=PAPER_BALL)
    d = env.get_wrapper_attr("param_space").d
    c = len(fixed_candidates(d)) + HorizonConfig.samples + 1
    policy = rowwise_policy(actor_for(env))
    obs_dim = env.observation_space.shape[0]
    raw = {"sim_step_s": [], "call_1_s": [], f"call_{c}_s": []}
    for _ in range(rounds):
        raw["sim_step_s"].append(time_sim(env, c, sim_steps))
        raw["call_1_s"].append(time_policy(policy, obs_dim, 1, calls))
        raw[f"call_{c}_s"].append(time_policy(policy, obs_dim, c, calls))
    one, many = float(np.median(raw["call_1_s"])), float(np.median(raw[f"call_{c}_s"]))
    row = max((many - one) / (c - 1), 1e-9)
    rates = {
        "sim_step_s": float(np.median(raw["sim_step_s"])),
        "policy_call_s": max(one - row, 1e-9),
        "policy_row_s": row,
    }
    # The model against one played episode of each nature (an untrained actor: short episodes on MuJoCo).
    check = {}
    for nature in (HorizonNature(policy), SearchNature(policy, SearchConfig())):
        start = time.perf_counter()
        nature_episodes(env, policy, nature, first_seed=0, n=1)
        seconds = time.perf_counter() - start
        r = nature.rollouts
        check[nature.name] = {
            "seconds": seconds,
            "model_seconds": model_seconds((r.sim_steps, r.calls, r.rows), rates),
            "sim_steps": r.sim_steps,
            "steps_played": nature._steps,
        }
    horizon = env.spec.max_episode_steps
    ev = {
        "horizon": horizon,
        "horizon_replan_every": HorizonConfig.replan_every,
        "horizon_samples": HorizonConfig.samples,
        "search_rollouts": SearchConfig.rollouts,
    }
    full = {}
    for nature in ("horizon", "search"):
        counts = simulated(nature, ev, d)
        full[nature] = {"sim_steps": counts[0], "seconds": model_seconds(counts, rates)}
    env.close()
    return {"raw": raw, "check": check}, {"rates": rates, "full_episode": full, "episode_steps": horizon}


def sizing(extra: dict) -> list[str]:
    """The cost page's sizing: the simulating natures' cost per run at :data:`EPISODES` episodes against a run's
    training at :data:`TRAIN_STEPS` steps (the shipped training rates), per MuJoCo env measured."""
    from tcmdp.deep.sweep.estimate import load_rates

    train = load_rates()["extra"]["rates"]
    lines = [
        "| env | horizon + search, per run | training TD3, per run | training TC-M2TD3, per run | fits |",
        "|---|---|---|---|---|",
    ]
    for env, e in extra.items():
        if e["episode_steps"] != 1000:
            continue
        r = train.get(env) or train[next(iter(train))]
        td3, tc = (
            25_000 / r["warmup_sps"] + (TRAIN_STEPS - 25_000) / r["learning_sps"][m] for m in ("TD3", "TC-M2TD3")
        )
        evaluation = EPISODES * sum(v["seconds"] for v in e["full_episode"].values())
        lines.append(
            f"| {env} | {evaluation:,.0f} s | {td3:,.0f} s | {tc:,.0f} s | {'yes' if evaluation <= td3 else 'no'} |"
        )
    return lines


def markdown(extra: dict, rounds: dict, argv: list[str]) -> str:
    lines = [
        "# What the simulating natures cost",
        "",
        "Per env, at the paper's radius (0.001 raw), on one torch thread: seconds per simulator step of a future, per "
        "batched call of the protocols' row-wise policy (the paper's 256-256 actor) and per row of it; then, from "
        "those rates, the simulator steps and seconds of one full-length episode of each simulating nature at its "
        "defaults (an upper bound: futures that fall stop early).",
        "",
        "| env | us / simulator step | us / policy call | us / policy row | horizon, an episode | search, an episode |",
        "|---|---|---|---|---|---|",
    ]
    for env, e in extra.items():
        r, full = e["rates"], e["full_episode"]
        cells = [f"{full[k]['sim_steps']:,.0f} steps, {full[k]['seconds']:.1f} s" for k in ("horizon", "search")]
        lines.append(
            f"| {env} ({e['episode_steps']} steps) | {r['sim_step_s'] * 1e6:.0f} | {r['policy_call_s'] * 1e6:.0f} | "
            f"{r['policy_row_s'] * 1e6:.1f} | " + " | ".join(cells) + " |"
        )
    lines += [
        "",
        "The model against one played episode of each nature (an untrained actor, so MuJoCo's episodes are short): "
        "measured seconds, and in brackets the rates' prediction from the nature's own counters (the rest is the "
        "played episode's own steps and the nature's bookkeeping).",
        "",
    ]
    for env, rnd in rounds.items():
        cells = [
            f"{k} {v['seconds']:.2f} s ({v['model_seconds']:.2f} s) over {v['steps_played']} steps"
            for k, v in rnd["check"].items()
        ]
        lines.append(f"- {env}: " + "; ".join(cells))
    lines += [
        "",
        "## The TC protocol's size on MuJoCo",
        "",
        f"At {EPISODES} episodes a run (the paper's) and the default re-planning (four re-plans an episode), the "
        f"simulating natures' cost of a run against its training for {TRAIN_STEPS:,} steps (25,000 of them random, "
        "at the shipped training rates of `tcmdp/deep/sweep/sweep_rates.json`); the learned adversary's training "
        "adds `adversary_steps` at its own rate, and `tcmdp sweep SPEC --estimate` adds it all up.",
        "",
        *sizing(extra),
        "",
        f"Generated by `python benchmarks/bench_natures.py {' '.join(argv)}`.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["Hopper-v5", "Walker2d-v5", "Pendulum-v1"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--sim-steps", type=int, default=3000, help="simulator steps timed per round")
    parser.add_argument("--calls", type=int, default=200, help="policy calls timed per round and size")
    parser.add_argument("--rates", action="store_true", help=f"also write {SHIPPED.relative_to(records.ROOT)}")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rounds, extra = {}, {}
    for name in args.envs:
        rounds[name], extra[name] = measure(name, args.rounds, args.sim_steps, args.calls)
        r, full = extra[name]["rates"], extra[name]["full_episode"]
        print(
            f"{name}: {r['sim_step_s'] * 1e6:.1f} us/sim step, policy {r['policy_call_s'] * 1e6:.0f} us/call + "
            f"{r['policy_row_s'] * 1e6:.1f} us/row; per {extra[name]['episode_steps']}-step episode: "
            + ", ".join(f"{k} {v['sim_steps']:,.0f} sim steps {v['seconds']:.1f} s" for k, v in full.items())
        )
        for k, v in rounds[name]["check"].items():
            print(
                f"  {k}: one episode of {v['steps_played']} steps, {v['seconds']:.2f} s "
                f"(model {v['model_seconds']:.2f} s)"
            )
    path = records.write_record(
        "bench_natures",
        args=vars(args),
        threads={"torch": 1},
        rounds=rounds,
        targets=[],
        unit="seconds of wall time",
        extra={"rates": {k: v["rates"] for k, v in extra.items()}, "per_env": extra},
    )
    if args.rates:
        atomic_write_json(SHIPPED, json.loads(Path(path).read_text()))
        atomic_write_text(DOC, markdown(extra, rounds, list(argv) if argv is not None else sys.argv[1:]))
        print(f"rates: {SHIPPED}; page: {DOC}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
