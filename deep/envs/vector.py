"""Vectorised evaluation: many envs, each pinned to its own psi, stepped together (gymnasium's vector API).

::

    from tcmdp.deep.envs.vector import make_vector_env, pin_psis, evaluate_psis
    vec = make_vector_env("Hopper-v5", n_envs=32, mode="sync", variant="vanilla")   # or mode="async"
    pin_psis(vec, psis[:32])            # sub-env i resets to psis[i] from now on, autoresets included
    obs, info = vec.reset(seed=0)       # info["psi"]: shape (32, d)
    returns = evaluate_psis(vec, policy, grid, episodes=5, seed=0)   # shape (len(grid), 5)

Each sub-env is ``make_env(name, **make_kwargs)`` (nature "none" unless told); pinning sets its
``ParametricEnv.fixed_psi`` through ``VectorEnv.set_attr`` (one value per sub-env), so every episode of that
sub-env starts at its psi until pinned again (and, under nature "none", keeps it). A schedule nature draws its
own psi_0 and refuses to be pinned. :func:`evaluate_psis` runs a grid of any size in batches of ``n_envs``
points: the static evaluation protocol (psi fixed per episode, deterministic policy;
docs/design.md#evaluation-protocols) is one call. On a sync vector env it steps the sub-envs itself
(:func:`run_episodes`): only the episodes still running, split over threads that overlap inside MuJoCo's
GIL-free ``mj_step``, each sub-env through its own wrapped ``step``, so every episode is the one
``make_env`` runs alone.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import iterate

from tcmdp.deep.envs.factory import make_env

MODES = ("sync", "async")


def make_vector_env(name: str, n_envs: int, mode: str = "sync", **make_kwargs: Any) -> gym.vector.VectorEnv:
    """``n_envs`` copies of ``make_env(name, **make_kwargs)`` (default: nature "none", vanilla observations)
    in a ``SyncVectorEnv`` (``mode="sync"``) or an ``AsyncVectorEnv`` (``"async"``, one process per sub-env)."""
    if int(n_envs) != n_envs or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
    make = functools.partial(make_env, name, **make_kwargs)
    make()  # fail here, with make_env's message, rather than inside a worker process
    fns = [make] * int(n_envs)
    return gym.vector.SyncVectorEnv(fns) if mode == "sync" else gym.vector.AsyncVectorEnv(fns)


def pin_psis(vec: gym.vector.VectorEnv, psis: object) -> None:
    """Pin sub-env ``i`` to ``psis[i]`` (shape ``(n_envs, d)``, physical units) for all its later resets."""
    pts = np.asarray(psis, dtype=float)
    if pts.ndim != 2 or len(pts) != vec.num_envs:
        raise ValueError(f"psis must have shape ({vec.num_envs}, d), one row per sub-env, got shape {pts.shape}")
    vec.set_attr("fixed_psi", list(pts))


def _step_slice(envs: list[gym.Env], ids: np.ndarray, actions: list, obs: np.ndarray, total: np.ndarray) -> np.ndarray:
    """Step ``envs[ids[k]]`` with ``actions[k]``; write its observation into ``obs``, add its reward to
    ``total``; returns which episodes ended (terminated or truncated)."""
    done = np.zeros(len(ids), dtype=bool)
    for k, i in enumerate(ids.tolist()):
        obs[i], reward, terminated, truncated, _ = envs[i].step(actions[k])
        total[i] += reward
        done[k] = terminated or truncated
    return done


def run_episodes(
    vec: gym.vector.SyncVectorEnv,
    policy: Callable[[np.ndarray], np.ndarray],
    seeds: list[int],
    pool: ThreadPoolExecutor | None = None,
    threads: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """One episode in each of the first ``len(seeds)`` sub-envs (``reset(seed=seeds[i])``, psi as pinned):
    their undiscounted returns and lengths.

    Only the running episodes are stepped, and ``policy`` sees only their observations: each step takes one
    policy call on the running rows, then each running sub-env's own (fully wrapped) ``step``, so an episode
    is exactly the one ``make_env`` gives one at a time whenever ``policy``'s rows do not depend on the
    batch. With ``threads`` = T > 1 the running sub-envs are split into T contiguous slices, the main thread
    stepping the first and ``pool`` (T - 1 workers) the others, concurrently: MuJoCo releases the GIL inside
    ``mj_step``, which dominates a step, so the threads overlap. The sub-envs are stepped behind the vector
    env's back: reset ``vec`` before using its own ``step`` again.
    """
    envs = vec.envs[: len(seeds)]
    obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, seeds)])
    total, length = np.zeros(len(envs)), np.zeros(len(envs), dtype=int)
    running = np.arange(len(envs))
    if threads > 1 and pool is None:
        raise ValueError(f"threads={threads} needs a pool of {threads - 1} worker threads, got pool=None")
    while len(running):
        actions = list(iterate(vec.action_space, policy(obs[running])))
        slices = np.array_split(np.arange(len(running)), min(threads, len(running)))
        parts = [(envs, running[s], [actions[k] for k in s], obs, total) for s in slices]
        futures = [pool.submit(_step_slice, *part) for part in parts[1:]]
        done = np.concatenate([_step_slice(*parts[0])] + [f.result() for f in futures])
        length[running] += 1
        running = running[~done]
    return total, length


def default_threads() -> int:
    """Threads for :func:`evaluate_psis`: one. The Python around each ``mj_step`` holds the GIL, so on few cores
    two stepping threads are slower than one (``benchmarks/bench_evaluation.py`` records both); threads are an
    option to try on machines with more cores, not the default."""
    return 1


def evaluate_psis(
    vec: gym.vector.VectorEnv,
    policy: Callable[[np.ndarray], np.ndarray],
    psis: object,
    episodes: int = 1,
    seed: int = 0,
    threads: int | None = None,
) -> np.ndarray:
    """Undiscounted return of ``policy`` at each psi, shape ``(len(psis), episodes)``.

    ``policy`` maps a batch of observations ``(n, obs_dim)`` to a batch of actions. Points run in batches
    of ``vec.num_envs``; episode ``e`` at point ``j`` is seeded ``seed + e * len(psis) + j``, so results do
    not depend on ``n_envs``, on the vector mode or on ``threads`` (given a policy whose rows do not depend
    on the batch). A ``SyncVectorEnv`` runs through :func:`run_episodes` (only running episodes stepped,
    ``threads`` threads, default :func:`default_threads`); any other vector env through its own ``step``,
    the last batch padded with its last point and a finished sub-env stepped on (autoreset) until the
    batch's last episode ends.
    """
    pts = np.asarray(psis, dtype=float)
    if pts.ndim != 2:
        raise ValueError(f"psis must have shape (n_points, d), got shape {pts.shape}")
    if int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    threads = default_threads() if threads is None else threads
    if int(threads) != threads or threads < 1:
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    n, n_envs = len(pts), vec.num_envs
    out = np.zeros((n, int(episodes)))
    direct = isinstance(vec, gym.vector.SyncVectorEnv)
    with ThreadPoolExecutor(int(threads) - 1) if direct and threads > 1 else contextlib.nullcontext() as pool:
        for start in range(0, n, n_envs):
            idx = np.minimum(np.arange(start, start + n_envs), n - 1)
            keep = idx >= start + np.arange(n_envs)  # False on the padding copies of the last point
            pin_psis(vec, pts[idx])
            for e in range(int(episodes)):
                seeds = int(seed) + e * n + idx
                if direct:
                    out[idx[keep], e] = run_episodes(vec, policy, seeds[keep].tolist(), pool, int(threads))[0]
                else:
                    out[idx[keep], e] = _vector_returns(vec, policy, seeds.tolist())[keep]
    return out


def _vector_returns(
    vec: gym.vector.VectorEnv, policy: Callable[[np.ndarray], np.ndarray], seeds: list[int]
) -> np.ndarray:
    """One episode per sub-env through the vector env's own ``reset``/``step``: the returns."""
    obs, _ = vec.reset(seed=seeds)
    total = np.zeros(vec.num_envs)
    running = np.ones(vec.num_envs, dtype=bool)
    while running.any():
        obs, reward, terminated, truncated, _ = vec.step(policy(obs))
        total += np.where(running, reward, 0.0)
        running &= ~(terminated | truncated)
    return total
