"""Any policy under the three protocols: the Python API, a Stable-Baselines3 model, the same numbers from the CLI."""

import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from test_evaluation import one_episode, pd_policy

from tcmdp.cli import main as cli_main
from tcmdp.deep.evaluation.api import ProtocolSettings, check_policy, evaluate_policy
from tcmdp.deep.evaluation.planning import PlanningConfig
from tcmdp.deep.evaluation.sb3 import load_sb3_policy, sb3_algorithm, sb3_policy
from tcmdp.deep.evaluation.tc_worst import AdversaryConfig

TINY = ProtocolSettings(
    grid_size=2,
    episodes=1,
    n_envs=4,
    horizon=20,
    fixed_episodes=1,
    adversary=AdversaryConfig(steps=40, eval_episodes=1, planning=PlanningConfig(horizon=1, samples=0)),
)
TINY_ARGS = "--grid-size 2 --episodes 1 --n-envs 4 --horizon 20 --fixed-episodes 1"
TINY_ARGS += " --adversary-steps 40 --adversary-episodes 1 --planning-horizon 1 --planning-samples 0"


@pytest.fixture(scope="module")
def sb3_model(tmp_path_factory):
    """An SB3 TD3 trained briefly on the registered env with domain randomisation (psi ~ U(Psi) per episode)."""
    import torch
    from stable_baselines3 import TD3

    torch.set_num_threads(1)
    env = gym.make("tcmdp/Pendulum-v1", psi0="uniform")
    model = TD3("MlpPolicy", env, learning_starts=50, batch_size=32, seed=0, policy_kwargs={"net_arch": [16, 16]})
    model.learn(100)
    path = tmp_path_factory.mktemp("sb3") / "td3_pendulum.zip"
    model.save(path)
    return model, path


def _numbers(results: dict) -> dict:
    """Every result's numbers, without the settings (which name the policy differently)."""
    return {
        "static": (results["static"]["worst"], results["static"]["average"], results["static"]["worst_psi"]),
        "fixed": {k: v["mean"] for k, v in results["fixed"]["schedules"].items()},
        "tc-worst": (results["tc-worst"]["returns"], results["tc-worst"]["curve"]),
    }


@pytest.mark.slow
def test_an_sb3_model_gets_the_same_numbers_through_the_api_and_the_cli(sb3_model, tmp_path):
    model, path = sb3_model
    api = evaluate_policy(sb3_policy(model), "Pendulum-v1", tmp_path / "api", sizes=TINY, progress=False)
    assert set(api) == {"static", "fixed", "tc-worst"}
    assert len(api["fixed"]["schedules"]) == 5
    argv = ["evaluate", "--policy", f"sb3:{path}", "--trust-sb3-pickle", "--env", "Pendulum-v1"]
    argv += ["--out", str(tmp_path / "cli")]
    assert cli_main([*argv, *TINY_ARGS.split()]) == 0
    cli = {
        "static": json.loads((tmp_path / "cli" / "static.json").read_text()),
        "fixed": json.loads((tmp_path / "cli" / "fixed.json").read_text()),
        "tc-worst": json.loads((tmp_path / "cli" / "tc_worst.json").read_text()),
    }
    assert _numbers(cli) == _numbers(api)
    assert cli["static"]["settings"]["agent"].startswith("sb3:td3_pendulum.zip:")
    # The numbers are the policy's: a zero policy scores otherwise on the same grid.
    zero = evaluate_policy(
        lambda o: np.zeros((len(o), 1)), "Pendulum-v1", tmp_path / "zero", protocols="static", sizes=TINY
    )
    assert zero["static"]["average"] != api["static"]["average"]


def test_static_protocol_of_a_callable_is_its_episodes_one_at_a_time(tmp_path):
    # Any callable: the grid's mean returns are those of make_env episodes run one by one at each psi.
    out = evaluate_policy(pd_policy, "Pendulum-v1", tmp_path, protocols="static", sizes=TINY, progress=False)
    result = out["static"]
    assert len(result["psi"]) == 4
    for j, psi in enumerate(result["psi"]):
        assert one_episode(psi, j, 200) == pytest.approx(result["point_means"][j], rel=1e-9)
    assert result["worst"] == min(result["point_means"])


def test_sb3_algorithm_is_read_from_the_saved_file(sb3_model, tmp_path):
    model, path = sb3_model
    assert sb3_algorithm(path) == "TD3"
    with pytest.raises(ValueError, match="cloudpickle, which runs any code the file holds; pass --trust-sb3-pickle"):
        load_sb3_policy(path)  # nothing is read without the trust
    policy, loaded = load_sb3_policy(path, trust_pickle=True)
    obs = np.random.default_rng(0).normal(size=(6, 3)).astype(np.float32)
    np.testing.assert_array_equal(policy(obs), sb3_policy(model)(obs))
    np.testing.assert_array_equal(policy(obs[:1]), policy(obs)[:1])
    bad = tmp_path / "not_sb3.zip"
    with zipfile.ZipFile(bad, "w") as archive:
        archive.writestr("data", json.dumps({"policy_class": {"__module__": "mylib.policies"}}))
    with pytest.raises(ValueError, match="not from stable_baselines3"):
        load_sb3_policy(bad, trust_pickle=True)
    (tmp_path / "junk.zip").write_text("junk")
    with pytest.raises(ValueError, match="is not a model saved by Stable-Baselines3"):
        load_sb3_policy(tmp_path / "junk.zip", trust_pickle=True)


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        (lambda o: np.zeros((len(o), 2)), r"policy must map observations \(2, 3\) to finite actions \(2, 1\)"),
        (lambda o: np.full((len(o), 1), np.nan), "finite actions"),
        (lambda o: o @ np.ones((4, 1)), "policy failed on a batch of observations of shape"),
    ],
)
def test_a_policy_of_the_wrong_shape_is_refused_before_any_protocol_runs(policy, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        check_policy(policy, "Pendulum-v1", "vanilla")
    with pytest.raises(ValueError, match=message):
        evaluate_policy(policy, "Pendulum-v1", tmp_path, sizes=TINY)
    assert not tmp_path.joinpath("static.partial.json").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--policy", "sb3:/nowhere.zip", "--env", "Pendulum-v1"], "--policy sb3:/nowhere.zip: no such file"),
        (["--policy", "torch:/x.pt", "--env", "Pendulum-v1"], "--policy must be KIND:PATH with KIND in ['sb3']"),
        (["--policy", "sb3:/x.zip"], "--policy needs --env, one of"),
        (["--policy", "sb3:/x.zip", "--env", "hopper"], "--policy needs --env"),
        ([], "give a 'tcmdp train' run directory, or --policy"),
        (["runs/x", "--env", "Hopper-v5"], "--env goes with --policy"),
    ],
)
def test_evaluate_cli_bad_policy_input_is_a_clean_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["evaluate", *argv])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_an_sb3_policy_without_the_extra_names_it(tmp_path, monkeypatch):
    import importlib.util

    from tcmdp.deep.evaluation.sb3 import load_sb3_policy
    from tcmdp.extras import MissingExtraError

    model = tmp_path / "model.zip"
    model.write_bytes(b"PK")
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "stable_baselines3" else real(name, *a)
    )
    with pytest.raises(
        MissingExtraError, match=r"--policy sb3:\.\.\. needs the 'sb3' extra .*pip install 'tcmdp\[sb3\]'"
    ):
        load_sb3_policy(model, trust_pickle=True)
