"""One-line messages that name what is wrong, where they used to mislead: a seed too large for torch, a radius
(training's or the evaluation adversary's) that voids the time constraint, an output path that is a dangling
link or a link loop."""

from __future__ import annotations

import pytest
from tiny_runs import tiny_config, trained

from tcmdp.cli import main
from tcmdp.deep.evaluation.api import ProtocolSettings, check_sizes_for, evaluate_policy
from tcmdp.deep.train import TrainConfig


def _refused(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code in (1, 2) and "Traceback" not in err and err.count("\n") == 1
    return err


@pytest.mark.parametrize("seed", [2**63, 2**70, -1])
def test_a_seed_outside_what_torch_takes_names_the_option(tmp_path, capsys, seed):
    err = _refused(["train", "--env", "Pendulum-v1", "--seed", str(seed), "--out", str(tmp_path / "r")], capsys)
    assert f"seed must be an integer in [0, 2**63), got {seed}" in err
    assert not (tmp_path / "r").exists()


def test_the_largest_seed_is_taken():
    assert TrainConfig(env="Pendulum-v1", seed=2**63 - 1).seed == 2**63 - 1


@pytest.mark.parametrize(
    ("radius", "units", "most"),
    [("1e300", "normalized", "1 normalized"), ("2", "raw", "1.5 raw"), ("1.01", "normalized", "1 normalized")],
)
def test_a_radius_that_crosses_psi_in_one_step_is_refused_for_tc_methods(tmp_path, capsys, radius, units, most):
    argv = ["train", "--env", "Pendulum-v1", "--method", "TC-M2TD3", "--radius", radius, "--radius-units", units]
    err = _refused([*argv, "--out", str(tmp_path / "r")], capsys)
    assert "lets nature cross all of Pendulum-v1's Psi in one step: the time constraint is void" in err
    assert f"give at most {most}" in err


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("messages") / "run"
    trained(out, tiny_config(), until=150)
    return out


@pytest.mark.parametrize(
    ("radius", "units", "most"),
    [("1e300", "normalized", "1 normalized"), ("2", "raw", "1.5 raw"), ("1.01", "normalized", "1 normalized")],
)
def test_an_adversary_radius_that_crosses_psi_in_one_step_is_refused(run, capsys, radius, units, most):
    argv = ["evaluate", str(run), "--adversary-radius", radius, "--adversary-units", units]
    err = _refused(argv, capsys)
    assert f"adversary_radius {float(radius):g} {units} lets nature cross all of Pendulum-v1's Psi in one step" in err
    assert f"the time constraint is void; give at most {most}" in err
    assert not (run / "eval").exists()


def test_evaluate_policy_refuses_such_an_adversary_radius_before_any_work(tmp_path):
    sizes = ProtocolSettings.from_flat({"adversary_radius": 1.5})
    with pytest.raises(ValueError, match="adversary_radius 1.5 normalized lets nature cross all of Pendulum-v1's"):
        evaluate_policy(lambda obs: obs[:, :1] * 0, "Pendulum-v1", tmp_path / "out", sizes=sizes, progress=False)
    assert not (tmp_path / "out").exists()


def test_an_adversary_radius_of_the_whole_box_is_taken():
    check_sizes_for(ProtocolSettings.from_flat({"adversary_radius": 1.0}), "Pendulum-v1")


def test_a_radius_of_the_whole_box_and_any_radius_of_a_non_tc_method_are_taken():
    assert TrainConfig(env="Pendulum-v1", method="TC-M2TD3", radius=1.0).radius == 1.0
    assert TrainConfig(env="Pendulum-v1", method="RARL", radius=1e300).radius == 1e300


def test_an_output_path_in_a_link_loop_or_dangling_says_so(tmp_path, capsys):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere" / "x")
    err = _refused(["train", "--env", "Pendulum-v1", "--out", str(tmp_path / "a")], capsys)
    assert f"{tmp_path / 'a'}: is a symbolic link in a loop, not a directory" in err
    err = _refused(["train", "--env", "Pendulum-v1", "--out", str(tmp_path / "dangling")], capsys)
    assert f"{tmp_path / 'dangling'}: is a symbolic link to nothing, not a directory" in err
