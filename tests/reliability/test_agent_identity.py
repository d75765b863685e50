"""An agent file says what it is an agent of (method, family, env): a run whose ``config.json`` was edited to
name another method or env is refused by ``load_agent``, ``tcmdp evaluate`` and ``tcmdp report``, naming the
file, the key and both values, instead of its results being filed under a method the weights never were. Files
written before agent files carried this are taken to be what the config says."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from tiny_runs import tiny_config, trained

from tcmdp.cli import main
from tcmdp.deep.train.checkpoint import (
    IDENTITY,
    agent_file,
    load_agent,
    read_sealed,
    write_actor_file,
)
from tcmdp.io import atomic_write_sealed


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("identity") / "run"
    trained(out, tiny_config(), until=150)
    return out


@pytest.fixture(scope="module")
def evaluated(run, tmp_path_factory):
    """The run with a static result of its agent, which the report reads."""
    out = tmp_path_factory.mktemp("identity-evaluated") / "run"
    shutil.copytree(run, out)
    assert main(["evaluate", str(out), "--protocol", "static", "--grid-size", "2", "--episodes", "1"]) == 0
    return out


def _copy(run, tmp_path, **edits):
    out = tmp_path / "run"
    shutil.copytree(run, out)
    config = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**config, **edits}))
    return out


def test_an_agent_file_records_its_method_family_and_env(run):
    state = read_sealed(agent_file(run), "cpu")
    assert state[IDENTITY] == {"method": "TD3", "family": "td3", "env": "Pendulum-v1"}


def test_an_actor_file_keeps_the_identity(run, tmp_path):
    dest = tmp_path / "agent-000000150.pt"
    write_actor_file(agent_file(run), dest)
    assert read_sealed(dest, "cpu")[IDENTITY]["method"] == "TD3"


# DR has the networks of TD3: without the identity nothing would tell the two apart.
EDITS = {
    "method DR": ({"method": "DR"}, "method 'TD3' in the agent file, 'DR' in"),
    "method M2TD3": ({"method": "M2TD3"}, "method 'TD3' in the agent file, 'M2TD3' in"),
    "env Hopper-v5": ({"env": "Hopper-v5"}, "env 'Pendulum-v1' in the agent file, 'Hopper-v5' in"),
}


@pytest.mark.parametrize("edit", list(EDITS))
def test_load_agent_refuses_a_config_edited_to_another_method(run, tmp_path, edit):
    edits, message = EDITS[edit]
    out = _copy(run, tmp_path, **edits)
    with pytest.raises(ValueError, match="in the agent file") as exc:
        load_agent(out)
    assert str(exc.value).startswith(f"{agent_file(out)}: {message} {out / 'config.json'}")


@pytest.mark.parametrize("edit", list(EDITS))
def test_evaluate_refuses_a_config_edited_to_another_method(run, tmp_path, capsys, edit):
    edits, message = EDITS[edit]
    out = _copy(run, tmp_path, **edits)
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", str(out), "--protocol", "static", "--grid-size", "2", "--episodes", "1"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "Traceback" not in err and err.count("\n") == 1
    assert f"{agent_file(out)}: {message} {out / 'config.json'}" in err
    assert not (out / "eval" / "static.json").exists()


def test_report_refuses_a_config_edited_to_another_method(evaluated, tmp_path, capsys):
    out = _copy(evaluated, tmp_path, method="DR")
    with pytest.raises(SystemExit) as exc:
        main(["report", str(out), "--out", str(tmp_path / "report"), "--no-figures", "--bootstrap", "100"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "Traceback" not in err and err.count("\n") == 1
    assert f"{agent_file(out)}: method 'TD3' in the agent file, 'DR' in {out / 'config.json'}" in err
    assert not (tmp_path / "report").exists()


def test_a_report_of_an_unedited_run_goes_on(evaluated, tmp_path):
    out = _copy(evaluated, tmp_path)
    assert main(["report", str(out), "--out", str(tmp_path / "report"), "--no-figures", "--bootstrap", "100"]) == 0


def test_an_agent_file_without_identity_is_taken_as_the_config_says(run, tmp_path):
    out = _copy(run, tmp_path, method="DR")
    path = agent_file(out)
    state = read_sealed(path, "cpu")
    del state[IDENTITY]
    atomic_write_sealed(path, lambda f: torch.save(state, f))
    agent, env = load_agent(out)
    env.close()
    assert agent.method.name == "DR"


def test_an_identity_of_the_wrong_shape_is_named(run, tmp_path):
    out = _copy(run, tmp_path)
    path = agent_file(out)
    state = read_sealed(path, "cpu")
    atomic_write_sealed(path, lambda f: torch.save({**state, IDENTITY: ["TD3"]}, f))
    with pytest.raises(ValueError, match=r"agent-000000150\.pt: its identity is a list, not a table of"):
        load_agent(out)
