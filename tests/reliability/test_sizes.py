"""Sizes are bounded before they are allocated: a grid, a dense model or a static protocol's result that would
not fit in the memory this process may take (the system's available memory, or the room left under its
address-space limit) is refused with its estimate, the limit and what to lower; nothing is allocated first."""

from __future__ import annotations

import re
import resource
import subprocess
import sys

import pytest

from tcmdp import param_space
from tcmdp.cli import main
from tcmdp.memory import available_memory, require_memory


def _refused(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "Traceback" not in err
    return err


ESTIMATE = r"needs about [0-9.e+]+ GiB \(estimate\), but only [0-9.]+ GiB of memory is available to this process"


@pytest.mark.parametrize(
    ("argv", "what"),
    [
        (["--model", "river_swim", "--n-psi", "1000000000"], "river swim with 1000000000 psi points (a dense kernel"),
        (["--model", "machine", "--n-psi", "200000"], "machine replacement on a (200000, 200000) psi grid"),
    ],
)
def test_theory_solve_refuses_a_dense_model_too_large_for_memory(tmp_path, capsys, argv, what):
    err = _refused(["theory", "solve", *argv, "--out", str(tmp_path / "t")], capsys)
    assert what in err and re.search(ESTIMATE, err) and err.rstrip().endswith("use a coarser grid")
    assert not (tmp_path / "t").exists()


def test_the_static_protocol_refuses_a_grid_whose_result_would_not_fit(tmp_path, capsys):
    from tiny_runs import tiny_config, trained

    trained(tmp_path / "run", tiny_config(), until=150)
    err = _refused(["evaluate", str(tmp_path / "run"), "--protocol", "static", "--grid-size", "100000"], capsys)
    assert "the static protocol's 100000^2 grid x 5 episodes" in err and re.search(ESTIMATE, err)
    assert err.rstrip().endswith("lower --grid-size or --episodes")
    assert not (tmp_path / "run" / "eval" / "static.json").exists()


def test_a_psi_grid_too_large_is_refused_before_it_is_built():
    with pytest.raises(ValueError, match=r"a 100000x100000x100000 grid of 3-D psi needs about"):
        param_space("Hopper-v5").grid(100_000)


def test_an_estimate_within_memory_passes():
    require_memory(1024, "a kilobyte")
    assert available_memory() is None or available_memory() > 1024


def test_the_address_space_limit_is_the_limit_when_it_is_lower():
    # A child process under `ulimit -v` of 2 GiB: the room left under it, not the machine's memory, is what
    # an allocation may take.
    limit = 2 * 2**30

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    code = "from tcmdp.memory import available_memory; print(available_memory())"
    out = subprocess.run([sys.executable, "-c", code], preexec_fn=cap, capture_output=True, text=True, check=True)
    assert 0 < int(out.stdout) < limit
