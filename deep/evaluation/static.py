"""Static protocol: psi fixed for the episode on the ``n^d`` grid (linspace, endpoints included).

For each grid point ``psi_j``, ``episodes`` episodes with the deterministic policy; the point's score is its
mean return ``m_j``. Worst case ``min_j m_j``, average ``mean_j m_j`` (docs/design.md#evaluation-protocols).
The grid runs in batches of ``n_envs`` sub-envs of a gymnasium vector env with one batched policy call per step
(:func:`tcmdp.deep.envs.vector.evaluate_psis`, sub-envs stepped by ``threads`` threads).

The run directory's policy is :func:`tcmdp.deep.evaluation.policy.rowwise_policy`, whose every row equals its
one-observation forward bit for bit, so the grid's numbers do not depend on ``n_envs``.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from tcmdp.deep.envs import make_vector_env
from tcmdp.deep.envs.vector import evaluate_psis
from tcmdp.deep.evaluation.protocol import Partial, finished, positive, run_protocol
from tcmdp.env_registry import param_space
from tcmdp.io import atomic_write_json, remove_stale_temporaries
from tcmdp.memory import require_memory


@contextlib.contextmanager
def torch_threads_set(n: int | None) -> Iterator[None]:
    """torch on ``n`` intra-op threads inside the block (None: unchanged), its setting restored after."""
    before = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


# Bytes a grid point holds in the result as Python objects (its psi and returns as JSON-ready lists, with the
# arrays they come from): a float object, its list slot and its array entry.
RESULT_BYTES_PER_NUMBER = 64


def require_result_memory(d: int, grid_size: int, episodes: int) -> None:
    """``ValueError`` before the static protocol builds a grid of ``grid_size ** d`` points whose result (each
    point's ``d`` coordinates and ``episodes`` returns) would not fit in memory."""
    points = float(grid_size) ** d
    require_memory(
        RESULT_BYTES_PER_NUMBER * points * (d + episodes),
        f"the static protocol's {grid_size}^{d} grid x {episodes} episodes",
        "lower --grid-size or --episodes",
    )


def evaluate_static(
    env_name: str,
    variant: str,
    policy: Callable[[np.ndarray], np.ndarray],
    out: Path,
    grid_size: int = 10,
    episodes: int = 5,
    n_envs: int = 50,
    seed: int = 0,
    max_episode_steps: int | None = None,
    progress: bool = True,
    threads: int | None = None,
    torch_threads: int | None = 1,
    agent: str = "",
) -> dict:
    """Run (or resume) the static protocol and write ``out`` (JSON); returns the result.

    ``threads``: sub-env stepping threads (default: the cores). ``torch_threads``: torch's intra-op threads
    while the grid runs (None: leave torch's setting), 1 by default because torch's idle worker threads spin
    on the cores the stepping threads need (``benchmarks/bench_evaluation.py`` measures it against torch's
    default of one thread per core). Neither changes the numbers of a row-wise policy. ``agent``
    identifies the evaluated agent (``tcmdp evaluate`` passes its file's hash): results of another agent are
    never reused."""
    positive(grid_size=grid_size, episodes=episodes, n_envs=n_envs)
    settings = _settings(grid_size, episodes, seed, max_episode_steps, agent)
    space = param_space(env_name)
    require_result_memory(space.d, grid_size, episodes)
    grid = space.grid(grid_size)
    n_envs = min(n_envs, len(grid))

    chunk_settings = {**settings, "n_envs": n_envs}
    chunks = range(0, len(grid), n_envs)

    def compute(partial: Partial) -> dict:
        vec = make_vector_env(env_name, n_envs, variant=variant, max_episode_steps=max_episode_steps)
        returns = np.zeros((len(grid), episodes))
        bar = tqdm(total=len(grid) * episodes, desc="static", unit="ep", disable=not progress)
        with bar, torch_threads_set(torch_threads):
            for start in chunks:
                key = str(start)
                points = grid[start : start + n_envs]
                if key not in partial.done:
                    shard = finished(chunk_path(out, start), chunk_settings)  # computed by evaluate_static_chunk
                    if shard is not None:
                        partial.save(key, shard["returns"])
                    else:
                        partial.save(key, _chunk_returns(vec, policy, grid, start, n_envs, episodes, seed, threads))
                returns[start : start + len(points)] = np.asarray(partial.done[key])
                bar.update(len(points) * episodes)
        vec.close()
        means = returns.mean(axis=1)
        worst = int(np.argmin(means))
        return {
            "psi_names": list(space.names),
            "psi": grid.tolist(),
            "returns": returns.tolist(),
            "point_means": means.tolist(),
            "worst": float(means[worst]),
            "worst_psi": grid[worst].tolist(),
            "average": float(means.mean()),
        }

    # Chunks are keyed by their first point, so a partial file belongs to one n_envs.
    result = run_protocol("static", out, settings, compute, chunk_settings)
    for start in chunks:
        chunk_path(out, start).unlink(missing_ok=True)
    # A killed shard's temporary, which the eval/ lock spares since it may be a live shard's. A sweep merges after
    # every shard task has ended; a shard run by hand beside this merge, whose points the merge computed itself,
    # would lose its temporary and fail.
    remove_stale_temporaries(out.parent, only=(chunk_path(out, "*").name,))
    return result


def evaluate_static_chunk(
    env_name: str,
    variant: str,
    policy: Callable[[np.ndarray], np.ndarray],
    out: Path,
    start: int,
    grid_size: int = 10,
    episodes: int = 5,
    n_envs: int = 50,
    seed: int = 0,
    max_episode_steps: int | None = None,
    threads: int | None = None,
    torch_threads: int | None = 1,
    agent: str = "",
) -> Path:
    """One shard of :func:`evaluate_static`: the chunk of ``n_envs`` grid points from index ``start``, written
    to ``static.chunk-START.json`` beside ``out`` (kept if already there). Shards run side by side (``tcmdp
    sweep`` spreads them over workers); :func:`evaluate_static` with the same ``n_envs`` then takes every
    shard's returns as its own and merges them into ``out``, with the numbers of a single-process run.
    Returns the shard's path (``out`` once merged)."""
    positive(grid_size=grid_size, episodes=episodes, n_envs=n_envs)
    require_result_memory(param_space(env_name).d, grid_size, episodes)
    grid = param_space(env_name).grid(grid_size)
    n_envs = min(n_envs, len(grid))
    if not (isinstance(start, int) and 0 <= start < len(grid) and start % n_envs == 0):
        raise ValueError(f"start must be a multiple of n_envs={n_envs} in [0, {len(grid)}), got {start!r}")
    path = chunk_path(out, start)
    settings = _settings(grid_size, episodes, seed, max_episode_steps, agent)
    if finished(out, settings) is not None:
        return out  # already merged
    settings["n_envs"] = n_envs
    if finished(path, settings) is None:
        vec = make_vector_env(env_name, n_envs, variant=variant, max_episode_steps=max_episode_steps)
        with torch_threads_set(torch_threads):
            block = _chunk_returns(vec, policy, grid, start, n_envs, episodes, seed, threads)
        vec.close()
        atomic_write_json(path, {"settings": settings, "returns": block})
    return path


def _settings(grid_size: int, episodes: int, seed: int, max_episode_steps: int | None, agent: str) -> dict:
    return {
        "grid_size": grid_size,
        "episodes": episodes,
        "seed": seed,
        "max_episode_steps": max_episode_steps,
        "agent": agent,
    }


def chunk_path(out: Path, start: int | str) -> Path:
    """The file of the static shard from grid point ``start`` beside the result file ``out``."""
    return out.with_name(f"{out.stem}.chunk-{start}.json")


CHUNK_FILES = chunk_path(Path("static.json"), "*").name  # the shards' files, written without the eval/ lock


def _chunk_returns(vec, policy, grid: np.ndarray, start: int, n_envs: int, episodes: int, seed: int, threads) -> list:
    """Returns ``(points, episodes)`` of the grid points ``start .. start + n_envs``. Seeds depend on the
    point's global index, so chunking does not change the numbers."""
    points = grid[start : start + n_envs]
    block = [
        evaluate_psis(vec, policy, points, 1, seed + e * len(grid) + start, threads)[:, 0] for e in range(episodes)
    ]
    return np.stack(block, axis=1).tolist()
