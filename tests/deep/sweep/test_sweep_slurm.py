"""The Slurm launcher shipped with the sweep (``tcmdp/deep/sweep/slurm.sbatch``): valid bash, and, run against
stand-ins of ``scontrol``, ``srun``, ``ray``, ``python`` and ``tcmdp`` on a 3-node allocation, it starts Ray's
head on the first node, a worker on each of the others, then ``tcmdp sweep --address`` with the job's
arguments, and exits with the sweep's status."""

from __future__ import annotations

import os
import shutil
import subprocess
from importlib import resources
from pathlib import Path

import pytest

SCRIPT = Path(str(resources.files("tcmdp.deep.sweep") / "slurm.sbatch"))
BASH = shutil.which("bash")
pytestmark = pytest.mark.skipif(BASH is None, reason="needs bash")

STUBS = {
    "scontrol": 'printf "n1\\nn2\\nn3\\n"',
    # srun --nodes=1 --ntasks=1 -w HOST CMD...: CMD on HOST (here: with NODE=HOST)
    "srun": 'while [ "${1#-}" != "$1" ]; do [ "$1" = -w ] && { node=$2; shift; }; shift; done; NODE=$node "$@"',
    "hostname": 'echo "10.0.0.${NODE#n} fe80::1"',
    "ray": 'echo "${NODE:-batch} ray $*" >>"$LOG"; case "$*" in *--block*) sleep 0.2;; esac',
    # The launcher's wait for every node: the nodes alive are the "ray start" lines logged so far (the workers'
    # start in the background, so the sweep must not begin before they have).
    "python": 'grep -c " ray start " "$LOG" 2>/dev/null || echo 0',
    "tcmdp": 'echo "${NODE:-batch} tcmdp $*" >>"$LOG"; exit "${SWEEP_STATUS:-0}"',
}


def launch(tmp_path: Path, status: int = 0) -> tuple[subprocess.CompletedProcess, list[str]]:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    for name, body in STUBS.items():
        (bin_dir / name).write_text(f"#!{BASH}\n{body}\n")
        (bin_dir / name).chmod(0o755)
    log = tmp_path / "log"
    log.unlink(missing_ok=True)
    env = {
        "PATH": f"{bin_dir}:{os.environ['PATH']}",
        "LOG": str(log),
        "SLURM_JOB_NODELIST": "n[1-3]",
        "SLURM_CPUS_PER_TASK": "8",
        "SWEEP_STATUS": str(status),
    }
    args = [BASH, str(SCRIPT), "paper", "/shared/runs/paper", "--max-retries", "5"]
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)
    return done, log.read_text().splitlines()


def test_the_launcher_is_valid_bash():
    assert subprocess.run([BASH, "-n", str(SCRIPT)], capture_output=True).returncode == 0


def test_the_launcher_starts_the_head_then_the_workers_then_the_sweep_with_address(tmp_path):
    done, log = launch(tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    starts = [line for line in log if " ray start " in line]
    head = "n1 ray start --head --node-ip-address=10.0.0.1 --port=6379 --num-cpus=8 --num-gpus=0"
    assert starts[0].startswith(head)
    workers = sorted(line.split()[0] for line in starts[1:])
    assert workers == ["n2", "n3"]
    assert all("--address=10.0.0.1:6379 --num-cpus=8" in line for line in starts[1:])
    sweep = [line for line in log if " tcmdp " in line]
    assert sweep == ["batch tcmdp sweep paper --out /shared/runs/paper --address 10.0.0.1:6379 --max-retries 5"]
    assert log.index(sweep[0]) > max(log.index(line) for line in starts)


def test_the_launcher_exits_with_the_sweeps_status(tmp_path):
    done, log = launch(tmp_path, status=1)
    assert done.returncode == 1
    assert any(line.startswith("batch ray stop") for line in log)
