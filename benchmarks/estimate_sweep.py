"""Estimate a sweep's wall time from a small probe sweep run on the same machine.

    tcmdp sweep probe.toml --out runs/probe --workers 2        # every method once, a short budget, full eval sizes
    python benchmarks/estimate_sweep.py runs/probe --preset pendulum --workers 2

Cost model, from the probe's ``sweep.json`` (each task's wall time): a training costs its method's seconds per
learning step (``steps - learning_starts``) times the preset's learning steps; a static shard, a fixed
adversary and a TC worst-case adversary cost their seconds per episode (per adversary step) times the preset's
count. The total over the preset's tasks, divided by the workers, is the estimate (tasks packed perfectly;
the probe's per-task start-up is counted in every task, so that stays in). Numbers taken on a loaded machine
estimate that machine under that load.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from pathlib import Path

from tcmdp.deep.sweep.presets import PRESETS
from tcmdp.deep.sweep.spec import SweepSpec
from tcmdp.env_registry import param_space


def unit_costs(probe: Path) -> dict[str, float]:
    """Seconds per learning step (``train:METHOD``), per static episode, per fixed episode, per adversary step."""
    state = json.loads((probe / "sweep.json").read_text())["tasks"]
    configs = {}
    for key in {t["run"] for t in state.values() if t["state"] == "done"}:
        configs[key] = json.loads((probe / "runs" / key / "config.json").read_text())
    ev: dict[str, dict] = {}
    for name, file in (("tc", "tc_worst.json"), ("static", "static.json"), ("fixed", "fixed.json")):
        found = sorted(probe.glob(f"runs/*/*/*/eval/{file}"))
        if found:
            ev[name] = json.loads(found[0].read_text())["settings"]
    costs: dict[str, list[float]] = {}
    for task in state.values():
        if task["state"] != "done" or task["wall_s"] is None:
            continue
        cfg = configs[task["run"]]
        if task["kind"] == "train":
            learning = cfg["steps"] - cfg["td3"]["learning_starts"]
            costs.setdefault(f"train:{cfg['method']}", []).append(task["wall_s"] / learning)
        elif task["kind"] in ("static-chunk", "static"):
            costs.setdefault(f"static-run:{task['run']}", []).append(task["wall_s"])
        elif task["kind"] == "fixed":
            n = 5 * ev["fixed"]["episodes"]
            costs.setdefault("fixed", []).append(task["wall_s"] / n)
        elif task["kind"] == "tc-worst":
            costs.setdefault("tc", []).append(task["wall_s"] / ev["tc"]["steps"])
    episodes = ev["static"]["grid_size"] ** 2 * ev["static"]["episodes"]
    static = [sum(v) / episodes for k, v in costs.items() if k.startswith("static-run:")]
    out = {k: statistics.median(v) for k, v in costs.items() if not k.startswith("static-run:")}
    out["static"] = statistics.median(static)
    return out


def estimate(spec: SweepSpec, costs: dict[str, float], workers: int) -> dict[str, float]:
    """Worker-seconds of each kind of task over ``spec`` and the wall time on ``workers`` workers."""
    ev = spec.evaluation()
    total = {"train": 0.0, "static": 0.0, "fixed": 0.0, "tc-worst": 0.0}
    for run in spec.unique_runs():
        learning = run.steps - run.config["td3"].get("learning_starts", 25_000)
        total["train"] += costs[f"train:{run.config['method']}"] * learning
        if "static" in spec.protocols:
            points = ev["grid_size"] ** param_space(run.config["env"]).d
            total["static"] += costs["static"] * points * ev["episodes"]
        if "fixed" in spec.protocols:
            total["fixed"] += costs["fixed"] * 5 * ev["fixed_episodes"]
        if "tc-worst" in spec.protocols:
            total["tc-worst"] += costs["tc"] * ev["adversary_steps"]
    return {**{f"{k}_worker_s": v for k, v in total.items()}, "wall_s": sum(total.values()) / workers}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("probe", type=Path, help="a finished probe sweep directory")
    parser.add_argument("--preset", default="pendulum", choices=sorted(PRESETS))
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    args = parser.parse_args()
    costs = unit_costs(args.probe)
    for key, value in sorted(costs.items()):
        print(f"{key:>28}: {value * 1000:8.2f} ms")
    result = estimate(PRESETS[args.preset], costs, args.workers)
    for key, value in result.items():
        print(f"{key:>28}: {value:8.0f} s ({value / 3600:.2f} h)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
