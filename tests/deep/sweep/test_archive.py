"""A run kept as an archive: the actor file acts as the agent it was cut from and carries that agent's hash, and
archive_run copies a finished run's small files, never overwriting what an archive holds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.evaluation.policy import rowwise_policy
from tcmdp.deep.sweep.archive import archive_run, portable_command
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir
from tcmdp.deep.train.checkpoint import agent_file, load_agent_file, write_actor_file
from tcmdp.deep.train.rundir import mark_done
from tcmdp.io import atomic_write_json, file_sha256


def finished(root, method: str) -> tuple:
    """A finished 200-step run of ``method`` (a 16-unit network learning from step 100) and its config."""
    td3 = TD3Config(learning_starts=100, batch_size=8, hidden=16)
    cfg = TrainConfig(env="Pendulum-v1", method=method, steps=200, checkpoint_every=200, log_every=100, td3=td3)
    run = prepare_run_dir(root / method, cfg)
    assert Trainer(cfg, run, progress=False).run() == "done"
    mark_done(run, cfg)
    return run, cfg


@pytest.mark.parametrize("method", ["TD3", "M2TD3", "TC-RARL", "Oracle-TC-M2TD3"])
def test_an_actor_file_acts_as_its_agent_and_names_it(tmp_path, method):
    run, _ = finished(tmp_path, method)
    full = agent_file(run)
    actor = tmp_path / "archive" / full.name
    digest = write_actor_file(full, actor)
    assert digest == file_sha256(full.read_bytes()) and actor.stat().st_size < full.stat().st_size / 3
    a, env_a, sha_a = load_agent_file(run, full)
    b, env_b, sha_b = load_agent_file(run, actor)
    assert sha_b == sha_a == digest  # results naming the agent still name it
    obs = np.random.default_rng(0).normal(size=(64, env_a.observation_space.shape[0])).astype(np.float32)
    np.testing.assert_array_equal(rowwise_policy(a.core.actor)(obs), rowwise_policy(b.core.actor)(obs))
    for env in (env_a, env_b):
        env.close()
    with pytest.raises(ValueError, match="is an actor file already"):
        write_actor_file(actor, tmp_path / "again.pt")


def test_archive_run_copies_the_small_files_and_refuses_what_it_should(tmp_path):
    run, _ = finished(tmp_path, "TD3")
    eval_dir = run / "eval"
    eval_dir.mkdir()
    name = agent_file(run).name
    (eval_dir / "static.json").write_text(json.dumps({"settings": {"agent": f"{name}:0123"}, "average": -1.0}))
    dest = tmp_path / "archive" / "TD3"
    written = archive_run(run, dest)
    assert sorted(p.relative_to(dest).as_posix() for p in written) == [
        f"agents/{name}",
        "config.json",
        "done.json",
        "eval/static.json",
        "metrics.csv",
    ]
    assert not list(dest.rglob("checkpoint*")) and not (dest / "tb").exists()
    assert archive_run(run, dest) == []
    # An archive holding other content for the same file is never overwritten.
    (dest / "eval" / "static.json").write_text("{}")
    with pytest.raises(ValueError, match="static.json differs from"):
        archive_run(run, dest)
    # Results evaluated on different agents, and a run still training, are refused.
    (eval_dir / "fixed.json").write_text(json.dumps({"settings": {"agent": "agent-000000100.pt:9"}}))
    with pytest.raises(ValueError, match="evaluated on different agents"):
        archive_run(run, tmp_path / "other")
    (run / "done.json").unlink()
    with pytest.raises(ValueError, match="has not finished training"):
        archive_run(run, tmp_path / "other")


def test_archived_results_are_compact_and_leave_out_the_psi_paths(tmp_path):
    run, _ = finished(tmp_path, "TD3")
    name = agent_file(run).name
    schedule = {"returns": [-1.5, -2.0], "mean": -1.75, "std": 0.25, "psi_path_episode0": [[1.0, 1.0]] * 200}
    fixed = {"protocol": "fixed", "settings": {"agent": f"{name}:0123"}, "schedules": {"random": schedule}}
    atomic_write_json(run / "eval" / "fixed.json", fixed)  # as the protocol writes it: indented
    dest = tmp_path / "archive" / "TD3"
    archive_run(run, dest)
    kept = (dest / "eval" / "fixed.json").read_text()
    assert "\n" not in kept.rstrip("\n") and "psi_path_episode0" not in kept
    del schedule["psi_path_episode0"]
    assert json.loads(kept) == fixed  # everything else, as it was
    assert archive_run(run, dest) == []  # the same archive again: nothing written


def test_a_recorded_command_names_the_sweep_folder_portably(tmp_path):
    study = tmp_path / "scratch" / "study"
    line = f"tcmdp sweep pendulum --out {study} --seeds 0-2"
    assert (
        portable_command(line, study) == "tcmdp sweep pendulum --out .../" + "/".join(study.parts[-4:]) + " --seeds 0-2"
    )
    assert portable_command("tcmdp sweep demo --out other", study) == "tcmdp sweep demo --out other"
