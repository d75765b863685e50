"""Static-grid evaluation throughput (episodes/s): vectorised envs + batched inference vs one episode at a time.

Target: at least 4x on Hopper-v5. The same grid episodes (``--grid-size``^d points of
Hopper's Psi, one episode each, seeded ``seed + j`` as :func:`tcmdp.deep.envs.vector.evaluate_psis` seeds them,
capped at ``--max-steps``) run three ways, interleaved over ``--repeats`` rounds, medians reported:

- ``one``: the naive loop a researcher writes (and the paper's code does): one ``make_env`` env, for each
  point ``reset(seed, options={"psi": psi})`` then ``Agent.policy(obs)`` (numpy -> torch ``(1, obs_dim)`` ->
  numpy) each step until the episode ends;
- ``gym-sync``: the vectorised path as it was, gymnasium's ``SyncVectorEnv.step`` (every sub-env stepped, with
  autoreset, until the batch's last episode ends; the last batch padded), one batched forward per step;
- ``vec-1t`` / ``vec``: ``evaluate_psis`` on a ``make_vector_env`` sync vector env (``--n-envs`` sub-envs,
  only running episodes stepped) by one thread / ``--threads`` threads, with
  :func:`tcmdp.deep.evaluation.policy.rowwise_policy`, the batched forward whose rows equal ``Agent.policy`` bit
  for bit: the returns of ``gym-sync``, ``vec-1t`` and ``vec`` must equal ``one``'s exactly (checked);
- ``vec-plain``: the same with ``tcmdp.deep.evaluation.policy.batched_policy`` (a plain batched forward): the
  matmul's other summation order moves actions by ~1e-7, which changes returns (reported, not required).

The actor is a randomly initialised TD3 actor (seeded), or the agent of ``--run`` (a ``tcmdp train`` run
directory on Hopper-v5). torch runs on ``--torch-threads`` threads in every configuration (default 1: the
fastest for the single-observation forwards on this 2-core machine; torch's default of one thread per core
makes them an order of magnitude slower under load, which would flatter the ratio).

    python benchmarks/bench_evaluation.py --grid-size 4 --max-steps 1000 --repeats 5   # benchmarks/results/*.json
    python benchmarks/bench_evaluation.py --grid-size 2 --max-steps 20 --repeats 1 --record-dir /tmp  # smoke run
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import records
import torch
from tqdm import tqdm

from tcmdp import Ball, param_space
from tcmdp.deep.agents import METHODS, EnvInfo, make_agent
from tcmdp.deep.agents.td3 import TD3Config
from tcmdp.deep.envs import make_env, make_vector_env
from tcmdp.deep.envs.vector import default_threads, evaluate_psis
from tcmdp.deep.evaluation.policy import batched_policy, rowwise_policy
from tcmdp.deep.train import load_agent

ENV, TARGET = "Hopper-v5", 4.0


class GymStepped(gym.vector.VectorWrapper):
    """A sync vector env that is not a ``SyncVectorEnv``, so ``evaluate_psis`` steps it through gymnasium."""

    def set_attr(self, name: str, values: object) -> None:
        self.env.set_attr(name, values)


def one_at_a_time(agent, grid: np.ndarray, seed: int, max_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Returns and lengths of one episode per point, one env, one observation per forward."""
    env = make_env(ENV, max_episode_steps=max_steps)
    returns, lengths = np.zeros(len(grid)), np.zeros(len(grid), dtype=int)
    for j, psi in enumerate(grid):
        obs, _ = env.reset(seed=seed + j, options={"psi": psi})
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.policy(obs))
            returns[j] += reward
            lengths[j] += 1
            done = terminated or truncated
    env.close()
    return returns, lengths


def physics_seconds(run) -> float:
    """Wall seconds spent inside ``mujoco.mj_step`` (the GIL-free physics) while ``run()`` runs."""
    real, spent = mujoco.mj_step, [0.0]

    def timed(*args, **kwargs):
        start = time.perf_counter()
        real(*args, **kwargs)
        spent[0] += time.perf_counter() - start

    mujoco.mj_step = timed  # gymnasium's MujocoEnv calls it through the module
    try:
        run()
    finally:
        mujoco.mj_step = real
    return spent[0]


def build_agent(run: str | None, seed: int):
    if run is not None:
        agent, env = load_agent(run)
        env.close()
        if agent.method.variant != "vanilla":
            raise ValueError(f"--run must hold a vanilla-observation agent, got variant {agent.method.variant!r}")
        return agent
    torch.manual_seed(seed)
    env = make_env(ENV)
    agent = make_agent(
        METHODS["TD3"], EnvInfo.from_env(env, Ball(0.1)), TD3Config(), torch.device("cpu"), np.random.default_rng(seed)
    )
    env.close()
    return agent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--grid-size", type=int, default=4, help="points per psi dimension (Hopper: d = 3)")
    parser.add_argument("--max-steps", type=int, default=1000, help="episode cap (TimeLimit)")
    parser.add_argument("--n-envs", type=int, default=64, help="sub-envs of the vector env")
    parser.add_argument("--threads", type=int, default=default_threads(), help="stepping threads (default 1)")
    parser.add_argument("--torch-threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--run", default=None, help="a tcmdp train run directory on Hopper-v5 (default: random actor)")
    parser.add_argument("--record-dir", default=None, help="where the JSON record goes (default benchmarks/results)")
    args = parser.parse_args()
    warnings.filterwarnings("ignore", category=UserWarning)
    torch.set_num_threads(args.torch_threads)

    grid = param_space(ENV).grid(args.grid_size)
    agent = build_agent(args.run, args.seed)
    actor = agent.core.actor
    vec = make_vector_env(ENV, min(args.n_envs, len(grid)), max_episode_steps=args.max_steps)
    gym_vec = GymStepped(vec)

    def vectorised(policy, threads: int, env: gym.vector.VectorEnv = vec):
        return lambda: evaluate_psis(env, policy(actor), grid, seed=args.seed, threads=threads)[:, 0]

    configs = {
        "one": lambda: one_at_a_time(agent, grid, args.seed, args.max_steps)[0],
        "gym-sync": vectorised(rowwise_policy, 1, gym_vec),
        "vec-1t": vectorised(rowwise_policy, 1),
        "vec": vectorised(rowwise_policy, args.threads),
        "vec-plain": vectorised(batched_policy, args.threads),
    }
    reference, lengths = one_at_a_time(agent, grid, args.seed, args.max_steps)  # also warms every code path up
    physics = physics_seconds(lambda: one_at_a_time(agent, grid, args.seed, args.max_steps))
    times: dict[str, list[float]] = {name: [] for name in configs}
    cpu: dict[str, list[float]] = {name: [] for name in configs}
    results: dict[str, np.ndarray] = {}
    with tqdm(total=args.repeats * len(configs), desc="rounds", unit="run") as bar:
        for _ in range(args.repeats):
            for name, run in configs.items():
                start, start_cpu = time.perf_counter(), time.process_time()
                results[name] = run()
                times[name].append(time.perf_counter() - start)
                cpu[name].append(time.process_time() - start_cpu)
                bar.update()
    vec.close()

    rate = {name: len(grid) / statistics.median(t) for name, t in times.items()}
    steps = int(lengths.sum())
    us = 1e6 / steps
    print(
        f"\n{ENV}: {len(grid)} grid points x 1 episode, cap {args.max_steps} steps, mean episode length "
        f"{lengths.mean():.1f} (min {lengths.min()}, max {lengths.max()}); n_envs {vec.num_envs}, "
        f"{args.threads} stepping threads, torch {args.torch_threads} thread(s), {args.repeats} rounds"
    )
    print(f"{'config':<10} {'episodes/s':>11} {'steps/s':>9} {'speed-up':>9} {'CPU us/step':>12}")
    for name in configs:
        r = rate[name]
        cpu_us = statistics.median(cpu[name]) * us
        print(f"{name:<10} {r:11.2f} {r * steps / len(grid):9.0f} {r / rate['one']:8.2f}x {cpu_us:12.1f}")
    print(
        f"inside mj_step (one pass of 'one', wall): {physics * us:.1f} us/step; 'one' takes "
        f"{us / rate['one'] * len(grid):.1f} us/step"
    )
    exact = [name for name in configs if name != "vec-plain"]
    identical = all(np.array_equal(results[name], reference) for name in exact)
    diff = np.abs(results["vec-plain"] - reference)
    print(f"{', '.join(exact)} returns identical to one-at-a-time: {identical}")
    print(f"vec-plain max |return diff| {diff.max():.3g} ({int((diff > 0).sum())} of {len(grid)} episodes differ)")
    ratio = rate["vec"] / rate["one"]
    records.write_record(
        "bench_evaluation",
        args=vars(args),
        threads={"stepping": args.threads, "torch": args.torch_threads},
        rounds={"wall_seconds": times, "cpu_seconds": cpu},
        targets=[
            records.target(
                f"static-grid evaluation speed-up (vec vs one), {ENV}",
                measured=ratio,
                per_round=[one / vec for one, vec in zip(times["one"], times["vec"])],
                goal=TARGET,
                op=">=",
            )
        ],
        unit="seconds per pass over the grid, per round and configuration",
        out=args.record_dir,
        extra={
            "grid_points": len(grid),
            "episode_lengths": lengths.tolist(),
            "returns_identical": identical,
            "vec_plain_max_return_diff": float(diff.max()),
            "physics_us_per_step": physics * us,
        },
    )
    print(f"speed-up {ratio:.2f}x (target {TARGET:.0f}x): {'met' if ratio >= TARGET else 'NOT met'}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
