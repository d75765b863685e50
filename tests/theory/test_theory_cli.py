import argparse
import csv
import dataclasses
import json
import re

import pytest

from tcmdp.cli import main
from tcmdp.theory.cli import SolveCommand, add_arguments, command_of
from tcmdp.theory.models import PendulumConfig


def solve_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser._subparsers._group_actions[0].choices["solve"]


def test_theory_solve_has_an_option_for_every_field_and_no_default_of_its_own():
    # The dataclasses alone hold the defaults: every option left out parses to None and takes its field's default.
    args = solve_parser().parse_args([])
    names = [f.name for cls in (SolveCommand, PendulumConfig) for f in dataclasses.fields(cls) if f.name != "pendulum"]
    assert {n: getattr(args, n) for n in names} == dict.fromkeys(names)
    assert command_of(args) == SolveCommand()
    given = command_of(solve_parser().parse_args(["--gamma", "0.5", "--n-psi", "3", "--radii", "0.3", "1"]))
    assert given == SolveCommand(pendulum=PendulumConfig(n_psi=3, gamma=0.5), radii=(0.3, 1.0))


def test_theory_solve_help_shows_each_fields_docstring_and_default():
    help_ = " ".join(solve_parser().format_help().split())
    radii = " ".join(map(str, SolveCommand().radii))
    assert f"--radii L [L ...] TC radii L. (default: {radii})" in help_
    assert f"--n-theta N_THETA Angle grid points (a periodic grid). (default: {PendulumConfig().n_theta})" in help_
    assert (
        "--kl-budget KL_BUDGET sa-rect KL budget (largest KL divergence from the nominal rows). (default: 0.05)"
        in help_
    )
    assert "--solver {auto,mpi,pi,vi}" in help_ and "--model {machine,pendulum,river_swim}" in help_


def test_theory_solve_writes_a_consistent_table(tmp_path, capsys):
    out = tmp_path / "solve"
    code = main(
        [
            "theory",
            "solve",
            "--model",
            "river_swim",
            "--gamma",
            "0.9",
            "--n-psi",
            "6",
            "--radii",
            "0",
            "0.2",
            "1",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "psi-rect" in printed and "TC L=0.2" in printed
    rows = {r["formulation"]: r for r in csv.DictReader(open(out / "theory_solve.csv"))}
    assert list(rows) == ["sa-rect L1", "sa-rect KL", "psi-rect", "TC L=0", "TC L=0.2", "TC L=1", "static"]
    value = {k: float(r["value"]) for k, r in rows.items()}
    assert value["sa-rect L1"] <= value["psi-rect"] + 1e-6  # the covering L1 ball holds every P_psi
    assert value["psi-rect"] <= value["TC L=1"] + 1e-6 and value["TC L=1"] <= value["TC L=0.2"] + 1e-6
    assert value["TC L=0.2"] <= value["TC L=0"] + 1e-6 and value["TC L=0"] == pytest.approx(value["static"], abs=2e-6)
    assert all(float(r["error_bound"]) <= 1e-6 for r in rows.values())
    data = json.load(open(out / "theory_solve.json"))
    assert data["args"]["model"] == "river_swim" and len(data["rows"]) == 7
    # The settings solved under, the defaults of the options left out among them.
    assert (data["args"]["radii"], data["args"]["tol"], data["args"]["n_psi"]) == ([0, 0.2, 1], 1e-6, 6)


@pytest.mark.parametrize("tol", ["0", "-1e-6", "inf", "-inf", "nan"])
def test_theory_solve_refuses_a_tolerance_that_guarantees_nothing(capsys, tol):
    err = _refused(["theory", "solve", "--model", "river_swim", f"--tol={tol}"], capsys)
    assert f"--tol must be a finite number > 0, got {float(tol)!r}" in err


@pytest.mark.parametrize("model", ["machine", "river_swim", "pendulum"])
def test_theory_solve_at_gamma_zero_gives_the_best_robust_reward(tmp_path, capsys, model):
    grid = ["--n-theta", "11", "--n-thdot", "11", "--n-torque", "3", "--n-psi", "3"] if model == "pendulum" else []
    argv = ["theory", "solve", "--model", model, "--gamma", "0", *grid, "--out", str(tmp_path)]
    assert main(argv) == 0
    rows = list(csv.DictReader(open(tmp_path / "theory_solve.csv")))
    assert len(rows) >= 7 and all(float(r["error_bound"]) == 0 and int(r["backups"]) == 1 for r in rows)


def test_theory_solve_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        main(["theory", "solve", "--model", "river_swim", "--l1-budget", "wide"])
    assert "--l1-budget must be a number or 'covering'" in capsys.readouterr().err


def test_theory_solve_notes_a_radius_below_the_grid_spacing(capsys):
    # 6 points per dimension: spacing 0.2 in normalised units, so L = 0.1 cannot move psi; L = 0.2 can.
    assert (
        main(["theory", "solve", "--model", "river_swim", "--gamma", "0.9", "--n-psi", "6", "--radii", "0.1", "0.2"])
        == 0
    )
    printed = capsys.readouterr().out
    assert "note: TC L=0.1 is below the psi grid's spacing" in printed
    assert "TC L=0.2 is below" not in printed


def _refused(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def test_theory_solve_refuses_a_tolerance_float64_cannot_certify_before_solving(capsys):
    err = _refused(["theory", "solve", "--model", "river_swim", "--gamma", "0.99", "--tol", "1e-12"], capsys)
    assert "--tol for sa-rect L1: tol=1e-12 is below what float64 can certify" in err and "use tol >= " in err


def test_theory_solve_refuses_a_model_larger_than_memory_before_building_it(monkeypatch, capsys):
    import tcmdp.memory as mdp_module

    err = _refused(["theory", "solve", "--n-theta", "2001", "--n-thdot", "2001", "--n-psi", "51"], capsys)
    assert re.search(r"needs about [0-9.]+ GiB \(estimate\), but only", err)
    monkeypatch.setattr(mdp_module, "available_memory", lambda: 2**30)
    err = _refused(["theory", "solve", "--n-theta", "301", "--n-thdot", "301", "--n-psi", "21"], capsys)
    assert "301x301x9 with a (21, 21) psi grid needs about" in err


def test_theory_solve_refuses_s_timing_at_the_default_size_with_an_estimate(capsys):
    err = _refused(["theory", "solve", "--timing", "s", "--max-seconds", "60"], capsys)
    assert re.search(r"--timing s would take at least \d+ s here \(203401 matrix games", err)


@pytest.mark.parametrize(
    "flag, value, message",
    [("--l1-budget", "wide", "--l1-budget must be a number"), ("--radii", "-1", "--radii must be finite and >= 0")],
)
def test_theory_solve_option_errors_come_before_any_model_is_built(monkeypatch, capsys, flag, value, message):
    import tcmdp.theory.cli as cli

    monkeypatch.setattr(cli, "build_model", lambda args: pytest.fail("the model was built"))
    assert message in _refused(["theory", "solve", "--model", "river_swim", flag, value], capsys)
