"""benchmarks/device_check.sh, the prepared GPU check, as a CPU smoke run: every step runs and writes its record."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from test_benchmarks import ROOT, read_record

SCRIPT = ROOT / "benchmarks" / "device_check.sh"


def check(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHON": sys.executable}
    return subprocess.run(["bash", str(SCRIPT), *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_smoke_run_writes_every_record(tmp_path):
    proc = check(str(tmp_path), "cpu", "--smoke")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    suite = ET.parse(tmp_path / "device_tests.xml").getroot().find("testsuite")
    assert int(suite.get("tests")) == 4 and suite.get("failures") == suite.get("errors") == "0"
    td3 = read_record(tmp_path / "bench_td3_devices.json")
    assert sorted(td3["rounds"]) == ["TC-M2TD3 on cpu", "TD3 on cpu"]
    assert all(len(r) == 2 and min(r) > 0 for r in td3["rounds"].values())
    batched = read_record(tmp_path / "bench_batched.json")
    assert (batched["args"]["models"], batched["args"]["loop_models"]) == (40, 8)
    assert batched["extra"]["values_agree"] and batched["extra"]["jax_backend"] == "cpu"
    assert not list((ROOT / "benchmarks" / "results").glob("*.tmp"))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("cuda9x",), "DEVICE must be cpu or cuda[:N], got 'cuda9x'"),
        (("cpu", "--fast"), "the third argument must be --smoke, got '--fast'"),
    ],
)
def test_bad_arguments_are_named(tmp_path, args, message):
    proc = check(str(tmp_path), *args)
    assert proc.returncode == 2 and message in proc.stderr
    assert not list(tmp_path.iterdir())  # nothing ran


def test_no_out_prints_the_usage():
    proc = check()
    assert proc.returncode != 0 and "usage: benchmarks/device_check.sh OUT" in proc.stderr
