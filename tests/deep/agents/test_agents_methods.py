"""The twelve methods: each trains on Pendulum-v1 and Hopper-v5 and leaves a checkpoint that loads and acts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tcmdp import Ball
from tcmdp.deep.agents import METHODS, resolve_method
from tcmdp.deep.envs import make_env
from tcmdp.deep.train import TrainConfig, load_agent
from tests.agents_helpers import tiny_config, train


def test_twelve_methods_listed_once_with_their_game():
    assert len(METHODS) == 12
    assert {m.nature for m in METHODS.values()} == {"none", "rarl", "tc"}
    assert [n for n, m in METHODS.items() if m.nature == "tc"] == [
        "TC-RARL",
        "Stacked-TC-RARL",
        "Oracle-TC-RARL",
        "TC-M2TD3",
        "Stacked-TC-M2TD3",
        "Oracle-TC-M2TD3",
    ]
    assert METHODS["TD3"].psi0 == "nominal" and METHODS["DR"].psi0 == "uniform"
    assert METHODS["Oracle-RARL"].variant == "oracle" and METHODS["M2TD3"].batch_size == 100


def test_resolve_method_variants_and_errors():
    assert resolve_method("TC-M2TD3", "stacked").name == "Stacked-TC-M2TD3"
    assert resolve_method("TC-RARL", "vanilla").name == "TC-RARL"
    assert resolve_method("Oracle-RARL", "oracle").name == "Oracle-RARL"
    with pytest.raises(ValueError, match=r"method must be one of .*'TD3'.*'Oracle-TC-M2TD3'.*got 'SAC'"):
        resolve_method("SAC")
    with pytest.raises(ValueError, match=r"variant must be one of \['vanilla', 'stacked', 'oracle'\], got 'x'"):
        resolve_method("TC-RARL", "x")
    with pytest.raises(ValueError, match="method 'TD3' has variant 'vanilla', got variant='oracle'"):
        resolve_method("TD3", "oracle")


def test_method_names_match_in_any_case_and_the_config_keeps_the_registry_spelling():
    assert resolve_method("td3") is METHODS["TD3"]
    assert resolve_method("tc-m2td3", "oracle") is METHODS["Oracle-TC-M2TD3"]
    assert resolve_method("STACKED-tc-rarl") is METHODS["Stacked-TC-RARL"]
    assert tiny_config(method="oracle-rarl").method == "Oracle-RARL"
    with pytest.raises(ValueError, match=r"method must be one of \['TD3', 'DR', .*\(any letter case\), got 'td4'"):
        resolve_method("td4")
    with pytest.raises(ValueError, match="got 3"):
        resolve_method(3)


def test_the_report_gives_every_method_one_row_oracle_methods_first():
    from tcmdp.deep.report.tables import ORACLE_ROWS, OTHER_ROWS

    rows = ORACLE_ROWS + OTHER_ROWS
    assert sorted(rows) == sorted(METHODS)
    assert {METHODS[name].variant for name in ORACLE_ROWS} == {"oracle"}
    assert "oracle" not in {METHODS[name].variant for name in OTHER_ROWS}


@pytest.mark.parametrize("name", list(METHODS))
def test_method_names_match_in_any_case(name):
    for typed in (name, name.lower(), name.upper(), name.swapcase()):
        assert resolve_method(typed) is METHODS[name]


@pytest.mark.parametrize("env", ["Pendulum-v1", "Hopper-v5"])
@pytest.mark.parametrize("method", list(METHODS))
def test_every_method_trains_and_its_checkpoint_acts(tmp_path, env, method):
    trainer = train(tiny_config(env, method, steps=250), tmp_path)
    assert trainer.step == 250 and trainer.buffer.size == 250 and trainer.updates == 150
    spec = METHODS[method]
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 and rows[0].startswith("step,episodes,sps,return_mean")
    assert json.loads((tmp_path / "config.json").read_text())["method"] == method
    assert (tmp_path / "agents" / "agent-000000150.pt").exists()
    # What the buffer holds is the game of the method.
    b = trainer.buffer
    psi, psi_next = (b.storage[:250, b.slices[k]].numpy() for k in ("psi", "psi_next"))
    space = trainer.info.space
    du = np.abs(space.normalize(psi_next) - space.normalize(psi)).max()
    if spec.nature == "none":
        assert du == 0.0  # psi fixed within every episode
    elif spec.nature == "tc":
        assert 0 < du <= 0.1 + 1e-5  # nature moved psi, by at most L
    else:
        assert du > 0.1  # RARL nature jumps
    if method == "TD3":
        np.testing.assert_allclose(psi, np.broadcast_to(space.nominal, psi.shape), rtol=1e-6)
    agent, env_ = load_agent(tmp_path)
    obs, _ = env_.reset(seed=3)
    a = agent.policy(obs)
    np.testing.assert_array_equal(a, trainer.agent.policy(obs))
    assert a.shape == env_.get_wrapper_attr("agent_action_space").shape
    assert np.all(np.abs(a) <= env_.get_wrapper_attr("agent_action_space").high)
    action = agent.act(obs, np.full(space.d, 0.5, np.float32))
    step_action = action if agent.adversarial else action[0]
    env_.step(step_action)  # the env accepts what the agent plays


def test_truncation_is_not_termination(tmp_path):
    # Pendulum never terminates: with 50-step episodes every stored transition keeps not_done = 1.
    trainer = train(tiny_config(max_episode_steps=50, steps=200), tmp_path)
    assert trainer.episodes == 4
    assert np.all(trainer.buffer.storage[:200, trainer.buffer.slices["not_done"]].numpy() == 1.0)


@pytest.mark.parametrize(("units", "per_step"), [("normalized", 0.02), ("raw", 0.02 / 1.5)])
def test_radius_reaches_the_tc_game(tmp_path, units, per_step):
    # Pendulum-v1's mass and length span 1.5: a raw radius of 0.02 is 0.0133 of their range per step.
    trainer = train(tiny_config(method="TC-M2TD3", radius=0.02, radius_units=units, steps=150), tmp_path)
    assert trainer.info.ball == Ball(0.02, units=units)
    assert trainer.info.space is make_env("Pendulum-v1").get_wrapper_attr("param_space")
    b, space = trainer.buffer, trainer.info.space
    psi, psi_next = (b.storage[:150, b.slices[k]].numpy() for k in ("psi", "psi_next"))
    assert 0.75 * per_step < np.abs(space.normalize(psi_next) - space.normalize(psi)).max() <= per_step + 1e-5


def test_old_configs_without_radius_units_read_as_normalised(tmp_path):
    cfg = TrainConfig(method="TC-RARL", radius=0.001, radius_units="raw")
    assert cfg.ball() == Ball(0.001, units="raw")
    saved = {k: v for k, v in cfg.to_json().items() if k != "radius_units"}
    (tmp_path / "config.json").write_text(json.dumps({**saved, "radius": 0.05}))
    assert TrainConfig.from_json(tmp_path / "config.json").ball() == Ball(0.05, units="normalized")
    with pytest.raises(ValueError, match="units must be one of"):
        TrainConfig(method="TC-RARL", radius_units="metres")
