import csv
import subprocess
import sys

import pytest

from tcmdp.cli import main


def test_import_tcmdp_pulls_no_heavy_library():
    heavy = "('torch', 'jax', 'mujoco', 'gymnasium', 'matplotlib')"
    code = f"import sys, tcmdp; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_help_and_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert "tcmdp 0.1.0" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main([])
    assert exc.value.code == 0
    assert "schedules" in capsys.readouterr().out


def test_unknown_subcommand(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["nope"])
    assert exc.value.code == 2
    assert "invalid choice: 'nope'" in capsys.readouterr().err


def test_schedules_writes_csv_and_figures(tmp_path, capsys):
    assert main(["schedules", "--schedules", "linear", "cosine", "--horizon", "20", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "schedules.csv")))
    assert len(rows) == 40 and set(rows[0]) == {"schedule", "t", "mass", "length"}
    assert (tmp_path / "schedules.png").stat().st_size > 1000
    assert (tmp_path / "schedules.pdf").stat().st_size > 1000
    assert "linear" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--env", "Hoper-v5"], "env must be one of"), (["--horizon", "1"], "--horizon must be >= 2, got 1")],
)
def test_bad_subcommand_input_is_a_clean_error(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as exc:
        main(["schedules", *argv, "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


# A module set to None in sys.modules cannot be imported: the process then looks like an install without it.
_WITHOUT = "import sys\nfor name in {hidden!r}: sys.modules[name] = None\nfrom tcmdp.cli import main\nmain({argv!r})"


@pytest.mark.parametrize(
    ("hidden", "argv", "extra", "missing"),
    [
        (["torch"], ["train", "--help"], "deep", "torch"),
        (["mujoco", "gymnasium"], ["evaluate", "RUN"], "deep", "gymnasium, mujoco"),
        (["tensorboard"], ["report", "--help"], "deep", "tensorboard"),
        (["ray"], ["sweep", "demo"], "sweep", "ray"),
    ],
)
def test_a_subcommand_without_its_extra_is_one_line_naming_the_extra(hidden, argv, extra, missing):
    code = _WITHOUT.format(hidden=hidden, argv=argv)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 1 and out.stdout == ""
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith(f"tcmdp {argv[0]}: error: tcmdp.deep")
    assert f"needs the '{extra}' extra (missing: {missing});" in line
    assert line.endswith(f"pip install 'tcmdp[{extra}]'")


def test_require_extra_refuses_an_unknown_extra():
    import re

    from tcmdp.extras import EXTRAS, require_extra

    with pytest.raises(ValueError, match=re.escape(f"extra must be one of {list(EXTRAS)}, got 'gpu'")):
        require_extra("gpu", "tcmdp.gpu")
