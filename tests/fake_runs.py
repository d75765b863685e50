"""Run directories as ``tcmdp train`` + ``tcmdp evaluate`` leave them, with chosen numbers (for report tests)."""

from __future__ import annotations

import hashlib

from tcmdp.env_registry import param_space
from tcmdp.io import atomic_write_json, atomic_write_text
from tcmdp.schedules import FIXED_ADVERSARIES

# method -> env -> per-seed tc_worst returns. The references are well separated (Hopper: 150 +- 50 vs
# 350 +- 50 with 2 seeds each: gap 200 > 2 SE = 2 sqrt(2 * 70.7^2 / 2) = 141).
TC_WORST = {
    "TD3": {"Hopper-v5": [100.0, 200.0], "Pendulum-v1": [-900.0, -700.0]},
    "M2TD3": {"Hopper-v5": [300.0, 400.0], "Pendulum-v1": [-500.0, -300.0]},
    "TC-M2TD3": {"Hopper-v5": [500.0, 700.0], "Pendulum-v1": [-400.0, -200.0]},
    "Oracle-TC-RARL": {"Hopper-v5": [650.0], "Pendulum-v1": [-100.0]},
}
GRID = 3


def make_run(
    root,
    method,
    env,
    seed,
    value,
    with_eval=True,
    grid_size=GRID,
    radius=0.001,
    name=None,
    config=None,
    stop_reason="converged",
    natures=None,
):
    """A run directory as train + evaluate leave it: config (``config`` adds fields to it), an agent file, eval
    results recording its hash; ``stop_reason`` is why its TC worst-case adversary stopped; ``natures``
    (``{name: mean}``, the lowest of them ``value``) the TC worst case's natures (None: a result written before
    natures were recorded)."""
    run = root / (name or f"{method}_{env}_{seed}")
    saved = {"env": env, "method": method, "seed": seed, "radius": radius, "steps": 1000, **(config or {})}
    atomic_write_json(run / "config.json", saved)
    rows = "step,return_mean,sps\n" + "".join(f"{s},{value * s / 1000},1000.0\n" for s in (200, 400, 600, 800, 1000))
    atomic_write_text(run / "metrics.csv", rows)
    agent_bytes = f"{method}{env}{seed}{radius}{sorted((config or {}).items())}".encode()
    (run / "checkpoint.pt").write_bytes(agent_bytes)
    agent = f"checkpoint.pt:{hashlib.sha256(agent_bytes).hexdigest()[:16]}"
    if with_eval:
        settings = {"steps": 1000, "radius": 0.001, "eval_episodes": 10, "seed": seed, "agent": agent}
        curve = [{"step": s, "return": value + 10 - s} for s in (0, 5, 10)]
        held_out = [{"step": s, "return": value + 10 / s} for s in (100, 200, 300)]
        tc_worst = {"settings": settings, "mean": value, "returns": [value], "curve": curve, "held_out": held_out}
        tc_worst |= {"stop_step": 300, "stop_reason": stop_reason}
        if natures is not None:
            tc_worst["natures"] = {n: {"returns": [m], "mean": m, "std": 0.0, "cost": {}} for n, m in natures.items()}
            tc_worst["worst_nature"] = min(natures, key=natures.get)
        atomic_write_json(run / "eval" / "tc_worst.json", tc_worst)
        space = param_space(env)
        psi = space.grid(grid_size)
        # The return falls with the distance from the box's low corner: the worst point is the high corner.
        point_means = value - 100 * space.normalize(psi).sum(axis=1)
        static = {
            "settings": {"grid_size": grid_size, "episodes": 1, "seed": 0, "max_episode_steps": None, "agent": agent},
            "psi": psi.tolist(),
            "point_means": point_means.tolist(),
            "worst": float(point_means.min()),
            "average": float(point_means.mean()),
        }
        atomic_write_json(run / "eval" / "static.json", static)
        schedules = {name: {"mean": value + k} for k, name in enumerate(FIXED_ADVERSARIES)}
        fixed = {"radius": 0.1, "horizon": 1000, "episodes": 10, "seed": 0, "agent": agent}
        atomic_write_json(run / "eval" / "fixed.json", {"settings": fixed, "schedules": schedules})
    return run


def make_runs(root, values=TC_WORST):
    return [
        make_run(root, method, env, seed, value)
        for method, per_env in values.items()
        for env, seeds in per_env.items()
        for seed, value in enumerate(seeds)
    ]
