"""The committed Pendulum-v1 answer against its archive: the archive stays small, and a slice of the answer
rebuilds from it (the answer, the reports' tables and one agent's exact bridge; `python -m paper_figures.pendulum
--rebuild DIR --out NEW --check` rebuilds every file, figures and the whole bridge included, byte for byte)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from paper_figures import pendulum

RESULTS = Path(__file__).resolve().parents[2] / "paper_figures" / "results" / "pendulum"
# The whole study: 128 runs of about 0.33 MB, 0.27 MB of it the actor's weights (docs/sweep.md).
ARCHIVE_BUDGET_BYTES = 45_000_000
RESULT_NAMES = {
    "config.json",
    "done.json",
    "metrics.csv",
    "metrics.jsonl",
    "static.json",
    "fixed.json",
    "tc_worst.json",
}

pytestmark = pytest.mark.skipif(not (RESULTS / "runs").is_dir(), reason="no committed archive of the answer's runs")


def _close(a, b, where: str = "") -> list[str]:
    """Where two JSON values differ beyond a relative 1e-9 on their numbers (float paths differ between CPUs)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return [f"{where}: keys {sorted(a)} != {sorted(b)}"]
        return [d for k in a for d in _close(a[k], b[k], f"{where}.{k}")]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} items != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _close(x, y, f"{where}[{i}]")]
    if isinstance(a, float) or isinstance(b, float):
        same = (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
        return [] if same else [f"{where}: {a!r} != {b!r}"]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def test_the_committed_archive_stays_small_and_holds_only_small_files():
    files = [p for p in (RESULTS / "runs").rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    assert files and size < ARCHIVE_BUDGET_BYTES, f"{len(files)} files, {size / 1e6:.1f} MB"
    odd = [p for p in files if p.name not in RESULT_NAMES and not (p.parent.name == "agents" and p.suffix == ".pt")]
    assert not odd, odd[:5]
    record = json.loads((RESULTS / "run.json").read_text())
    assert all((RESULTS / "runs" / key / "done.json").is_file() for key in record["runs"])


def test_every_archived_tc_worst_case_is_at_or_below_the_static_value_of_its_own_episodes():
    # The TC protocol plays the static protocol's first episode at each grid point: its zero nature (psi held at
    # psi_0) gives the static protocol's returns, and the worst case, the lowest nature, is at or below them.
    checked = 0
    for path in sorted((RESULTS / "runs").rglob("tc_worst.json")):
        tc = json.loads(path.read_text())
        static = json.loads((path.parent / "static.json").read_text())
        first = [episodes[0] for episodes in static["returns"]]
        assert tc["settings"]["start_grid"] == static["settings"]["grid_size"], path
        assert not _close(tc["natures"]["zero"]["returns"], first), path
        assert tc["mean"] == min(n["mean"] for n in tc["natures"].values()) <= tc["natures"]["zero"]["mean"], path
        checked += 1
    assert checked >= len(json.loads((RESULTS / "run.json").read_text())["runs"])  # the ablation's runs beside


def test_the_committed_answer_and_reports_rebuild_from_the_archive(tmp_path):
    made = pendulum.rebuild(RESULTS, tmp_path, progress=False, bridge=False)
    texts = [p for p in made if p.suffix in (".md", ".tex")]
    assert any(p.name == "answer.md" for p in texts) and any(p.name == "tables.md" for p in texts)
    for path in texts:
        assert path.read_text() == (RESULTS / path.relative_to(tmp_path)).read_text(), path
    for path in (p for p in made if p.suffix == ".json"):
        kept = json.loads((RESULTS / path.relative_to(tmp_path)).read_text())
        assert not _close(json.loads(path.read_text()), kept, path.name)


def test_one_agents_exact_bridge_solves_again_to_the_committed_rows():
    from tcmdp.bridge.tables import _run_rows, exact_references
    from tcmdp.theory import PendulumConfig, make_pendulum
    from tcmdp.theory.models.pendulum import MAX_COST

    bridge = json.loads((RESULTS / "bridge" / "bridge.json").read_text())
    settings = bridge["settings"]
    fields = ("n_theta", "n_thdot", "n_torque", "n_psi")
    mdp = make_pendulum(PendulumConfig(**{k: settings[k] for k in fields}))
    first = bridge["rows"][0]["agent"]  # a run named relative to the answer's folder
    radii = [0.0, min(L for L in settings["radii"] if L > 0)]  # psi fixed, and the smallest move the grid resolves
    references = exact_references(mdp, radii, settings["tol"], progress=False)
    rows = _run_rows(mdp, str(RESULTS / first), references, settings["tol"], str(RESULTS))
    kept = [r for r in bridge["rows"] if r["agent"] == first and r["L"] in radii]
    assert len(rows) == len(kept) == 2
    # The values are solved to the bridge's tol (the last digits depend on the float path: XLA's threads, the
    # CPU); a gymnasium return is MAX_COST times a value.
    tol = settings["tol"]
    for new, old in zip(rows, kept, strict=True):
        assert {k: v for k, v in new.items() if not isinstance(v, float)} == {
            k: v for k, v in old.items() if not isinstance(v, float)
        }
        for key, value in new.items():
            if isinstance(value, float):
                scale = MAX_COST if key.endswith("_gym") else 1.0
                assert abs(value - old[key]) <= scale * tol, (key, value, old[key])


def test_the_kept_bridge_rows_are_the_committed_bridges_for_the_archived_agents():
    # An archive extended later reads these instead of solving every agent again: each must be its run's, for
    # the agent archived there, with the bridge's settings and the very rows of bridge.json.
    from tcmdp.bridge.tables import latest_agent_id, run_cache_path

    bridge = json.loads((RESULTS / "bridge" / "bridge.json").read_text())
    names = sorted({r["agent"] for r in bridge["rows"]})
    kept = sorted((RESULTS / "bridge" / "agents").glob("*.json"))
    assert len(kept) == len(names)
    for name in names:
        record = json.loads(run_cache_path(RESULTS / "bridge", name, latest_agent_id(RESULTS / name)).read_text())
        assert record["run"] == name, name
        assert record["settings"] == bridge["settings"], name
        assert record["rows"] == [r for r in bridge["rows"] if r["agent"] == name], name


def test_an_agent_solved_in_this_process_has_a_ray_workers_rows_to_the_bit():
    # Ray's workers run the BLAS on one thread (OMP_NUM_THREADS=1); the serial path and the optima solved in the
    # calling process must sum in the same order, or the archive's byte-for-byte check fails on a machine with
    # another number of cores.
    import ray

    from tcmdp.bridge.tables import _run_rows, exact_references
    from tcmdp.theory import PendulumConfig, make_pendulum

    settings = json.loads((RESULTS / "bridge" / "bridge.json").read_text())["settings"]
    mdp = make_pendulum(PendulumConfig(**{k: settings[k] for k in ("n_theta", "n_thdot", "n_torque", "n_psi")}))
    run, tol = str(RESULTS / "runs" / "Pendulum-v1" / "TD3" / "seed-5"), settings["tol"]
    references = exact_references(mdp, [0.0, 0.1], tol, progress=False)
    here = _run_rows(mdp, run, references, tol, str(RESULTS))
    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        there = ray.get(ray.remote(num_cpus=1)(_run_rows).remote(mdp, run, references, tol, str(RESULTS)))
        optima = ray.get(ray.remote(num_cpus=1)(exact_references).remote(mdp, [0.0, 0.1], tol, False))
    finally:
        ray.shutdown()
    assert here == there
    assert references == optima
