"""``tcmdp evaluate`` refuses bad options before any work, and one evaluator at a time writes a run's eval/."""

import pytest
from test_evaluation import eval_args, tiny_run

from tcmdp.cli import main as cli_main
from tcmdp.deep.evaluation.api import evaluate_run
from tcmdp.io import RunLock, RunLocked


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return tiny_run(tmp_path_factory.mktemp("eval") / "run")


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (["--adversary-radius", "-1"], "adversary_radius must be finite and >= 0, got -1.0"),
        (["--fixed-radius", "nan"], "fixed_radius: radius must be finite and >= 0"),
        (["--horizon", "1"], "horizon must be >= 2"),
        (["--seed", "-3"], "seed must be an integer in [0, 2**63), got -3"),
        (["--seed", str(2**70)], f"seed must be an integer in [0, 2**63), got {2**70}"),
    ],
)
def test_evaluate_option_errors_come_before_any_work(run, bad, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["evaluate", str(run), "--protocol", "static", *bad])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (run / "eval" / "static.json").exists() and not (run / "eval" / "static.partial.json").exists()


def test_two_evaluations_of_one_run_exclude_each_other(run):
    with RunLock(run / "eval", "tcmdp evaluate"):
        with pytest.raises(RunLocked, match=r"locked by PID \d+ \(tcmdp evaluate\)"):
            evaluate_run(*eval_args(run, protocol="static"), progress=False)
    assert not (run / "eval" / "static.json").exists()
    with RunLock(run, "tcmdp train"):  # a training process beside it does not stop an evaluation
        evaluate_run(*eval_args(run, protocol="static"), progress=False)
    assert (run / "eval" / "static.json").is_file()
