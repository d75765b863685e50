"""Every learning test under seeds 0-9 and each float code path: the pass table.

A learning test asserts what training reaches (an adversary lowers the return, TD3 learns Pendulum-v1), so its
outcome depends on the seed and on the CPU's arithmetic: torch takes other float paths on an AMD EPYC (AVX2) than
on an Intel Xeon (AVX-512), and the same seed then trains another run. A learning test takes its seed from the
``learning_seed`` fixture (``TCMDP_LEARNING_SEED``; 0 in ``make test``) and must pass for every seed, at its margin,
on every path: this script is how that is checked. Each test records its margin (how far past its threshold the
run landed; positive passes) as a junit property, and the table shows the smallest over the seeds.

The paths are ``tests/float_paths.py``'s: the machine's own, and the two ``make test`` reruns the ``floatpath``
tests on.

    python benchmarks/learning_seeds.py                 # 10 seeds x 3 paths; docs/learning_seeds.md + record
    python benchmarks/learning_seeds.py --seeds 2 --paths native --no-doc --record-dir /tmp   # a smoke run
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import records
from tqdm import tqdm

from tcmdp.io import atomic_write_text

sys.path.insert(0, str(records.ROOT / "tests"))
from float_paths import PATHS  # noqa: E402  (the paths make test reruns the floatpath tests on)

DOC = records.ROOT / "docs" / "learning_seeds.md"


def run_seed(seed: int, path: str, workers: int, junit: Path) -> dict[str, dict[str, object]]:
    """Run the ``learning`` tests once; ``{test id: {"passed": bool, "margin": float | None}}``."""
    env = {**os.environ, **PATHS[path], "TCMDP_LEARNING_SEED": str(seed)}
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "learning", f"--junitxml={junit}"]
    if workers > 1:
        cmd += ["-n", str(workers), "--dist", "loadfile"]
    subprocess.run(cmd, cwd=records.ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    results = {}
    for case in ET.parse(junit).iter("testcase"):
        name = f"{case.get('classname', '').split('.')[-1]}::{case.get('name')}"
        if case.find("skipped") is not None:
            continue
        failed = case.find("failure") is not None or case.find("error") is not None
        margin = next((float(p.get("value")) for p in case.iter("property") if p.get("name") == "margin"), None)
        results[name] = {"passed": not failed, "margin": margin}
    if not results:
        raise RuntimeError(f"no learning test ran for seed {seed} on {path}: run `pytest -m learning` to see why")
    return results


def table(results: dict[str, dict[int, dict[str, dict[str, object]]]], seeds: list[int]) -> str:
    """The Markdown pass table: one row per test, one column per path, ``passed/seeds (smallest margin)``."""
    paths = list(results)
    tests = sorted({t for by_seed in results.values() for r in by_seed.values() for t in r})
    lines = ["| test | " + " | ".join(paths) + " |", "|---|" + "---|" * len(paths)]
    for test in tests:
        cells = []
        for path in paths:
            runs = [results[path][s].get(test) for s in seeds]
            runs = [r for r in runs if r is not None]
            passed = sum(r["passed"] for r in runs)
            margins = [r["margin"] for r in runs if r["margin"] is not None]
            cells.append(f"{passed}/{len(runs)}" + (f" (min margin {min(margins):.3g})" if margins else ""))
        lines.append(f"| `{test}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default 10)")
    parser.add_argument("--paths", nargs="+", default=list(PATHS), choices=list(PATHS), help="float code paths")
    parser.add_argument("--workers", type=int, default=2, help="pytest-xdist workers per run (default 2)")
    parser.add_argument("--no-doc", action="store_true", help="do not rewrite docs/learning_seeds.md")
    parser.add_argument("--record-dir", default=None, help="where the JSON record goes (default benchmarks/results)")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit(f"--seeds must be at least 1, got {args.seeds}")
    seeds = list(range(args.seeds))
    results: dict[str, dict[int, dict]] = {path: {} for path in args.paths}
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, tqdm(total=len(seeds) * len(args.paths), unit="run") as bar:
        for path in args.paths:
            for seed in seeds:
                bar.set_description(f"{path} seed {seed}")
                results[path][seed] = run_seed(seed, path, args.workers, Path(tmp) / f"{path}-{seed}.xml")
                bar.update()
    text = table(results, seeds)
    print(text)
    runs = [r for by_seed in results.values() for res in by_seed.values() for r in res.values()]
    fraction = sum(r["passed"] for r in runs) / len(runs)
    given = [str(records.portable(a)) for a in sys.argv[1:]]
    command = "python benchmarks/learning_seeds.py" + (" " + " ".join(given) if given else "")
    if not args.no_doc:
        commit = records.commit()
        atomic_write_text(
            DOC,
            "# Learning tests over seeds and float paths\n\n"
            "Every learning test passes for every seed at its margin, on each float code path `make test` covers "
            "(see [reproducibility](reproducibility.md)); a cell is passed runs / runs and the smallest margin "
            "(how far past its threshold a run landed, in the test's own unit: return, or Q).\n\n"
            f"{text}\n\n"
            f"Generated by `{command}` at commit {str(commit['commit'])[:12]} on {records.machine()['cpu']}, "
            f"{time.perf_counter() - start:.0f} s.\n",
        )
    records.write_record(
        "learning_seeds",
        args=vars(args),
        threads={"torch": 1},
        rounds={path: {str(s): r for s, r in by_seed.items()} for path, by_seed in results.items()},
        targets=[
            records.target(
                "learning tests passed, seeds x float paths",
                measured=fraction,
                per_round=[fraction],
                op=">=",
                goal=1.0,
                fmt="percent",
            )
        ],
        unit="pass and margin per test",
        out=args.record_dir,
    )
    return 0 if fraction == 1.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
