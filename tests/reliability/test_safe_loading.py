"""Loading a file never runs code from it: agent files, checkpoints and the tc-worst state hold tensors and plain
values only, a file that needs more is refused naming it (checksum or not), and SB3 zips, which only cloudpickle
reads, load only with an explicit trust."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from tcmdp.cli import main
from tcmdp.deep.evaluation.tc_worst import AdversaryConfig, TCWorstCase
from tcmdp.deep.train import load_agent
from tcmdp.deep.train.checkpoint import UnsafeFile, read_checkpoint, read_sealed
from tcmdp.deep.train.rundir import run_id
from tcmdp.io import atomic_write_sealed
from tests.reliability.tiny_runs import tiny_config, trained


class Payload:
    """Unpickling this runs ``exec``, which writes ``marker``: what a crafted file would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'w').write('ran')",))


def plant(path: Path, state: object) -> None:
    """Write ``state`` where tcmdp expects one of its files, with a valid checksum (the checksum proves nothing)."""
    atomic_write_sealed(path, lambda f: torch.save(state, f))


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("unsafe") / "run"
    trained(out, tiny_config(steps=200, checkpoint_every=100))
    return out


@pytest.fixture
def copied(run, tmp_path) -> Path:
    return shutil.copytree(run, tmp_path / "run")


def test_everything_tcmdp_writes_loads_as_tensors_and_plain_values(run):
    for name in ("checkpoint.pt", "checkpoint.prev.pt", "agents/agent-000000200.pt"):
        read_sealed(run / name, "cpu")  # weights_only=True inside


def test_a_crafted_agent_file_runs_nothing_in_load_agent_or_evaluate(copied, tmp_path, capsys):
    marker = tmp_path / "ran"
    agent = copied / "agents" / "agent-000000200.pt"
    plant(agent, {"core": Payload(marker)})
    with pytest.raises(UnsafeFile, match=rf"{agent}: holds objects beyond tensors and plain values"):
        load_agent(copied)
    with pytest.raises(SystemExit):
        main(["evaluate", str(copied), "--protocol", "static", "--grid-size", "2", "--episodes", "1"])
    assert f"{agent}: holds objects beyond tensors" in capsys.readouterr().err
    assert not marker.exists()
    assert not (copied / "eval" / "static.json").exists()


@pytest.mark.parametrize("which", ["checkpoint.pt", "checkpoint.prev.pt"])
def test_a_crafted_checkpoint_runs_nothing_on_resume_and_is_not_skipped_over(copied, tmp_path, capsys, which):
    marker = tmp_path / "ran"
    state = torch.load(copied / which, weights_only=True)
    state["numpy_rng"] = Payload(marker)
    plant(copied / which, state)
    if which == "checkpoint.prev.pt":
        (copied / "checkpoint.pt").write_bytes(b"")  # corrupt latest: the resume turns to the previous one
    with pytest.raises(SystemExit):
        main(["train", "--resume", str(copied), "--no-progress"])
    assert f"{copied / which}: holds objects beyond tensors and plain values" in capsys.readouterr().err
    assert not marker.exists()


def test_a_file_of_objects_tcmdp_never_writes_is_refused_with_what_to_do(copied):
    # A checkpoint whose RNG state is a numpy array, as a writer that pickled numpy objects would leave it.
    state = torch.load(copied / "checkpoint.pt", weights_only=True)
    state["numpy_rng"] = np.zeros(3)
    plant(copied / "checkpoint.pt", state)
    with pytest.raises(UnsafeFile, match=r"checkpoint.pt: holds objects beyond .* train the run again"):
        read_checkpoint(copied, "cpu", run_id(copied))


def _tc_worst(state_path: Path) -> TCWorstCase:
    cfg = AdversaryConfig(steps=20, eval_episodes=1, checkpoint_every=10)
    return TCWorstCase("Pendulum-v1", "vanilla", lambda o: np.zeros((len(o), 1)), cfg, state_path, agent="a")


def test_a_crafted_tc_worst_state_runs_nothing(tmp_path):
    marker, state = tmp_path / "ran", tmp_path / "eval" / "tc_worst_state.pt"
    plant(state, {"settings": {}, "adversary": Payload(marker)})
    with pytest.raises(UnsafeFile, match=rf"{state}: holds objects beyond .* remove it to train the adversary"):
        _tc_worst(state)
    # Unsealed, as a plain torch.save writes it: refused before torch reads a byte.
    torch.save({"settings": {}, "adversary": Payload(marker)}, state)
    assert _tc_worst(state).step == 0
    assert not marker.exists()


def test_the_tc_worst_state_resumes_and_a_damaged_one_restarts_with_a_warning(tmp_path, capsys):
    state = tmp_path / "tc_worst_state.pt"
    game = _tc_worst(state)
    game.train(progress=False)
    assert _tc_worst(state).step == 20  # sealed, read back as tensors and plain values
    state.write_bytes(state.read_bytes()[:-100])
    assert _tc_worst(state).step == 0
    assert f"warning: {state}: no checksum at its end" in capsys.readouterr().err


def test_an_sb3_zip_is_not_read_without_the_trust_flag(tmp_path, capsys):
    model = tmp_path / "model.zip"
    model.write_bytes(b"PK\x05\x06" + bytes(18))  # never opened: refused before anything reads it
    with pytest.raises(SystemExit):
        main(["evaluate", "--policy", f"sb3:{model}", "--env", "Pendulum-v1", "--out", str(tmp_path / "e")])
    err = capsys.readouterr().err
    assert "cloudpickle, which runs any code the file holds; pass --trust-sb3-pickle" in err
    assert not (tmp_path / "e").exists()
    with pytest.raises(SystemExit):
        main(["evaluate", str(tmp_path), "--trust-sb3-pickle"])
    assert "--trust-sb3-pickle goes with --policy sb3:PATH" in capsys.readouterr().err


def test_the_cli_help_says_sb3_files_are_unpickled(capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--trust-sb3-pickle" in help_text and "cloudpickle, which runs any code the file holds" in help_text
