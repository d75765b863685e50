"""The notebooks run end to end at the small size, write their figures and tables, and their numbers behave.

Each notebook is executed with nbclient (``TCMDP_NOTEBOOK_SIZE=small``, outputs redirected to a temporary
``TCMDP_NOTEBOOK_OUT``, so the committed full-size outputs under ``paper_figures/notebooks`` are untouched); the
assertions read the ``results.json`` of key numbers each notebook writes next to its figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

REPO = Path(__file__).resolve().parents[2]
NOTEBOOKS = REPO / "notebooks"
TIMEOUT_S = 240  # per cell; each small notebook takes well under a minute here


def run_notebook(name: str, out: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[dict, nbformat.NotebookNode]:
    """Execute ``notebooks/name.ipynb`` at the small size into ``out``; returns its ``results.json`` and cells."""
    monkeypatch.setenv("TCMDP_NOTEBOOK_SIZE", "small")
    monkeypatch.setenv("TCMDP_NOTEBOOK_OUT", str(out))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    # The kernel runs in notebooks/ and imports only the installed library: no repository path is set.
    monkeypatch.delenv("PYTHONPATH", raising=False)
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    NotebookClient(
        nb, timeout=TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    ).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert errors == []
    return json.loads((out / name / "results.json").read_text()), nb


def assert_figures(folder: Path, stems: list[str]) -> None:
    for stem in stems:
        for ext in ("png", "pdf"):
            path = folder / f"{stem}.{ext}"
            assert path.is_file() and path.stat().st_size > 1000, path


def test_01_conservatism(tmp_path, monkeypatch):
    res, _ = run_notebook("01_conservatism", tmp_path, monkeypatch)
    assert res["full"] is False
    folder = tmp_path / "01_conservatism"
    assert_figures(folder, ["value_vs_L", "tradeoff"])
    assert (folder / "tests_pendulum.csv").is_file() and (folder / "own_values_pendulum.md").is_file()
    radii = res["radii"]
    for name, model in res["models"].items():
        tol, own = 2 * model["tol"], model["own_values"]
        tc = [own[f"TC L={L:g}"] for L in radii if L > 0]
        # The formulations' own values: sa-rect (covering) <= psi-rect <= TC(L) <= static, TC non-increasing in L.
        assert own["sa-rect L1"] <= own["psi-rect"] + tol, name
        assert all(own["psi-rect"] <= v + tol <= own["static"] + 2 * tol for v in tc), (name, own)
        assert all(a + tol >= b for a, b in zip(tc, tc[1:])), (name, tc)
        assert abs(own[f"TC L={max(radii):g}"] - own["psi-rect"]) <= tol  # L >= diam(Psi): TC = psi-rect
        tests = {r["policy"]: r for r in model["tests"]}
        for row in tests.values():
            worst = [row[f"TC worst L={L:g}"] for L in radii]
            assert abs(worst[0] - row["static worst"]) <= tol, row  # L = 0: nature cannot move psi
            assert all(a + tol >= b for a, b in zip(worst, worst[1:])), row  # a larger ball only helps nature
            assert row["static worst"] <= row["static mean"] + 1e-9
        for L in radii:
            if L > 0:  # the TC(L) policy attains the TC optimum at its own L, and no policy beats it there
                best = tests[f"TC L={L:g}"][f"TC worst L={L:g}"]
                assert abs(best - own[f"TC L={L:g}"]) <= tol
                assert all(r[f"TC worst L={L:g}"] <= best + tol for r in tests.values())


def test_02_lipschitz(tmp_path, monkeypatch):
    res, _ = run_notebook("02_lipschitz", tmp_path, monkeypatch)
    assert_figures(tmp_path / "02_lipschitz", ["lipschitz_constants", "bound_vs_drift"])
    assert res["all_hold"] is True
    rows = res["theorem2"]
    assert rows and all(r["holds"] and r["max drift"] <= r["L'"] * res["horizon"] + 1e-9 for r in rows)
    assert all(0 <= r["max ratio"] <= 1 + 1e-9 for r in rows)
    # Only rewards drifting, linearly: the bound is attained.
    tight = next(r for r in rows if r["sequence"].startswith("extremal") and "L_P=0.0 " in r["sequence"])
    assert tight["max ratio"] == pytest.approx(1.0, abs=1e-9)
    for model in {r["model"] for r in res["constants"]}:
        cs = sorted((r for r in res["constants"] if r["model"] == model), key=lambda r: r["L"])
        assert all(0 <= c["L_P"] <= 2 + 1e-12 for c in cs)
        assert all(a["L_P"] <= b["L_P"] + 1e-12 and a["L_r"] <= b["L_r"] + 1e-12 for a, b in zip(cs, cs[1:]))
        if model != "factor (d=2)":  # rewards of these models do not depend on psi
            assert all(c["L_r"] == 0 for c in cs)


def test_03_information(tmp_path, monkeypatch):
    res, _ = run_notebook("03_information", tmp_path, monkeypatch)
    assert_figures(tmp_path / "03_information", ["information_vs_L"])
    tol = 1e-6
    for name, model in res["models"].items():
        assert all(model["checks"].values()), (name, model["checks"])
        rows = model["rows"]
        for r in rows:  # more information never hurts against the same adversary
            assert r["vanilla"] <= r["stacked"] + tol <= r["oracle"] + 2 * tol, (name, r)
            assert r["psi-rect"] <= r["vanilla"] + tol and r["oracle"] <= r["static"] + tol, (name, r)
        assert rows[0]["L"] == 0 and abs(rows[0]["oracle"] - rows[0]["static"]) <= tol  # L = 0: per-psi optimum
        last = rows[-1]
        assert last["L"] >= 1 and max(abs(last[k] - last["psi-rect"]) for k in ("oracle", "stacked", "vanilla")) <= tol
    # On the 2-state model every stacked policy is enumerated, so its numbers are exact.
    assert all(r["stacked search"] == "brute force" for r in res["models"]["factor S=2 A=2"]["rows"])


def test_04_theory_vs_deep(tmp_path, monkeypatch):
    res, _ = run_notebook("04_theory_vs_deep", tmp_path, monkeypatch)
    folder = tmp_path / "04_theory_vs_deep"
    assert_figures(folder, ["training_curves", "theory_vs_deep"])
    assert (folder / "runs" / "TD3" / "done.json").is_file()
    exact = {r["agent"]: r for r in res["exact"]}
    assert {"TD3 (vanilla)", "TC-M2TD3 (vanilla)", "Oracle-TC-M2TD3 (oracle)"} <= set(exact)
    for name, r in exact.items():  # the exact optimum bounds every agent's exact worst case
        assert r["TC worst J"] <= res["optimum_J"] + res["tol"], name
        assert r["TC worst (gym)"] <= 0
        if "static worst J" in r:
            assert r["TC worst J"] <= r["static worst J"] + res["tol"], name  # a moving psi only helps nature
    for r in res["rollouts"]:  # the exact TC adversary, played in Pendulum-v1, lowers every agent's return
        assert r["return, exact TC adversary"] < r["return, psi fixed"] - 50, r
        assert r["worst episode, adversary"] <= r["return, exact TC adversary"], r


def test_05_ensembles(tmp_path, monkeypatch):
    pytest.importorskip("jax")
    res, _ = run_notebook("05_ensembles", tmp_path, monkeypatch)
    assert res["full"] is False
    assert_figures(tmp_path / "05_ensembles", ["conservatism_gaps", "l1_excess", "theorem2_tightness"])
    rows = res["conservatism"]
    assert len(rows) == 4 * len(res["radii"])
    for row in rows:  # psi-rect <= TC(L) <= static, TC non-increasing in L: claimed, so never failing
        assert row["psi-rect > TC"] == row["TC > static"] == row["TC rises with L"] == 0, row
        assert -2e-3 <= row["q5"] <= row["q50"] <= row["q95"] <= 1 + 2e-3, row
        if row["L"] == 0 and row["spread models"]:
            assert row["q5"] >= 1 - 2e-3, row  # nature cannot move: TC(0) is static
    for row in res["l1"]:  # rewards independent of psi: the covering L1 set is at most psi-rect
        if row["ensemble"] != "factor, r(s,a,psi)":
            assert row["exceeds"] == 0, row
    for row in res["theorem2"]:
        assert row["holds"] == 1.0 and 0 <= row["q5"] <= row["max"] <= 1 + 1e-9, row
