"""A resumed run's metrics file after damage: repaired (rows after the checkpoint and a half-written last line
dropped, one header, rewritten atomically) or refused naming the file and the line; never headerless rows, never
a good row silently dropped."""

from __future__ import annotations

import json

import pytest

from tcmdp.deep.train import Trainer
from tcmdp.deep.train.metrics import DamagedMetrics, append_row, metrics_path, read_metrics, truncate_rows
from tests.reliability.tiny_runs import tiny_config, trained

ROWS = [{"step": s, "episodes": s // 200, "return_mean": -float(s)} for s in (100, 200, 300)]


def written(tmp_path, fmt, rows=ROWS):
    path = metrics_path(tmp_path, fmt)
    for row in rows:
        append_row(path, row)
    return path


# What a kill or a disk leaves, and what a resume from step 200 must make of it: the rows kept, as read back.
REPAIRED = {
    "empty file": (lambda path: path.write_text(""), []),
    "cut header": (lambda path: path.write_text("step,episo" if path.suffix == ".csv" else '{"st'), []),
    "cut last line": (lambda path: path.write_text(path.read_text()[:-7]), ROWS[:2]),
    "rows after the checkpoint": (lambda path: None, ROWS[:2]),
}


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
@pytest.mark.parametrize("damage", list(REPAIRED))
def test_a_damaged_end_is_repaired_and_the_next_rows_follow_one_header(tmp_path, fmt, damage):
    path = written(tmp_path, fmt)
    make, kept = REPAIRED[damage]
    make(path)
    truncate_rows(path, 200)
    assert read_metrics(tmp_path) == kept
    append_row(path, {"step": 300, "episodes": 1, "return_mean": -3.0})
    assert read_metrics(tmp_path) == [*kept, {"step": 300, "episodes": 1, "return_mean": -3.0}]
    if fmt == "csv":
        assert path.read_text().count("step,") == 1 and path.read_text().startswith("step,episodes,return_mean\n")


def _junk_line(path, number, text):
    lines = path.read_text().splitlines(keepends=True)
    lines.insert(number - 1, text)
    path.write_text("".join(lines))


# A line that is not a row and not the half-written last line: a row would be lost or read under the wrong columns.
REFUSED = {
    "junk line between rows": (2, "garbage\n", "csv"),
    "junk last line with its newline": (5, "zzz\n", "csv"),
    "row of too few columns": (3, "150,1\n", "csv"),
    "row without a step": (3, "x,1,2\n", "csv"),
    "header that is not one": (1, "garbage\n", "csv"),
    "JSON junk between rows": (2, "{not json\n", "jsonl"),
    "JSON row without a step": (3, '{"episodes": 1}\n', "jsonl"),
    "JSON that is not a row": (2, "[1, 2]\n", "jsonl"),
}


@pytest.mark.parametrize("case", list(REFUSED))
def test_a_damaged_middle_is_refused_naming_the_file_and_line_and_nothing_is_rewritten(tmp_path, case):
    number, text, fmt = REFUSED[case]
    path = written(tmp_path, fmt)
    _junk_line(path, number, text)
    before = path.read_bytes()
    with pytest.raises(DamagedMetrics, match=rf"{path}: line {number} is not .*move the file aside"):
        truncate_rows(path, 200)
    with pytest.raises(DamagedMetrics, match=rf"{path}: line {number} "):
        read_metrics(tmp_path)
    assert path.read_bytes() == before


def test_a_resumed_run_repairs_an_emptied_metrics_file_and_refuses_a_junk_line(tmp_path):
    cfg, out = tiny_config(checkpoint_every=200), tmp_path / "run"
    trained(out, cfg, until=200)
    (out / "metrics.csv").write_text("")
    with pytest.warns(
        RuntimeWarning, match=r"its last row is at step 0, the checkpoint at 200: the rows of steps 100-200"
    ):
        assert Trainer(cfg, out, resume=True, progress=False).run() == "done"
    assert [r["step"] for r in read_metrics(out)] == [300] and (out / "metrics.csv").read_text().startswith("step,")
    _junk_line(out / "metrics.csv", 2, "junk\n")
    resumed = Trainer(cfg, out, resume=True, progress=False)
    with pytest.raises(DamagedMetrics, match=r"metrics.csv: line 2 is not a row"):
        resumed.run()
    assert (out / "metrics.csv").read_text().splitlines()[1] == "junk"


def test_a_jsonl_reader_skips_blank_lines_and_a_row_still_being_written(tmp_path):
    path = written(tmp_path, "jsonl")
    path.write_text(path.read_text() + "\n" + json.dumps({"step": 400})[:5])
    assert read_metrics(tmp_path) == ROWS


def test_a_metrics_file_cut_on_a_row_boundary_resumes_with_the_gap_said(tmp_path):
    # The rows past the cut cannot be logged again (the checkpoint is after them): the resume says which.
    cfg, out = tiny_config(steps=600, checkpoint_every=500), tmp_path / "run"
    trained(out, cfg, until=500)
    path = out / "metrics.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:3]))  # the header and the rows of steps 100 and 200
    with pytest.warns(RuntimeWarning, match=r"the rows of steps 300-500 are missing"):
        assert Trainer(cfg, out, resume=True, progress=False).run() == "done"
    assert [r["step"] for r in read_metrics(out)] == [100, 200, 600]


def test_a_whole_metrics_file_resumes_without_a_warning(tmp_path, recwarn):
    cfg, out = tiny_config(steps=600, checkpoint_every=500), tmp_path / "run"
    trained(out, cfg, until=500)
    assert Trainer(cfg, out, resume=True, progress=False).run() == "done"
    assert not [w for w in recwarn if "are missing" in str(w.message)]
    assert [r["step"] for r in read_metrics(out)] == [100, 200, 300, 400, 500, 600]
