"""The CPU float code paths the learning and numeric torch tests (marker ``floatpath``) must pass on.

torch picks its vectorised kernels (ATen's) by the instruction set it finds, and its matrix products run in MKL,
which picks its own; an Intel Xeon takes the AVX-512 paths, an AMD EPYC the AVX2 ones. Each path here is the
environment that selects it on this machine:

- ``native``: what torch and MKL pick on this CPU;
- ``default``: ATen's generic kernels;
- ``avx2``: an AMD EPYC's paths, ATen, oneDNN and MKL capped at AVX2 (ATen's cap alone leaves a network's
  matrix products, which are MKL's, on AVX-512).

Run as a script (``make test`` does, after the whole suite), it reruns the ``floatpath`` tests under every path but
the native one and exits non-zero at the first failure. ``benchmarks/learning_seeds.py`` runs the learning tests
under every path.
"""

from __future__ import annotations

import os
import subprocess
import sys

PATHS: dict[str, dict[str, str]] = {
    "native": {},
    "default": {"ATEN_CPU_CAPABILITY": "default"},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"},
}


def main() -> int:
    for name, env in PATHS.items():
        if not env:
            continue
        print(f"floatpath tests on the {name} path: {' '.join(f'{k}={v}' for k, v in env.items())}", flush=True)
        cmd = [sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "loadfile", "-m", "floatpath"]
        code = subprocess.run(cmd, env={**os.environ, **env}).returncode
        if code != 0:
            return code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
