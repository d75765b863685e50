"""Shared test settings: one thread per xdist worker, hypothesis without per-example deadlines (the 2-core CI
machine is shared and timings vary), and a fixed derandomised profile so property tests are reproducible."""

import os

from hypothesis import settings

if os.environ.get("PYTEST_XDIST_WORKER"):
    # `make test` runs two workers on the two cores: one torch/BLAS thread each, or they oversubscribe the cores.
    os.environ.setdefault("OMP_NUM_THREADS", "1")

settings.register_profile("tcmdp", deadline=None, derandomize=True, print_blob=True)
settings.load_profile("tcmdp")
