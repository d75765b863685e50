"""Shared test settings: one thread per xdist worker, hypothesis without per-example deadlines (the 2-core CI
machine is shared and timings vary), and a fixed derandomised profile so property tests are reproducible."""

import os

import pytest
from hypothesis import settings

if os.environ.get("PYTEST_XDIST_WORKER"):
    # `make test` runs two workers on the two cores: one torch/BLAS thread each, or they oversubscribe the cores.
    os.environ.setdefault("OMP_NUM_THREADS", "1")

settings.register_profile("tcmdp", deadline=None, derandomize=True, print_blob=True)
settings.load_profile("tcmdp")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--device",
        default="cpu",
        help="the torch device of the tests that take the `device` fixture (benchmarks/device_check.sh: cuda)",
    )


@pytest.fixture(scope="session")
def device(request: pytest.FixtureRequest) -> str:
    """The device of ``--device`` (default ``cpu``). A device that is asked for and missing fails the tests that
    take it, rather than skipping them: a GPU check that ran on no GPU must not pass."""
    import torch

    name = request.config.getoption("--device")
    if name.startswith("cuda") and not torch.cuda.is_available():
        pytest.fail(f"--device {name} was asked for, but this torch build sees no CUDA device")
    return name


@pytest.fixture(scope="session")
def learning_seed() -> int:
    """The seed of a learning test (``floatpath``-marked, asserting what training reaches): 0, or the value of
    ``TCMDP_LEARNING_SEED``. ``benchmarks/learning_seeds.py`` runs every learning test under seeds 0-9 and each
    float path, and each must pass for all of them at its margin: no test relies on a chosen seed."""
    return int(os.environ.get("TCMDP_LEARNING_SEED", "0"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # A test that takes learning_seed is a learning test: it is tabled over seeds (marker learning) and rerun on
    # the other float paths (marker floatpath), without a mark of its own to forget.
    for item in items:
        if "learning_seed" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.learning)
            item.add_marker(pytest.mark.floatpath)
