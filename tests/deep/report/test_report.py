import hashlib
import json
import shutil

import numpy as np
import pytest

from tcmdp.cli import main as cli_main
from tcmdp.deep.report.api import ReportOptions, build_report
from tcmdp.deep.report.figures import mean_static_grid
from tcmdp.deep.report.runs import collect_runs, load_run
from tcmdp.deep.report.tables import normalized_table, raw_table, to_markdown, unresolved_references
from tcmdp.io import atomic_write_json
from tests.fake_runs import TC_WORST, make_run, make_runs


@pytest.fixture
def fixture_runs(tmp_path):
    return make_runs(tmp_path)


def test_raw_and_normalized_tables_by_hand(fixture_runs):
    runs, warnings = collect_runs(fixture_runs)
    assert warnings == []
    raw = raw_table(runs, "tc_worst")
    # Sample standard deviations (ddof = 1): seeds 500 and 700.
    assert raw["TC-M2TD3"]["Hopper-v5"].mean == 600 and raw["TC-M2TD3"]["Hopper-v5"].std == pytest.approx(100 * 2**0.5)
    assert raw["M2TD3"]["Pendulum-v1"].n == 2
    table = normalized_table(runs, "tc_worst")
    # Hopper: TD3 mean 150, M2TD3 mean 350 -> (v - 150) / 200. TC-M2TD3 seeds 500, 700 -> 1.75, 2.75.
    assert table["TC-M2TD3"]["Hopper-v5"].mean == pytest.approx(2.25)
    assert table["TC-M2TD3"]["Hopper-v5"].std == pytest.approx(0.5 * 2**0.5)
    # Pendulum: TD3 -800, M2TD3 -400 -> (v + 800) / 400. -400, -200 -> 1.0, 1.5.
    assert table["TC-M2TD3"]["Pendulum-v1"].mean == pytest.approx(1.25)
    assert table["TC-M2TD3"]["Agg."].mean == pytest.approx((2.25 + 1.25) / 2)
    assert table["TD3"]["Hopper-v5"].mean == pytest.approx(0.0)
    assert table["M2TD3"]["Pendulum-v1"].mean == pytest.approx(1.0)
    assert not any(c.flagged for row in table.values() for c in row.values())


def test_report_renders_tables_and_figures(fixture_runs, tmp_path):
    out = tmp_path / "report"
    summary = build_report(fixture_runs, out, ReportOptions(bootstrap=200))
    md = (out / "tables.md").read_text()
    tex = (out / "tables.tex").read_text()
    assert "normalized time-constrained worst-case" in md and "IQM" in md and "fixed cosine adversary" in md
    assert md.index("Oracle-TC-RARL") < md.index("TC-M2TD3 |")
    # Hopper: the oracle (2.50) beats the best non-oracle (TC-M2TD3, 2.25): the latter is bold, the oracle italic.
    assert "| TC-M2TD3 | **2.25 ± 0.71** |" in md and "*2.50 (1 seed)*" in md and "**2.50" not in md
    assert "\\midrule" in tex and "\\textcolor[rgb]{0,0.5,0}{\\mathbf{2.25 \\pm 0.71}}" in tex
    assert "$\\mathbf{2.50}$ (1 seed)" in tex and "tab:normalized_static_worst" in tex
    # One seed per env has no spread and no bootstrap interval; the resamples are stated.
    assert "sample standard deviation over seeds (ddof = 1" in md and "(200 resamples)" in md
    assert "| *Oracle-TC-RARL* |" not in md and "– (one seed per env)" in md
    assert summary["warnings"] == []
    iqm_tc = summary["iqm"]["tc_worst"]["TC-M2TD3"]
    assert iqm_tc["low"] <= iqm_tc["iqm"] <= iqm_tc["high"]
    assert json.loads((out / "summary.json").read_text())["normalized"]["tc_worst"]["TD3"]["Hopper-v5"]["mean"] == 0
    names = {p.rsplit("/", 1)[-1] for p in summary["figures"]}
    # Paths relative to the report folder: a report copied together with its runs still names them.
    assert all(p.startswith("figures/") for p in summary["figures"])
    assert summary["runs"] and all(
        not p.startswith("/") and (out / p / "config.json").is_file() for p in summary["runs"]
    )
    for stem in (
        "training_curves",
        "fixed_adversaries",
        "adversary_curves",
        "adversary_held_out",
        "schedules_Hopper-v5",
        "static_grid_Hopper-v5",
        "static_grid_Pendulum-v1",
    ):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names
    assert all((out / "figures" / n).stat().st_size > 1000 for n in names)


def test_an_adversary_at_its_step_cap_is_flagged(tmp_path, capsys):
    runs = make_runs(tmp_path)
    make_run(tmp_path, "TD3", "Hopper-v5", 0, 100.0, stop_reason="cap")  # overwrites that run's results
    out = tmp_path / "report"
    cli_main(["report", *map(str, runs), "--out", str(out), "--bootstrap", "50", "--no-figures"])
    assert "hit its step cap" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    [warning] = summary["warnings"]
    assert "1 run(s) (TD3/Hopper-v5/seed 0)" in warning
    md, tex = (out / "tables.md").read_text(), (out / "tables.tex").read_text()
    # A footnote of both tc-worst tables (normalised and raw), of no other; Markdown also lists the warning.
    assert md.count("hit its step cap") == 3 and tex.count("hit its step cap") == 2


def test_normalized_tables_cover_each_env_with_its_references(tmp_path):
    # Pendulum-v1 has no M2TD3 run: Hopper's normalised and IQM tables are still written.
    values = {m: dict(per_env) for m, per_env in TC_WORST.items()}
    del values["M2TD3"]["Pendulum-v1"]
    summary = build_report(make_runs(tmp_path, values), tmp_path / "report", ReportOptions(bootstrap=50, figures=False))
    assert any("needs both TD3 and M2TD3" in w and "Pendulum-v1" in w for w in summary["warnings"])
    normalized = summary["normalized"]["tc_worst"]
    assert set(normalized["TC-M2TD3"]) == {"Hopper-v5", "Agg."}
    assert normalized["TC-M2TD3"]["Agg."]["mean"] == pytest.approx(2.25)
    assert "TC-M2TD3" in summary["iqm"]["tc_worst"]


def test_report_without_references_still_writes_raw_tables(tmp_path):
    runs = [make_run(tmp_path, "TC-RARL", "Hopper-v5", s, 100.0 + 2 * s) for s in range(2)]
    runs.append(make_run(tmp_path, "TD3", "Hopper-v5", 0, 50.0))
    summary = build_report(runs, tmp_path / "report", ReportOptions(bootstrap=50, figures=False))
    assert any("needs both TD3 and M2TD3" in w and "Hopper-v5" in w for w in summary["warnings"])
    assert summary["normalized"] == {}
    md = (tmp_path / "report" / "tables.md").read_text()
    assert "raw time-constrained worst-case" in md and "| TC-RARL | **101 ± 1** |" in md


def test_unresolved_references_rule():
    assert unresolved_references([100, 200], [300, 400]) is None  # gap 200, 2 SE 141
    assert "below two standard errors" in unresolved_references([100, 200], [200, 250])  # gap 75, 2 SE 112
    assert "spread unknown" in unresolved_references([100.0], [300.0, 310.0])


def test_small_denominator_is_flagged_not_printed_as_meaningful(tmp_path):
    # The demo's case: one seed per reference, a gap of 3 against returns of -1000: the score is flagged (†),
    # never bold, and kept out of Agg. and of the IQM.
    values = {
        "TD3": {"Hopper-v5": [100.0, 200.0], "Pendulum-v1": [-1000.0]},
        "M2TD3": {"Hopper-v5": [300.0, 400.0], "Pendulum-v1": [-997.0]},
        "TC-RARL": {"Hopper-v5": [500.0, 700.0], "Pendulum-v1": [-1170.0]},
    }
    out = tmp_path / "report"
    summary = build_report(make_runs(tmp_path, values), out, ReportOptions(bootstrap=50, figures=False))
    assert "spread unknown" in summary["flagged"]["tc_worst"]["Pendulum-v1"]
    assert "Hopper-v5" not in summary["flagged"]["tc_worst"]
    cell = summary["normalized"]["tc_worst"]["TC-RARL"]["Pendulum-v1"]
    assert cell["flagged"] and cell["mean"] == pytest.approx(-170 / 3)
    assert summary["normalized"]["tc_worst"]["TC-RARL"]["Agg."]["mean"] == pytest.approx(2.25)  # Hopper only
    md = (out / "tables.md").read_text()
    assert "-56.67 (1 seed) †" in md and "**-56.67" not in md
    assert "† Pendulum-v1: |v_M2TD3 - v_TD3| = 3 from 1 TD3 and 1 M2TD3 seed(s)" in md
    # The IQM of TC-RARL is that of its Hopper scores alone (1.75, 2.75).
    assert summary["iqm"]["tc_worst"]["TC-RARL"]["iqm"] == pytest.approx(2.25)


def test_stale_evaluation_is_excluded_with_a_warning(fixture_runs):
    stale = fixture_runs[0]
    (stale / "checkpoint.pt").write_bytes(b"trained further")
    runs, warnings = collect_runs(fixture_runs)
    assert str(stale) not in [str(r.path) for r in runs]
    assert any(f"{stale}/eval/tc_worst.json was computed for checkpoint.pt:" in w for w in warnings)
    assert any("no usable evaluation" in w and str(stale) in w for w in warnings)
    assert raw_table(runs, "tc_worst")["TD3"]["Hopper-v5"].n == 1


def test_evaluation_of_an_earlier_agent_file_is_stale(tmp_path):
    run = make_run(tmp_path, "TD3", "Hopper-v5", 0, 1.0)
    (run / "agents").mkdir()
    (run / "agents" / "agent-000001000.pt").write_bytes(b"step 1000")
    digest = hashlib.sha256(b"step 1000").hexdigest()[:16]
    result = json.loads((run / "eval" / "tc_worst.json").read_text())
    result["settings"]["agent"] = f"agent-000001000.pt:{digest}"
    atomic_write_json(run / "eval" / "tc_worst.json", result)
    assert "tc_worst" in collect_runs([run])[0][0].metrics
    (run / "agents" / "agent-000002000.pt").write_bytes(b"step 2000")  # trained further
    runs, warnings = collect_runs([run])
    assert "tc_worst" not in runs[0].metrics and "static_worst" in runs[0].metrics
    assert any("agent-000001000.pt" in w and "no longer the run's latest agent" in w for w in warnings)


def test_evaluation_without_agent_hash_is_excluded(tmp_path):
    good = make_run(tmp_path, "TD3", "Hopper-v5", 0, 1.0)
    old = make_run(tmp_path, "TD3", "Hopper-v5", 1, 2.0)
    result = json.loads((old / "eval" / "static.json").read_text())
    del result["settings"]["agent"]
    atomic_write_json(old / "eval" / "static.json", result)
    runs, warnings = collect_runs([good, old])
    assert any("static.json records no evaluated agent" in w for w in warnings)
    assert raw_table(runs, "static_worst")["TD3"]["Hopper-v5"].n == 1
    assert raw_table(runs, "tc_worst")["TD3"]["Hopper-v5"].n == 2


def test_same_directory_or_a_copy_counts_once(tmp_path):
    a = make_run(tmp_path, "TD3", "Hopper-v5", 0, 100.0)
    b = make_run(tmp_path, "TD3", "Hopper-v5", 1, 300.0)
    copy = tmp_path / "copy_of_a"
    shutil.copytree(a, copy)
    runs, warnings = collect_runs([a, a, tmp_path / "." / a.name, b, copy])
    cell = raw_table(runs, "tc_worst")["TD3"]["Hopper-v5"]
    assert (cell.n, cell.mean) == (2, 200.0)
    assert any("given 3 times: counted once" in w for w in warnings)
    assert any(str(copy) in w and "(a copy)" in w for w in warnings)


def test_evaluations_with_other_settings_are_not_averaged(tmp_path):
    runs = [make_run(tmp_path, "TD3", "Hopper-v5", s, 100.0 + s) for s in range(2)]
    small = make_run(tmp_path, "M2TD3", "Hopper-v5", 0, 300.0, grid_size=2)
    kept, warnings = collect_runs([*runs, small])
    assert "static_worst" not in next(r for r in kept if r.method == "M2TD3").metrics
    assert "tc_worst" in next(r for r in kept if r.method == "M2TD3").metrics  # other protocols unaffected
    assert any(str(small) in w and '"grid_size": 2' in w and "excluded" in w for w in warnings)
    assert "M2TD3" not in raw_table(kept, "static_worst")


def test_methods_trained_at_several_radii_are_separate_rows(tmp_path):
    dirs = [make_run(tmp_path, "TC-RARL", "Hopper-v5", 0, 100.0, radius=r, name=f"r{r}") for r in (0.001, 0.1)]
    dirs.append(make_run(tmp_path, "TD3", "Hopper-v5", 0, 50.0, radius=0.5))
    runs, _ = collect_runs(dirs)
    table = raw_table(runs, "tc_worst")
    assert set(table) == {"TC-RARL L=0.001", "TC-RARL L=0.1", "TD3"}
    md = to_markdown(table, "t")
    assert md.index("TC-RARL L=0.001") < md.index("TC-RARL L=0.1") < md.index("| TD3")


def _rows(tmp_path, *runs):
    """``raw_table`` rows of tc_worst (row -> env -> n) of runs given as (method, env, seed, config)."""
    dirs = [make_run(tmp_path, m, e, s, 10.0 * i, name=f"run{i}", config=c) for i, (m, e, s, c) in enumerate(runs)]
    table = raw_table(collect_runs(dirs)[0], "tc_worst")
    return {row: {env: cell.n for env, cell in cells.items()} for row, cells in table.items()}


def test_runs_of_one_method_under_different_settings_are_never_averaged_as_seeds(tmp_path):
    starts = [{"td3": {"learning_starts": n}} for n in (100, 150)]
    assert _rows(tmp_path / "a", *(("TD3", "Hopper-v5", 0, c) for c in starts)) == {
        "TD3 learning_starts=100": {"Hopper-v5": 1},
        "TD3 learning_starts=150": {"Hopper-v5": 1},
    }
    # Every setting that differs is named, the radius as L, in the row of a TC method.
    tc = [{"steps": st, "td3": {"tau": 0.005}} for st in (500, 1000)]
    rows = _rows(
        tmp_path / "b", ("TC-RARL", "Hopper-v5", 0, tc[0]), ("TC-RARL", "Hopper-v5", 1, {**tc[1], "radius": 0.1})
    )
    assert rows == {"TC-RARL L=0.001 steps=500": {"Hopper-v5": 1}, "TC-RARL L=0.1 steps=1000": {"Hopper-v5": 1}}
    md = to_markdown(raw_table(collect_runs(list((tmp_path / "b").iterdir()))[0], "tc_worst"), "t")
    assert md.index("TC-RARL L=0.001 steps=500") < md.index("TC-RARL L=0.1 steps=1000")
    # Two settings of max_episode_steps, one of them unset (None).
    limits = [{"max_episode_steps": None}, {"max_episode_steps": 100}]
    assert set(_rows(tmp_path / "c", *(("DR", "Hopper-v5", 0, c) for c in limits))) == {
        "DR max_episode_steps=None",
        "DR max_episode_steps=100",
    }


def test_seeds_devices_bookkeeping_and_other_envs_do_not_split_a_row(tmp_path):
    free = [  # every run's config.json has its own run_id
        {"device": "cpu", "log_every": 100, "checkpoint_every": 200, "metrics": "csv", "run_id": "a1"},
        {"device": "cuda", "log_every": 500, "checkpoint_every": 1000, "metrics": "jsonl", "run_id": "b2"},
    ]
    assert _rows(tmp_path / "a", *(("TD3", "Hopper-v5", s, c) for s, c in enumerate(free))) == {"TD3": {"Hopper-v5": 2}}
    # A setting that differs between envs only (each env's cell has one setting) keeps one row.
    per_env = [
        ("M2TD3", env, s, {"td3": {"learning_starts": n}})
        for env, n in (("Hopper-v5", 1000), ("Pendulum-v1", 100))
        for s in (0, 1)
    ]
    assert _rows(tmp_path / "b", *per_env) == {"M2TD3": {"Hopper-v5": 2, "Pendulum-v1": 2}}
    # A radius is a setting of a TC method only; once a method's runs differ in one env, all its rows say so.
    radii = [("TD3", "Hopper-v5", 0, {"radius": 0.5}), ("TD3", "Hopper-v5", 1, {"radius": 0.1})]
    mixed = [
        ("TC-M2TD3", env, 0, {"td3": {"tau": t}})
        for env, t in (("Hopper-v5", 0.01), ("Hopper-v5", 0.02), ("Pendulum-v1", 0.01))
    ]
    assert _rows(tmp_path / "c", *radii, *mixed) == {
        "TD3": {"Hopper-v5": 2},
        "TC-M2TD3 tau=0.01": {"Hopper-v5": 1, "Pendulum-v1": 1},
        "TC-M2TD3 tau=0.02": {"Hopper-v5": 1},
    }


def test_no_evaluated_run_is_an_error_with_exit_code_2(tmp_path, capsys):
    runs = [make_run(tmp_path, "DR", "Hopper-v5", 0, 1.0, with_eval=False)]
    assert load_run(runs[0]).metrics == {}
    with pytest.raises(ValueError, match="none of the 1 run directories has a usable evaluation"):
        collect_runs(runs)
    with pytest.raises(SystemExit) as exc:
        cli_main(["report", str(runs[0]), "--out", str(tmp_path / "report")])
    assert exc.value.code == 2
    assert "run 'tcmdp evaluate RUN_DIR' first" in capsys.readouterr().err
    assert not (tmp_path / "report" / "tables.md").exists()
    with pytest.raises(ValueError, match="has no config.json"):
        load_run(tmp_path / "nowhere")


def test_mean_static_grid_by_hand(tmp_path):
    dirs = [make_run(tmp_path, "TD3", "Pendulum-v1", s, v) for s, v in enumerate((0.0, 100.0))]
    runs, _ = collect_runs(dirs)
    axes, values = mean_static_grid(runs)
    np.testing.assert_allclose(axes[0], [0.5, 1.25, 2.0])
    # Mean of the two seeds' 0 and 100, minus 100 * (u_mass + u_length).
    assert values.shape == (3, 3)
    assert values[0, 0] == pytest.approx(50.0) and values[2, 1] == pytest.approx(50.0 - 150.0)
    assert np.unravel_index(np.argmin(values), values.shape) == (2, 2)


def test_each_nature_of_the_tc_worst_case_has_its_own_table(tmp_path):
    natures = {0: {"learned": 120.0, "planning": 100.0}, 1: {"learned": 180.0, "planning": 200.0}}
    runs = [make_run(tmp_path, "TD3", "Hopper-v5", s, min(n.values()), natures=n) for s, n in natures.items()]
    runs.append(make_run(tmp_path, "TD3", "Pendulum-v1", 0, -500.0))  # written before natures were recorded
    out = tmp_path / "report"
    summary = build_report(runs, out, ReportOptions(bootstrap=50, figures=False))
    assert summary["raw"]["tc_worst"]["TD3"]["Hopper-v5"]["mean"] == 140  # the lowest nature of each run: 100, 180
    assert summary["raw"]["tc_worst.learned"]["TD3"] == {
        "Hopper-v5": {"mean": 150, "std": pytest.approx(30 * 2**0.5), "n": 2, "flagged": False}
    }
    assert summary["raw"]["tc_worst.planning"]["TD3"]["Hopper-v5"]["mean"] == 150
    assert "Pendulum-v1" not in summary["raw"]["tc_worst.planning"]["TD3"]
    md = (out / "tables.md").read_text()
    # The per-nature tables follow the worst case's, whose footnote says which nature gave each run's number.
    worst = md.index("raw time-constrained worst-case")
    assert worst < md.index("against the learned nature alone") < md.index("static worst-case")
    assert "by run: learned in 1, planning in 1" in md[worst:]
