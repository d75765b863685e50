"""Bad values of the command lines' options are refused in one line naming the option (or its field) and the
value, before anything is written, where they used to be taken (an infinite step size, a negative noise, a
probability of 2, an empty method read as the default) or to end in a library's traceback (a hidden size beyond
the memory, more threads than can start)."""

from __future__ import annotations

import os

import pytest
from tiny_runs import tiny_config, trained

from tcmdp.cli import main
from tcmdp.deep.agents import TD3Config
from tcmdp.deep.train.checkpoint import agent_file


def refused(argv, capsys, code=2) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == code and "Traceback" not in err and err.count("\n") == 1, err
    return err


TRAIN = {
    "--learning-rate inf": "learning_rate must be finite, got inf",
    "--tau 2": "tau must be in (0, 1] (the target's share of the online weights), got 2.0",
    "--policy-noise -1": "policy_noise must be finite and >= 0, got -1.0",
    "--policy-noise nan": "policy_noise must be finite and >= 0, got nan",
    "--exploration-noise inf": "exploration_noise must be finite and >= 0, got inf",
    "--noise-clip -1": "noise_clip must be finite and >= 0, got -1.0",
    "--omega-std-rate -0.5": "omega_std_rate must be finite and >= 0, got -0.5",
    "--minimum-prob 2": "minimum_prob must be in [0, 1) (a selection probability), got 2.0",
    "--minimum-prob nan": "minimum_prob must be in [0, 1) (a selection probability), got nan",
    "--hidden 100000000": "hidden=100000000 needs about",
    "--method=": "method must be one of ['TD3',",
    "--threads 100000": f"--threads must be in [1, {os.cpu_count()}] (this machine's cores), got 100000",
}


@pytest.mark.parametrize("option", list(TRAIN))
def test_train_refuses_a_bad_value_naming_it(tmp_path, capsys, option):
    argv = ["train", "--env", "Pendulum-v1", "--steps", "300", "--learning-starts", "100", *option.split(" ")]
    err = refused([*argv, "--out", str(tmp_path / "run"), "--no-progress"], capsys)
    assert err.startswith("tcmdp train: error: ") and TRAIN[option] in err
    assert not (tmp_path / "run" / "config.json").exists()


def test_the_edges_of_the_ranges_are_taken():
    cfg = TD3Config(tau=1.0, policy_noise=0.0, exploration_noise=0.0, noise_clip=0.0, minimum_prob=0.0)
    assert cfg.tau == 1.0 and cfg.minimum_prob == 0.0


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bad-values") / "run"
    trained(out, tiny_config(), until=150)
    return out


EVALUATE = {
    "--adversary-tolerance inf": "adversary_tolerance must be finite and >= 0, got inf",
    "--fixed-radius 1.5": "fixed_radius 1.5 normalized lets nature cross all of Pendulum-v1's Psi in one step",
    "--adversary-start-grid 100000": "adversary_start_grid 100000: a 100000x100000 grid of 2-D psi needs about",
    "--step -1": "step must be a training step (an integer >= 0), got -1",
    # It was blamed on the run's config.json, which says nothing of the device evaluate runs on.
    "--device gpu": "error: device must be 'cpu' or 'cuda[:N]', got 'gpu'",
}


@pytest.mark.parametrize("option", list(EVALUATE))
def test_evaluate_refuses_a_bad_value_naming_it(run, capsys, option):
    err = refused(["evaluate", str(run), "--protocol", "static", "--grid-size", "2", *option.split(" ")], capsys)
    assert err.startswith("tcmdp evaluate: error: ") and EVALUATE[option] in err
    assert "config.json" not in err and not (run / "eval" / "static.json").exists()


def test_step_zero_is_a_step_like_any_other(run):
    with pytest.raises(ValueError, match=r"has no agent file 'agent-000000000\.pt' \(step=0\)"):
        agent_file(run, 0)


OTHERS = {
    "report --bootstrap 0": ("RUN --out OUT", "bootstrap must be a positive integer (resamples), got 0"),
    "report --bootstrap -1": ("RUN --out OUT", "bootstrap must be a positive integer (resamples), got -1"),
    "report --bootstrap 100000000000000": ("RUN --out OUT", "bootstrap=100000000000000 needs about"),
    "schedules --seed -1": ("--out OUT", "--seed must be >= 0, got -1"),
    "schedules --horizon 1000000000000": ("--out OUT", "--horizon 1000000000000 of 7 schedules needs about"),
    "schedules --radius 1e300": ("--out OUT", "--radius 1e+300 normalized lets nature cross all of Pendulum-v1's"),
    "theory solve --model river_swim --radii inf": ("--out OUT", "--radii must be finite and >= 0, got inf"),
    "sweep demo --connect-timeout inf": ("--out OUT", "connect_timeout must be a finite number of seconds > 0"),
    "sweep demo --device gpu": ("--out OUT", "device must be 'cpu' or 'cuda[:N]', got 'gpu'"),
    "sweep demo --seeds 99": ("--out OUT", "error: --seeds '99' leave no run of spec 'demo'"),
}


@pytest.mark.parametrize("command", list(OTHERS))
def test_other_commands_refuse_a_bad_value_naming_it(run, tmp_path, capsys, command):
    rest, message = OTHERS[command]
    where = {"RUN": str(run), "OUT": str(tmp_path / "out")}
    err = refused([*command.split(" "), *(where.get(a, a) for a in rest.split(" "))], capsys)
    assert err.startswith(f"tcmdp {command.split(' ')[0]}: error: ") and message in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["schedules", "--out", ""],
        ["report", "RUN", "--out", ""],
        ["evaluate", ""],
        ["train", "--env", "Pendulum-v1", "--out", ""],
        ["theory", "solve", "--out", ""],
    ],
)
def test_an_empty_path_is_refused_not_read_as_the_working_directory(run, tmp_path, capsys, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main([str(run) if a == "RUN" else a for a in argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "Traceback" not in err
    assert err.splitlines()[-1].endswith(": an empty path names no file or directory")
    assert list(tmp_path.iterdir()) == []
