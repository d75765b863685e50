"""The Hopper-v5 study's archive, wave by wave: its finished runs kept, its cost and its README generated.

    tcmdp sweep hopper-budget --out runs/hopper                  # the first wave: seed 0, training only
    python benchmarks/training_budget.py runs/hopper --env Hopper-v5 --out runs/hopper-scores
    python -m paper_figures.hopper runs/hopper --out paper_figures/results/hopper

The archive (:mod:`tcmdp.deep.sweep.archive`: each finished run's config, metrics and actor file, the sweep's
task records) goes to ``--out/runs`` and ``--out/sweep.json``; ``--out/run.json`` records the commands, commits,
wall times and the cost per method (training worker-seconds from each run's metrics, its env steps per second),
and the CPU the waves ran on; ``--out/README.md`` is generated from run.json and the held-out curve's record
(``benchmarks/results/hopper_budget.json``). A later wave extends the study from a folder holding this
archive's ``runs/`` and ``sweep.json``: ``tcmdp sweep hopper --out THAT_FOLDER`` trains only the runs it lacks.
"""

from __future__ import annotations

import argparse
import json
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tcmdp.deep.sweep.archive import archive_sweep
from tcmdp.deep.train.metrics import training_windows
from tcmdp.io import atomic_write_json, atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
BUDGET_RECORD = ROOT / "benchmarks" / "results" / "hopper_budget.json"


def cpu() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or the platform's processor where that is not readable."""
    try:
        with open("/proc/cpuinfo") as fh:
            return next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "unknown"


def training_rates(runs: Path, keys: Sequence[str]) -> dict[str, dict[str, float]]:
    """Per method: env steps trained, and env steps per second after learning starts (steps over seconds of
    the rows past the first update, each row's seconds its window over its ``sps``)."""
    out: dict[str, dict[str, float]] = {}
    for key in keys:
        windows = training_windows(runs / key)
        starts = json.loads((runs / key / "config.json").read_text())["td3"]["learning_starts"]
        learning = [(start, end, sps) for start, end, sps in windows if start >= starts]
        steps = sum(end - start for start, end, _ in learning)
        seconds = sum((end - start) / sps for start, end, sps in learning)
        out[key.split("/")[1]] = {
            "steps": float(windows[-1][1] if windows else 0),
            "learning_sps": steps / seconds if seconds else float("nan"),
        }
    return out


def readme(record: dict[str, Any], budget: dict[str, Any] | None) -> str:
    """The archive's README, every number from ``record`` (run.json) and ``budget`` (the held-out record)."""
    per_method, rates = record["cost"]["per_method"], record["training_rates"]
    curves = {m["method"]: m for m in (budget or {}).get("rounds", {}).get("methods", [])}
    lines = [
        "| method | runs | env steps | env steps/s (learning) | training worker-s | held-out score, first -> last "
        "kept agent | flat (budget) |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, cost in per_method.items():
        curve = curves.get(method)
        held = f"{curve['curve'][0]:.0f} -> {curve['curve'][-1]:.0f}" if curve else "not scored"
        flat = (f"yes ({curve['budget'] // 1000}k)" if curve["flat"] else "no, still rising") if curve else ""
        lines.append(
            f"| {method} | {cost['runs']} | {rates[method]['steps']:,.0f} | {rates[method]['learning_sps']:.0f} | "
            f"{cost['train_s']:,.0f} | {held} | {flat} |"
        )
    commands = "\n".join(f"    {i['command']}" for i in record["invocations"])
    untrained = "".join(f"\n- {w}" for w in record["warnings"])
    wall = record["wall_seconds"]
    wall_text = "an unrecorded time" if wall is None else f"{wall:,.0f} s"
    return "\n".join(
        [
            "# Hopper-v5: the first MuJoCo study (in waves)",
            "",
            "The `hopper` preset of tcmdp: Hopper-v5 with the uncertainty set and training radius (0.001 raw) of "
            '"Time-Constrained Robust MDPs" (arXiv:2406.08395), six methods at one equal budget, seeds 0-4 '
            "(docs/protocol.md, *Sizes on Hopper-v5*). This archive holds the waves trained so far; the protocols "
            "have not been run on them yet.",
            "",
            f"Runs archived: {len(record['runs'])} ({', '.join(record['runs'])}).{untrained}",
            "",
            "\n".join(lines),
            "",
            f"Training took {record['cost']['total']['train_s']:,.0f} worker-seconds (each run's logged windows "
            f"over their steps per second), in {wall_text} of wall time over the sweep's invocations, on "
            f"{', '.join(record['cpus'])}. The held-out scores are each kept agent's static average over a grid "
            "of psi (docs/hopper_budget.md, from benchmarks/training_budget.py).",
            *([""] + [f"- {n}" for n in record.get("notes", [])] if record.get("notes") else []),
            "",
            "What ran:",
            "",
            commands,
            "",
            "To extend the study, copy `runs/` and `sweep.json` into a sweep folder and sweep the `hopper` "
            "preset (a wave: `--seeds 1`) into it; the archived runs count as trained.",
            "",
        ]
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m paper_figures.hopper", description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="the directory of 'tcmdp sweep hopper[-budget] --out DIR'")
    parser.add_argument("--out", type=Path, required=True, help="the archive (paper_figures/results/hopper)")
    parser.add_argument(
        "--note",
        action="append",
        default=[],
        help="a line on how this wave ran (e.g. what else shared its cores), kept in run.json and the README",
    )
    args = parser.parse_args(argv)
    previous = args.out / "run.json"
    # The CPUs of earlier waves, which this archive's run.json recorded before this one rewrites it.
    saved = json.loads(previous.read_text()) if previous.is_file() else {}
    cpus, notes = saved.get("cpus", []), saved.get("notes", [])
    try:
        record = archive_sweep(args.sweep, args.out)
    except ValueError as exc:
        parser.exit(2, f"hopper: error: {exc}\n")
    record["training_rates"] = training_rates(args.out / "runs", record["runs"])
    record["cpus"] = sorted({*cpus, cpu()})
    record["notes"] = list(dict.fromkeys([*notes, *args.note]))
    atomic_write_json(args.out / "run.json", record)
    budget = json.loads(BUDGET_RECORD.read_text()) if BUDGET_RECORD.is_file() else None
    atomic_write_text(args.out / "README.md", readme(record, budget))
    print(f"archived {len(record['runs'])} runs into {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
