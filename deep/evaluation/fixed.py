"""Fixed-adversary protocol: the five moving schedules (docs/design.md#schedules) move psi during the episode.

For each schedule (random, cosine, linear, exponential, logarithmic) with ``L = radius`` (0.1 in the paper),
psi_0 ~ U(Psi), ``horizon``-step episodes (1000), ``episodes`` episodes (10) with the deterministic policy.
The episodes of one schedule run side by side in a vector env; episode ``e`` is seeded ``seed + e``, and the
env seeds its schedule from that seed, so the psi paths are those of ``tcmdp``'s own schedules.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from tcmdp import Ball
from tcmdp.ball import DEFAULT_RADIUS, DEFAULT_UNITS
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.protocol import Partial, positive, run_protocol
from tcmdp.schedules import FIXED_ADVERSARIES


def run_schedule(
    env_name: str,
    variant: str,
    policy: Callable[[np.ndarray], np.ndarray],
    schedule: str,
    radius: float,
    horizon: int,
    episodes: int,
    seed: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Returns of ``episodes`` episodes against ``schedule``, and the psi path of each, ``(episodes, horizon + 1, d)``
    (a terminated episode's path holds its last psi to the end)."""
    make = functools.partial(
        make_env,
        env_name,
        nature="schedule",
        schedule=schedule,
        ball=Ball(radius),
        variant=variant,
        max_episode_steps=horizon,
    )
    vec = gym.vector.SyncVectorEnv([make] * episodes)
    obs, info = vec.reset(seed=[seed + e for e in range(episodes)])
    paths = [info["psi"].copy()]
    total = np.zeros(episodes)
    running = np.ones(episodes, dtype=bool)
    while running.any():
        obs, reward, terminated, truncated, info = vec.step(policy(obs))
        total += np.where(running, reward, 0.0)
        paths.append(np.where(running[:, None], info["psi"], paths[-1]))
        running &= ~(terminated | truncated)
    vec.close()
    return total, np.stack(paths, axis=1)


def evaluate_fixed(
    env_name: str,
    variant: str,
    policy: Callable[[np.ndarray], np.ndarray],
    out: Path,
    schedules: Sequence[str] = FIXED_ADVERSARIES,
    radius: float = DEFAULT_RADIUS,
    units: str = DEFAULT_UNITS,
    horizon: int = 1000,
    episodes: int = 10,
    seed: int = 0,
    progress: bool = True,
    agent: str = "",
) -> dict:
    """Run (or resume, schedule by schedule) the fixed-adversary protocol and write ``out``; returns the result.
    ``agent`` identifies the evaluated agent: results of another agent are never reused. ``radius`` is in
    ``units``, which must be ``"normalized"``: the schedules are defined in normalised units."""
    positive(horizon=horizon, episodes=episodes)
    if units != "normalized":
        raise ValueError(f"units must be 'normalized' (the schedules' units), got {units!r}")
    for name in schedules:
        if name not in FIXED_ADVERSARIES:
            raise ValueError(f"schedule must be one of {list(FIXED_ADVERSARIES)}, got {name!r}")
    settings = {
        "schedules": list(schedules),
        "radius": radius,
        "units": units,
        "horizon": horizon,
        "episodes": episodes,
        "seed": seed,
        "agent": agent,
    }

    def compute(partial: Partial) -> dict:
        for name in tqdm(schedules, desc="fixed adversaries", unit="schedule", disable=not progress):
            if name not in partial.done:
                returns, paths = run_schedule(env_name, variant, policy, name, radius, horizon, episodes, seed)
                partial.save(
                    name,
                    {
                        "returns": returns.tolist(),
                        "mean": float(returns.mean()),
                        "std": float(returns.std()),
                        "psi_path_episode0": paths[0].tolist(),
                    },
                )
        return {"schedules": {n: partial.done[n] for n in schedules}}

    return run_protocol("fixed", out, settings, compute)
