"""The metrics file: rows appended in either format read back the same, resume truncation, the learning curve."""

from __future__ import annotations

import numpy as np
import pytest

from tcmdp.deep.train.metrics import append_row, metrics_path, read_metrics, training_curve, truncate_rows

ROWS = [
    {"step": 100, "episodes": 0, "return_mean": None, "critic_loss": 0.5, "m2td3/best_hat_u0": 0.25},
    {"step": 200, "episodes": 1, "return_mean": -1234.5678901234567, "critic_loss": 1e-7, "m2td3/best_hat_u0": 1.0},
    {"step": 300, "episodes": 2, "return_mean": -99.0, "critic_loss": 3.0, "m2td3/best_hat_u0": 0.0},
]


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_rows_read_back_exactly_in_both_formats(tmp_path, fmt):
    path = metrics_path(tmp_path, fmt)
    for row in ROWS:
        append_row(path, row)
    rows = read_metrics(tmp_path)
    assert rows == ROWS
    assert isinstance(rows[0]["step"], int) and isinstance(rows[2]["return_mean"], float)
    steps, returns = training_curve(tmp_path)
    np.testing.assert_array_equal(steps, [200, 300])
    np.testing.assert_array_equal(returns, [-1234.5678901234567, -99.0])


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_truncation_keeps_the_rows_up_to_the_checkpoint_and_drops_a_torn_line(tmp_path, fmt):
    path = metrics_path(tmp_path, fmt)
    for row in ROWS:
        append_row(path, row)
    with open(path, "a") as f:
        f.write("400,3" if fmt == "csv" else '{"step": 400, "epi')  # killed mid-write
    truncate_rows(path, 200)
    assert read_metrics(tmp_path) == ROWS[:2]
    truncate_rows(path, 50)
    assert read_metrics(tmp_path) == []


def test_no_metrics_file_and_a_bad_format(tmp_path):
    assert read_metrics(tmp_path) == []
    steps, returns = training_curve(tmp_path)
    assert steps.size == returns.size == 0
    with pytest.raises(ValueError, match=r"metrics must be one of \['csv', 'jsonl'\], got 'tsv'"):
        metrics_path(tmp_path, "tsv")


def test_done_marker_records_the_finished_config_and_is_cleared_by_a_fresh_run(tmp_path):
    import dataclasses
    import json

    from tcmdp.deep.train import TrainConfig, prepare_run_dir
    from tcmdp.deep.train.rundir import DONE, is_done, mark_done

    cfg = TrainConfig(env="Pendulum-v1", method="TD3", steps=300)
    out = prepare_run_dir(tmp_path / "run", cfg)
    assert not is_done(out, cfg)
    mark_done(out, cfg)
    assert is_done(out, cfg)
    assert "device" not in json.loads((out / DONE).read_text())  # where it ran does not change what was trained
    assert not is_done(out, dataclasses.replace(cfg, steps=600))  # a longer training is not done
    prepare_run_dir(out, cfg, overwrite=True)
    assert not (out / DONE).exists()
