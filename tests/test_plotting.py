"""Figures are written atomically as PNG and PDF and closed; the file helpers of tcmdp.io know nothing of plots."""

from __future__ import annotations

import subprocess
import sys
import time

from tcmdp.plotting import pyplot, save_figure


def test_save_figure_writes_both_formats_and_closes_the_figure(tmp_path):
    plt = pyplot()
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    paths = save_figure(fig, tmp_path / "line")
    assert paths == [tmp_path / "line.png", tmp_path / "line.pdf"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths[1].read_bytes()[:5] == b"%PDF-"
    assert not plt.fignum_exists(fig.number)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["line.pdf", "line.png"]  # no temporary file left


def test_the_core_file_helpers_do_not_import_matplotlib():
    code = "import sys, tcmdp.io, tcmdp.plotting; assert 'matplotlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
    assert "matplotlib" not in open(sys.modules["tcmdp.io"].__file__).read()


def test_the_same_figure_saved_twice_gives_the_same_bytes(tmp_path):
    plt = pyplot()
    files = []
    for k in range(2):
        fig, ax = plt.subplots()
        ax.plot([0, 1], [1, 0])
        files.append(save_figure(fig, tmp_path / f"line{k}", formats=("png", "pdf")))
        time.sleep(1.1)  # a creation date would differ by a second
    for a, b in zip(*files, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.suffix
    assert b"CreationDate" not in files[0][1].read_bytes()
