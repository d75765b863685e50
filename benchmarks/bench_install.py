"""The disk size of the bare install (``pip install tcmdp``: the exact theory) against the whole (``.[all]``).

Each is installed from this checkout into a fresh virtual environment; the size is that of the environment's
``site-packages`` less the size of an empty environment's (pip itself), so both count only what tcmdp brings.
The whole install takes the torch build already installed in the running interpreter's environment (the CPU
wheel the Makefile installs), as a user following docs/install.md would. The ratio is reported, with no target.

    python benchmarks/bench_install.py          # writes benchmarks/results/bench_install.json
"""

from __future__ import annotations

import argparse
import importlib.metadata
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import records


def tree_size(path: Path) -> int:
    """Bytes of every regular file under ``path`` (links not followed)."""
    return sum(p.lstat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def site_packages(venv: Path) -> Path:
    (path,) = venv.glob("lib/python*/site-packages")
    return path


def make_venv(venv: Path, *installs: list[str]) -> float:
    """Create ``venv`` and run each ``pip install`` argument list in it; returns the seconds the installs took."""
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    start = time.perf_counter()
    for args in installs:
        subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", *args], check=True)
    return time.perf_counter() - start


def largest(venv: Path, n: int = 8) -> dict[str, int]:
    """The ``n`` largest top-level entries of the environment's site-packages, in bytes."""
    sizes = {p.name: tree_size(p) if p.is_dir() else p.stat().st_size for p in site_packages(venv).iterdir()}
    return dict(sorted(sizes.items(), key=lambda kv: -kv[1])[:n])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--record-dir", default=None, help="where the JSON record goes (default benchmarks/results)")
    args = parser.parse_args(argv)
    torch = f"torch=={importlib.metadata.version('torch')}"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        make_venv(tmp / "empty")
        empty = tree_size(site_packages(tmp / "empty"))
        seconds = {"bare": make_venv(tmp / "bare", [str(records.ROOT)])}
        seconds["all"] = make_venv(tmp / "all", [torch], [f"{records.ROOT}[all]"])
        size = {k: tree_size(site_packages(tmp / k)) - empty for k in ("bare", "all")}
        top = {k: largest(tmp / k) for k in ("bare", "all")}
    ratio = size["bare"] / size["all"]
    print(f"{'install':<8} {'size':>10} {'pip seconds':>12}")
    for k in ("bare", "all"):
        print(f"{k:<8} {size[k] / 2**20:>8.0f} MiB {seconds[k]:>12.1f}")
    print(f"bare / all: {ratio:.3f}")
    records.write_record(
        "bench_install",
        args=vars(args),
        threads={},
        rounds={"bytes": size, "pip_seconds": seconds},
        targets=[
            records.target(
                "bare install / [all] install size",
                measured=ratio,
                per_round=[ratio],
                fmt="percent",
            )
        ],
        unit="bytes",
        out=args.record_dir,
        extra={"largest_entries_bytes": top, "torch": torch},
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
