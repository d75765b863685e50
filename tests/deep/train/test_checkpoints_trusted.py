"""Checkpoints that can be trusted: checksummed files, the previous good checkpoint kept, corrupt files refused or
fallen back from with a warning, the config recorded in the checkpoint, TensorBoard kept up to the checkpoint,
and a full disk that leaves the last checkpoint loadable."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tcmdp.cli import main as cli_main
from tcmdp.deep.train import NonFiniteLoss, Trainer, load_agent, prepare_run_dir
from tcmdp.io import CorruptFile, verify_sealed
from tests.agents_helpers import tiny_config, train


def scribble(path, offset=2000, size=50_000):
    """Overwrite ``size`` bytes inside ``path`` with random bytes (a corrupted checkpoint as a flaky disk leaves it)."""
    data = bytearray(path.read_bytes())
    size = min(size, len(data) - offset - 200)
    data[offset : offset + size] = np.random.default_rng(0).bytes(size)
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Checkpoints at 100 and 200: checkpoint.pt (200), checkpoint.prev.pt (100), agents/agent-{100,200}.pt."""
    out = tmp_path_factory.mktemp("ckpt") / "run"
    train(tiny_config(steps=200, checkpoint_every=100, log_every=50), out)
    return out


def copy(run, tmp_path):
    import shutil

    return shutil.copytree(run, tmp_path / "run")


def test_every_checkpoint_and_agent_file_carries_a_checksum_and_the_previous_one_is_kept(run):
    for name in ("checkpoint.pt", "checkpoint.prev.pt", "agents/agent-000000100.pt", "agents/agent-000000200.pt"):
        verify_sealed(run / name)
    assert torch.load(run / "checkpoint.pt", weights_only=True)["step"] == 200
    assert torch.load(run / "checkpoint.prev.pt", weights_only=True)["step"] == 100
    config = json.loads((run / "config.json").read_text())
    run_id = config.pop("run_id")
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert state["config"] == config and state["run_id"] == run_id and len(run_id) == 32


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (lambda p: scribble(p), "checksum mismatch"),
        (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "no checksum at its end"),
        (lambda p: p.write_bytes(b""), "truncated \\(0 bytes\\)"),
    ],
    ids=["random-bytes", "truncated", "empty"],
)
def test_a_corrupt_latest_checkpoint_falls_back_to_the_previous_with_a_warning(run, tmp_path, capsys, damage, reason):
    out = copy(run, tmp_path)
    damage(out / "checkpoint.pt")
    cfg = tiny_config(steps=300, checkpoint_every=100, log_every=50)
    trainer = Trainer(cfg, out, resume=True, progress=False)
    err = capsys.readouterr().err
    assert f"warning: {out / 'checkpoint.pt'}: " in err and reason.replace("\\", "") in err
    assert f"resuming from {out / 'checkpoint.prev.pt'} (step 100)" in err
    assert trainer.step == 100
    assert trainer.run() == "done"
    # The corrupt file was replaced, and never became the previous checkpoint.
    assert torch.load(out / "checkpoint.pt", weights_only=True)["step"] == 300
    verify_sealed(out / "checkpoint.prev.pt")
    assert torch.load(out / "checkpoint.prev.pt", weights_only=True)["step"] == 200


def test_no_loadable_checkpoint_is_one_clean_error(run, tmp_path, capsys):
    out = copy(run, tmp_path)
    scribble(out / "checkpoint.pt")
    (out / "checkpoint.prev.pt").write_bytes(b"")
    with pytest.raises(SystemExit) as exc:
        cli_main(["train", "--resume", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1
    assert f"has no loadable checkpoint: {out / 'checkpoint.pt'}: checksum mismatch" in err
    assert f"{out / 'checkpoint.prev.pt'}: truncated (0 bytes)" in err


def test_a_corrupt_agent_file_is_refused_by_load_agent_and_evaluate(run, tmp_path, capsys):
    out = copy(run, tmp_path)
    scribble(out / "agents" / "agent-000000200.pt", offset=500, size=5000)
    with pytest.raises(CorruptFile, match=r"agent-000000200.pt: checksum mismatch"):
        load_agent(out)
    load_agent(out, step=100)  # the other agent file is intact
    with pytest.raises(SystemExit) as exc:
        cli_main(["evaluate", str(out), "--protocol", "static", "--grid-size", "2", "--episodes", "1"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1 and "agent-000000200.pt: checksum mismatch" in err
    assert not (out / "eval" / "static.json").exists()


def test_the_nan_stop_never_names_a_corrupt_checkpoint(run, tmp_path):
    out = copy(run, tmp_path)
    cfg = tiny_config(steps=400, checkpoint_every=100, log_every=50)
    trainer = Trainer(cfg, out, resume=True, progress=False)

    def poison(trainer, row):
        if trainer.step == 250:
            scribble(out / "checkpoint.pt")  # the step-200 checkpoint rots on disk
            with torch.no_grad():
                trainer.agent.core.critic.w3.fill_(float("nan"))

    with pytest.raises(NonFiniteLoss, match=rf"last good checkpoint is {out / 'checkpoint.prev.pt'}$"):
        trainer.run(callback=poison)
    assert torch.load(out / "checkpoint.prev.pt", weights_only=True)["step"] == 100  # nothing written since


def test_a_hand_edited_config_is_refused_on_resume(run, tmp_path, capsys):
    out = copy(run, tmp_path)
    config = json.loads((out / "config.json").read_text())
    config["td3"]["learning_rate"] = 0.01
    radius, config["radius"] = config["radius"], 0.3
    (out / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit) as exc:
        cli_main(["train", "--resume", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.count("\n") == 1
    assert "config.json disagrees with the config its checkpoint was trained with: " in err
    assert f"radius=0.3 (checkpoint: {radius})" in err
    assert "td3.learning_rate=0.01 (checkpoint: 0.0003)" in err


FULL = (
    "the disk is full or the file reached the largest size allowed (File too large); free space there, then run the"
    " same command again"
)
FULL_DISK = """
import resource, signal, sys
from pathlib import Path
sys.path.insert(0, sys.argv[2])
from tests.agents_helpers import tiny_config, train
from tcmdp.cli import describe_os_error

def fill_disk(trainer, row):  # after the step-100 checkpoint, no file may grow past 64 KB (a full disk)
    if trainer.step == 150:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (65536, resource.RLIM_INFINITY))

try:
    train(tiny_config(steps=300, checkpoint_every=100, log_every=50), Path(sys.argv[1]), fill_disk)
except OSError as exc:
    print(describe_os_error(exc))
    sys.exit(1)
"""


@pytest.mark.slow
def test_a_full_disk_during_training_leaves_the_last_checkpoint_loadable(tmp_path):
    out = tmp_path / "run"
    here = str(Path(__file__).resolve().parents[3])  # the repository: tests.agents_helpers imports from it
    proc = subprocess.run([sys.executable, "-c", FULL_DISK, str(out), here], capture_output=True, text=True)
    assert proc.returncode == 1, proc.stderr
    assert proc.stdout.strip() == f"{out / 'agents' / 'agent-000000200.pt'}: {FULL}"
    verify_sealed(out / "checkpoint.pt")
    assert torch.load(out / "checkpoint.pt", weights_only=True)["step"] == 100
    assert sorted(p.name for p in out.iterdir() if p.name.endswith(".tmp")) == []
    trainer = Trainer(tiny_config(steps=300, checkpoint_every=100, log_every=50), out, resume=True, progress=False)
    assert trainer.step == 100 and trainer.run() == "done"


def test_resume_keeps_the_tensorboard_scalars_of_the_checkpoint_step(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = tiny_config(steps=400, checkpoint_every=200, log_every=100, max_episode_steps=50)
    trainer = Trainer(cfg, prepare_run_dir(tmp_path, cfg), progress=False)
    assert trainer.run(until=300) == "paused"  # killed after step 300: the checkpoint is at 200
    trainer.writer.close()
    Trainer(cfg, tmp_path, resume=True, progress=False).run()
    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    steps = [e.step for e in events.Scalars("train/return_mean")]
    assert steps == [100, 200, 300, 400]  # 200 kept (it was purged before), 300 once (the resumed run's)
    episodes = [e.step for e in events.Scalars("charts/episodic_return")]
    assert episodes == list(range(50, 401, 50))  # the episode ending at the checkpoint step survives


def test_steps_below_learning_starts_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        cli_main(["train", "--env", "Pendulum-v1", "--steps", "20000", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert "steps (20000) must be larger than td3.learning_starts (25000): the run would end before its first" in err
    assert not (out / "config.json").exists()


def test_evaluate_records_the_step_and_hashes_the_bytes_it_loaded(run, tmp_path, capsys):
    out = copy(run, tmp_path)
    assert cli_main(["evaluate", str(out), "--protocol", "static", "--grid-size", "2", "--episodes", "1"]) == 0
    assert "evaluating " + str(out / "agents" / "agent-000000200.pt") + " (training step 200" in capsys.readouterr().out
    result = json.loads((out / "eval" / "static.json").read_text())
    digest = hashlib.sha256((out / "agents" / "agent-000000200.pt").read_bytes()).hexdigest()
    assert result["agent_step"] == 200 and result["settings"]["agent"] == f"agent-000000200.pt:{digest[:16]}"
