"""Vectorised evaluation: many envs, each pinned to its own psi, stepped together (gymnasium's vector API).

::

    from deep.envs.vector import make_vector_env, pin_psis, evaluate_psis
    vec = make_vector_env("Hopper-v5", n_envs=32, mode="sync", variant="vanilla")   # or mode="async"
    pin_psis(vec, psis[:32])            # sub-env i resets to psis[i] from now on, autoresets included
    obs, info = vec.reset(seed=0)       # info["psi"]: shape (32, d)
    returns = evaluate_psis(vec, policy, grid, episodes=5, seed=0)   # shape (len(grid), 5)

Each sub-env is ``make_env(name, **make_kwargs)`` (nature "none" unless told); pinning sets its
``ParametricEnv.fixed_psi`` through ``VectorEnv.set_attr`` (one value per sub-env), so every episode of that
sub-env starts at its psi until pinned again (and, under nature "none", keeps it). A schedule nature draws its
own psi_0 and refuses to be pinned. :func:`evaluate_psis` runs a grid of any size in batches of ``n_envs``
points: the static evaluation protocol of DESIGN section 5 (psi fixed per episode, deterministic policy) is
one call.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from deep.envs.factory import make_env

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


def evaluate_psis(
    vec: gym.vector.VectorEnv,
    policy: Callable[[np.ndarray], np.ndarray],
    psis: object,
    episodes: int = 1,
    seed: int = 0,
) -> np.ndarray:
    """Undiscounted return of ``policy`` at each psi, shape ``(len(psis), episodes)``.

    ``policy`` maps a batch of observations ``(n_envs, obs_dim)`` to a batch of actions. Points run in batches
    of ``vec.num_envs`` (the last batch padded with its last point, whose extra results are dropped); episode
    ``e`` at point ``j`` is seeded ``seed + e * len(psis) + j``, so results do not depend on ``n_envs`` or on
    the vector mode. A sub-env whose episode ended keeps being stepped (gymnasium autoresets it) until the
    batch's last episode ends; those steps are not counted.
    """
    pts = np.asarray(psis, dtype=float)
    if pts.ndim != 2:
        raise ValueError(f"psis must have shape (n_points, d), got shape {pts.shape}")
    if int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    n, n_envs = len(pts), vec.num_envs
    out = np.zeros((n, int(episodes)))
    for start in range(0, n, n_envs):
        idx = np.minimum(np.arange(start, start + n_envs), n - 1)
        pin_psis(vec, pts[idx])
        for e in range(int(episodes)):
            obs, _ = vec.reset(seed=[int(seed + e * n + j) for j in idx])
            total = np.zeros(n_envs)
            running = np.ones(n_envs, dtype=bool)
            while running.any():
                obs, reward, terminated, truncated, _ = vec.step(policy(obs))
                total += np.where(running, reward, 0.0)
                running &= ~(terminated | truncated)
            keep = idx >= start + np.arange(n_envs)  # False on the padding copies of the last point
            out[idx[keep], e] = total[keep]
    return out
