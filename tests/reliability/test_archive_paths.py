"""The archive stays inside its folders: a run key or an agent name read from a file that climbs out
(``..``, an absolute path), and a symbolic link in a run or in the archive, are refused with one line naming
them; nothing is written outside."""

from __future__ import annotations

import json

import pytest
from tiny_runs import tiny_config, trained

from tcmdp.deep.sweep.archive import archive_run, archive_runs, inside
from tcmdp.deep.train.rundir import mark_done


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("arch")
    cfg = tiny_config()
    run = root / "sweep" / "runs" / "Pendulum-v1" / "TD3" / "seed-0"
    trained(run, cfg)
    mark_done(run, cfg)
    return root / "sweep"


def _nothing_new(root, before) -> None:
    assert sorted(p for p in root.rglob("*")) == before


@pytest.mark.parametrize("key", ["../../outside-run", "/abs/run", "Pendulum-v1/../../x", ""])
def test_a_run_key_that_leaves_the_runs_folder_is_refused(sweep, tmp_path, key):
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(ValueError, match="is not a relative path inside"):
        archive_runs([key], sweep, tmp_path / "archive")
    _nothing_new(tmp_path, before)


def test_a_run_archives_inside_its_folder(sweep, tmp_path):
    written = archive_runs(["Pendulum-v1/TD3/seed-0"], sweep, tmp_path / "archive")
    assert written and all(p.resolve().is_relative_to((tmp_path / "archive").resolve()) for p in written)


def test_an_agent_name_that_climbs_out_is_refused(sweep, tmp_path):
    run = sweep / "runs" / "Pendulum-v1" / "TD3" / "seed-0"
    (run / "eval").mkdir(exist_ok=True)
    result = run / "eval" / "static.json"
    result.write_text(json.dumps({"settings": {"agent": "../../..:0123"}}))
    try:
        with pytest.raises(ValueError, match=r"name the agent '\.\./\.\./\.\.', which is not a file name in agents/"):
            archive_run(run, tmp_path / "dest")
    finally:
        result.unlink()


def test_a_linked_metrics_file_is_not_copied(sweep, tmp_path):
    run = sweep / "runs" / "Pendulum-v1" / "TD3" / "seed-0"
    metrics = run / "metrics.csv"
    kept = tmp_path / "metrics.csv"
    metrics.rename(kept)
    metrics.symlink_to(tmp_path / "secret.txt")
    (tmp_path / "secret.txt").write_text("not the run's")
    try:
        with pytest.raises(ValueError, match="metrics.csv is a symbolic link"):
            archive_run(run, tmp_path / "dest")
    finally:
        metrics.unlink()
        kept.rename(metrics)


def test_a_linked_agents_folder_in_the_archive_is_not_written_through(sweep, tmp_path):
    victim = tmp_path / "elsewhere"
    victim.mkdir()
    dest = tmp_path / "dest"
    dest.mkdir()
    (dest / "agents").symlink_to(victim)
    with pytest.raises(ValueError, match="agents is a symbolic link"):
        archive_run(sweep / "runs" / "Pendulum-v1" / "TD3" / "seed-0", dest)
    assert not list(victim.iterdir())


def test_a_linked_folder_on_the_way_is_refused(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "env").symlink_to(tmp_path / "real")
    with pytest.raises(ValueError, match=r"runs/env is a symbolic link: the run 'env/x' must stay inside"):
        inside(tmp_path / "runs", "env/x", "the run")
