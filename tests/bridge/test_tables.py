"""tcmdp.bridge.tables: exact TC worst cases of tabular policies beside the exact optima."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from paper_figures import bridge as bridge_cli
from tcmdp import Ball
from tcmdp.bridge import policy as analysis
from tcmdp.bridge import tables as bridge
from tcmdp.theory import TC, PendulumConfig, PsiRect, make_pendulum, solve

TINY = PendulumConfig(n_theta=5, n_thdot=5, n_torque=3, n_psi=3)
TOL = 1e-6


@pytest.fixture(scope="module")
def mdp():
    return make_pendulum(TINY)


def test_resolvable_radii_are_the_multiples_of_the_grid_spacing(mdp):
    assert bridge.resolvable_radii(mdp) == [0.0, 0.5, 1.0]
    finer = make_pendulum(PendulumConfig(n_theta=5, n_thdot=5, n_torque=3, n_psi=(3, 5)))
    assert bridge.resolvable_radii(finer) == [0.0, 0.25, 0.5, 0.75, 1.0]


def test_bridge_rows_solve_every_agent_on_one_blas_thread(mdp, monkeypatch):
    # As a Ray worker does: a BLAS on every core sums in another order, and the rows' last digits would differ
    # from the archive's with the machine's number of cores.
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads() -> dict[str, int]:
        return {p["filepath"]: p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}

    seen, solve_agent = [], bridge.agent_rows

    def spy(*args, **kwargs):
        seen.append(blas_threads())
        return solve_agent(*args, **kwargs)

    monkeypatch.setattr(bridge, "agent_rows", spy)
    policy = solve(PsiRect(mdp), tol=TOL).decision[0]
    # The tests' conftest puts the BLAS on one thread already: on two here, so that only bridge_rows' own limit
    # brings it back to one (a BLAS loaded with a cap of one thread, as some are under the whole suite, stays
    # there and tells nothing).
    with threadpool_limits(limits=2, user_api="blas"):
        raised = [lib for lib, n in blas_threads().items() if n == 2]
        if not raised:
            pytest.skip("no BLAS here runs on two threads")
        rows = bridge.bridge_rows(mdp, {"a": policy, "b": policy}, radii=[0.0], tol=TOL, progress=False)
    assert len(rows) == 2 and len(seen) == 2
    assert all(threads[lib] == 1 for threads in seen for lib in raised), (raised, seen)


def test_the_bridge_figure_keeps_a_methods_colour_over_its_training_radii():
    # A radius ablation's agents: one colour per method, solid at its smallest radius, then dashed and dotted.
    def row(method, trained, L, J):
        return {
            "agent": f"{method}/{trained}",
            "method": method,
            "trained_L": trained,
            "L": L,
            "agent_J": J,
            "agent_gym": J,
            "tc_optimum_J": 70.0,
            "tc_optimum_gym": 70.0,
            "psi_rect_J": 50.0,
        }

    rows = [
        row(m, t, L, 60.0 - L)
        for m, t in (("TD3", None), ("TC-RARL", 0.1), ("TC-RARL", 0.01), ("TC-RARL", 1.0))
        for L in (0.0, 1.0)
    ]
    fig = bridge.plot_bridge(rows)
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    styles = {k: (lines[k].get_color(), lines[k].get_linestyle()) for k in lines if k.startswith(("TD3", "TC-"))}
    rarl = [styles[f"TC-RARL (trained L={t:.2g})"] for t in (0.01, 0.1, 1.0)]
    assert [ls for _, ls in rarl] == ["-", "--", ":"] and len({c for c, _ in rarl}) == 1
    assert styles["TD3"][1] == "-" and styles["TD3"][0] != rarl[0][0]


def test_bridge_rows_on_exact_policies(mdp):
    tc_half = solve(TC(mdp, Ball(0.5)), tol=TOL).decision.actions  # the oracle optimum at L = 0.5
    psi_rect = solve(PsiRect(mdp), tol=TOL).decision[0]  # a vanilla policy
    rows = bridge.bridge_rows(mdp, {"tc": tc_half, "rect": psi_rect}, tol=TOL, progress=False)
    assert [r["L"] for r in rows] == [0.0, 0.5, 1.0] * 2
    by = {(r["agent"], r["L"]): r for r in rows}
    for r in rows:
        # No policy beats the TC optimum, which (nature having fewer options) is above the psi-rect optimum.
        assert r["agent_J"] <= r["tc_optimum_J"] + 1e-4
        assert r["psi_rect_J"] <= r["tc_optimum_J"] + 1e-4
        assert r["agent_gym"] == pytest.approx(analysis.to_gym_return(mdp, r["agent_J"]))
    # The optimum at 0.5 is attained by its own policy; at L = 0 nature only picks psi_0: the static worst case.
    assert by[("tc", 0.5)]["agent_J"] == pytest.approx(by[("tc", 0.5)]["tc_optimum_J"], abs=1e-4)
    for name in ("tc", "rect"):
        assert by[(name, 0.0)]["agent_J"] == pytest.approx(by[(name, 0.0)]["static_worst_J"], abs=1e-4)
        values = [by[(name, L)]["agent_J"] for L in (0.0, 0.5, 1.0)]
        assert np.all(np.diff(values) <= 1e-4), "a larger ball can only lower the worst case"


def test_trained_radius_reads_the_units(tmp_path, mdp):
    def run(**config):
        path = tmp_path / str(len(list(tmp_path.iterdir())))
        path.mkdir()
        (path / "config.json").write_text(json.dumps({"env": "Pendulum-v1", "seed": 0, **config}))
        return path

    assert bridge.trained_radius(run(method="TC-RARL", radius=0.3, radius_units="raw"), mdp) == pytest.approx(0.2)
    assert bridge.trained_radius(run(method="TC-RARL", radius=0.3, radius_units="normalized"), mdp) == 0.3
    assert bridge.trained_radius(run(method="Oracle-TC-M2TD3", radius=0.3), mdp) == 0.3  # older runs: normalised
    assert bridge.trained_radius(run(method="TD3", radius=0.3), mdp) is None


@pytest.fixture
def one_torch_thread():
    # torch's idle worker threads spin on a loaded machine: one thread trains this tiny run 15x faster here.
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.slow
def test_bridge_on_a_tiny_trained_run(tmp_path, mdp, one_torch_thread):
    run = analysis.train_pendulum_agent("TC-RARL", 300, tmp_path / "run", radius=0.5, learning_starts=150)
    out = tmp_path / "bridge"
    args = [str(run), "--out", str(out), "--n-theta", "5", "--n-thdot", "5", "--n-torque", "3", "--n-psi", "3"]
    assert bridge_cli.main([*args, "--tol", "1e-4"]) == 0
    rows = list(csv.DictReader((out / "bridge.csv").open()))
    assert [float(r["L"]) for r in rows] == [0.0, 0.5, 1.0]
    assert {r["method"] for r in rows} == {"TC-RARL"}
    assert float(rows[0]["trained_L"]) == pytest.approx(bridge.trained_radius(run, mdp))
    for r in rows:
        assert float(r["agent_J"]) <= float(r["tc_optimum_J"]) + 1e-3
    assert json.loads((out / "bridge.json").read_text())["settings"]["radii"] == [0.0, 0.5, 1.0]
    assert (out / "bridge.png").stat().st_size > 1000 and (out / "bridge.pdf").is_file()
    assert [r["method"] for r in csv.DictReader((out / "summary.csv").open())] == ["TC-RARL (trained L=0.5)"] * 3
    # A second run with the same settings reads the cached rows; other radii are solved again, here on Ray.
    (cache,) = (out / "agents").iterdir()
    before = cache.stat().st_mtime_ns
    assert bridge_cli.main([*args, "--tol", "1e-4"]) == 0 and cache.stat().st_mtime_ns == before
    # Kept rows whose optima were solved elsewhere take this bridge's, and are kept so; the agent's own stay.
    stale = json.loads(cache.read_text())
    for row in stale["rows"]:
        row["tc_optimum_J"], row["psi_rect_J"], row["agent_J"] = row["tc_optimum_J"] + 0.5, -1.0, row["agent_J"] - 0.25
    cache.write_text(json.dumps(stale))
    assert bridge_cli.main([*args, "--tol", "1e-4"]) == 0
    patched = list(csv.DictReader((out / "bridge.csv").open()))
    for key in ("tc_optimum_J", "psi_rect_J", "tc_optimum_gym", "psi_rect_gym"):
        assert [r[key] for r in patched] == [r[key] for r in rows], key
    assert [float(r["agent_J"]) for r in patched] == pytest.approx([float(r["agent_J"]) - 0.25 for r in rows], abs=2e-3)
    assert json.loads(cache.read_text())["rows"] == json.loads((out / "bridge.json").read_text())["rows"]
    assert bridge_cli.main([*args, "--tol", "1e-4", "--radii", "0.5,0", "--workers", "2"]) == 0
    again = {float(r["L"]): r for r in csv.DictReader((out / "bridge.csv").open())}
    assert sorted(again) == [0.0, 0.5]
    assert float(again[0.5]["agent_J"]) == pytest.approx(float(rows[1]["agent_J"]), abs=1e-9)
    for flag, value in (("--radii", "-1"), ("--radii", "a,b"), ("--workers", "0")):
        with pytest.raises(SystemExit) as exc:
            bridge_cli.main([*args, flag, value])
        assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        bridge_cli.main([str(tmp_path), "--out", str(out)])  # not a run directory
    assert exc.value.code == 2


@pytest.mark.slow
def test_kept_rows_follow_the_run_to_another_folder_and_an_archived_copy(tmp_path, mdp, one_torch_thread, monkeypatch):
    import shutil

    from tcmdp.deep.train.checkpoint import agent_file, write_actor_file

    trained = analysis.train_pendulum_agent("TD3", 300, tmp_path / "trained", radius=0.5, learning_starts=150)
    small = {"n_theta": 5, "n_thdot": 5, "n_torque": 3, "n_psi": 3, "tol": 1e-4}
    here, there = tmp_path / "here", tmp_path / "there"
    shutil.copytree(trained, here / "runs" / "TD3")
    made = bridge.run_bridge([here / "runs" / "TD3"], here / "bridge", progress=False, root=here, **small)
    # The same run archived elsewhere, cut to its actor (as the Pendulum-v1 archive keeps it), with the kept rows.
    shutil.copytree(trained, there / "runs" / "TD3", ignore=shutil.ignore_patterns("agent-*.pt"))
    latest = agent_file(trained, None)
    write_actor_file(latest, there / "runs" / "TD3" / "agents" / latest.name)
    shutil.copytree(here / "bridge" / "agents", there / "bridge" / "agents")

    def solved(*args):
        raise AssertionError("solved again")

    monkeypatch.setattr(bridge, "_run_rows", solved)
    again = bridge.run_bridge([there / "runs" / "TD3"], there / "bridge", progress=False, root=there, **small)
    for a, b in zip(made, again, strict=True):
        if a.suffix in (".csv", ".md", ".json"):
            assert a.read_text() == b.read_text(), a.name
    # Rows kept for another name or another agent are not this run's: solved again.
    with pytest.raises(AssertionError, match="solved again"):
        bridge.run_bridge([there / "runs" / "TD3"], there / "bridge", progress=False, root=tmp_path, **small)
    (cache,) = (there / "bridge" / "agents").iterdir()
    cache.write_text(json.dumps({**json.loads(cache.read_text()), "agent": "agent-000000300.pt:0123456789abcdef"}))
    with pytest.raises(AssertionError, match="solved again"):
        bridge.run_bridge([there / "runs" / "TD3"], there / "bridge", progress=False, root=there, **small)


def test_summary_groups_seeds_by_method_and_training_radius():
    def row(method, seed, L, J, trained=None):
        return {
            "agent": f"{method}/{seed}/{trained}",
            "method": method,
            "seed": seed,
            "trained_L": trained,
            "L": L,
            "agent_J": J,
            "agent_gym": -J,
            "tc_optimum_J": 10.0 + L,
            "tc_optimum_gym": -10.0,
            "psi_rect_J": 5.0,
        }

    rows = [row("TD3", 0, 0.0, 6.0), row("TD3", 1, 0.0, 8.0), row("TD3", 0, 0.1, 4.0), row("TD3", 1, 0.1, 2.0)]
    rows += [row("TC-RARL", 0, 0.0, 9.0, 0.001), row("TC-RARL", 0, 0.0, 6.5, 0.1)]
    summary = {(r["method"], r["L"]): r for r in bridge.summarise(rows)}
    assert set(summary) == {
        ("TD3", 0.0),
        ("TD3", 0.1),
        ("TC-RARL (trained L=0.001)", 0.0),
        ("TC-RARL (trained L=0.1)", 0.0),
    }
    td3 = summary[("TD3", 0.1)]
    assert (td3["seeds"], td3["agent_J_mean"], td3["agent_J_min"], td3["agent_J_max"]) == (2, 3.0, 2.0, 4.0)
    assert td3["agent_gym_mean"] == -3.0 and td3["tc_optimum_J"] == 10.1
    # Rows by radius, then best mean first.
    assert [r["method"] for r in bridge.summarise(rows)][:3] == [
        "TC-RARL (trained L=0.001)",
        "TD3",
        "TC-RARL (trained L=0.1)",
    ]
