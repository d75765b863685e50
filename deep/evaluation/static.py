"""Static protocol: psi fixed for the episode on the ``n^d`` grid (linspace, endpoints included).

For each grid point ``psi_j``, ``episodes`` episodes with the deterministic policy; the point's score is its
mean return ``m_j``. Worst case ``min_j m_j``, average ``mean_j m_j`` (DESIGN section 5). The grid runs in
batches of ``n_envs`` sub-envs of a gymnasium vector env with one batched policy call per step.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from deep.envs import make_vector_env
from deep.envs.vector import evaluate_psis
from deep.evaluation.policy import Partial, finished
from tcmdp.io import atomic_write_json
from tcmdp.spaces import param_space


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
) -> dict:
    """Run (or resume) the static protocol and write ``out`` (JSON); returns the result."""
    settings = {"grid_size": grid_size, "episodes": episodes, "seed": seed, "max_episode_steps": max_episode_steps}
    done = finished(out, settings)
    if done is not None:
        return done
    space = param_space(env_name)
    grid = space.grid(grid_size)
    n_envs = min(n_envs, len(grid))
    vec = make_vector_env(env_name, n_envs, variant=variant, max_episode_steps=max_episode_steps)
    partial = Partial(out.with_suffix(".partial.json"), settings)
    returns = np.zeros((len(grid), episodes))
    chunks = range(0, len(grid), n_envs)
    with tqdm(total=len(grid) * episodes, desc="static", unit="ep", disable=not progress) as bar:
        for start in chunks:
            key = str(start)
            points = grid[start : start + n_envs]
            if key not in partial.done:
                # Seeds depend on the point's global index, so chunking does not change the numbers.
                block = np.stack([
                    evaluate_psis(vec, policy, points, episodes=1, seed=seed + e * len(grid) + start)[:, 0]
                    for e in range(episodes)
                ], axis=1)  # fmt: skip
                partial.save(key, block.tolist())
            returns[start : start + len(points)] = np.asarray(partial.done[key])
            bar.update(len(points) * episodes)
    vec.close()
    means = returns.mean(axis=1)
    worst = int(np.argmin(means))
    result = {
        "protocol": "static",
        "settings": settings,
        "psi_names": list(space.names),
        "psi": grid.tolist(),
        "returns": returns.tolist(),
        "point_means": means.tolist(),
        "worst": float(means[worst]),
        "worst_psi": grid[worst].tolist(),
        "average": float(means.mean()),
    }
    atomic_write_json(out, result)
    partial.finish()
    return result
