"""Sweep specs and presets (no Ray): grid expansion, run names, TOML errors, presets that expand into valid
configs, an unwritable --out, and the trainer's exact resume between episodes that a retried task relies on."""

from __future__ import annotations

import dataclasses
import json
import signal
import types
from pathlib import Path

import pytest
import torch

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.evaluation.api import ProtocolSettings
from tcmdp.deep.sweep import PRESETS, Grid, SweepSpec, spec_from_toml
from tcmdp.deep.sweep.engine import build_tasks
from tcmdp.deep.sweep.grid_reports import report_dir
from tcmdp.deep.sweep.presets import TC_ABLATION
from tcmdp.deep.sweep.tasks import OutNotWritable, begin, read_record
from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir


def _write(tmp_path, text):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_toml_grid_expands_lists_and_shares_runs_between_grids(tmp_path):
    spec = spec_from_toml(
        _write(
            tmp_path,
            """
envs = ["Pendulum-v1"]
methods = ["TD3", "tc-rarl"]
seeds = [0, 1]
steps = 500
radius = 0.001
[td3]
learning_starts = 100
[eval]
grid_size = 3
natures = "planning"
planning_horizon = 5
protocols = ["static", "fixed"]
[[grid]]
name = "ablation"
methods = ["TC-RARL"]
seeds = [0]
radius = [0.001, 0.1]
""",
        )
    )
    assert [g.name for g in spec.grids] == ["main", "ablation"]
    keys = [r.key for r in spec.unique_runs()]
    assert keys == [
        "Pendulum-v1/TD3/seed-0",
        "Pendulum-v1/TD3/seed-1",
        "Pendulum-v1/TC-RARL/seed-0",
        "Pendulum-v1/TC-RARL/seed-1",
        "Pendulum-v1/TC-RARL/radius=0.1/seed-0",  # radius=0.001 is the main grid's run, trained once
    ]
    ablation = [r for r in spec.runs() if r.grid == "ablation"]
    assert [r.key for r in ablation] == ["Pendulum-v1/TC-RARL/seed-0", "Pendulum-v1/TC-RARL/radius=0.1/seed-0"]
    assert ablation[1].config == {
        "env": "Pendulum-v1",
        "method": "TC-RARL",
        "seed": 0,
        "steps": 500,
        "radius": 0.1,
        "td3": {"learning_starts": 100},
    }
    assert spec.evaluation()["grid_size"] == 3 and spec.evaluation()["episodes"] == 5  # ProtocolSettings default
    assert (spec.evaluation()["natures"], spec.evaluation()["planning_horizon"]) == ("planning", 5)
    TrainConfig(**ablation[1].config)  # a valid config
    # Static grid: 3^2 = 9 points in chunks of n_envs (default 50): one chunk, so no shard tasks.
    kinds = [t.kind for t in build_tasks(spec, tmp_path, "cpu") if t.run.key == keys[0]]
    assert kinds == ["train", "static", "fixed"]


def test_static_grid_is_split_into_shard_tasks(tmp_path):
    spec = SweepSpec("s", (Grid("main", ("Pendulum-v1",), ("TD3",), (0,)),), {"grid_size": 5, "n_envs": 10})
    ids = [t.id for t in build_tasks(spec, tmp_path, "cpu")]
    run = "Pendulum-v1/TD3/seed-0"
    assert ids == [f"train:{run}", *(f"static[{s}]:{run}" for s in (0, 10, 20)), f"static:{run}"] + [
        f"fixed:{run}",
        f"tc-worst:{run}",
    ]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('envs = ["Pendulum-v1"]\nmethods = ["TD4"]\nseeds = [0]', "methods: .*TD4"),
        ('envs = ["Pendulum-v2"]\nmethods = ["TD3"]\nseeds = [0]', "envs ['Pendulum-v2'] not known"),
        ('envs = ["Pendulum-v1"]\nmethods = ["TD3"]\nseeds = [0]\nstepz = 3', "['stepz'] are not train fields"),
        ('envs = ["Pendulum-v1"]\nmethods = ["TD3"]\nseeds = [0]\n[td3]\nlr = 3', "['lr'] are not td3 fields"),
        ('envs = ["Pendulum-v1"]\nmethods = ["TD3"]\nseeds = [-1]', "seeds must be non-negative integers"),
        ('envs = ["Pendulum-v1"]\nmethods = ["TD3"]', "['seeds'] missing"),
        ('envs = ["Pendulum-v1"]\nmethods = ["TD3"]\nseeds = [0]\n[eval]\ngrid = 3', "['grid'] are not options"),
        ('envs = ["Pendulum-v1"]\nmethods = ["TD3"]\nseeds = [0]\n[eval]\nnatures = "exact"', "natures must name"),
        ('envs = ["Pendulum-v1"]\nmethods = ["TD3"]\nseeds = [0]\nradius = []', "radius is an empty list"),
        ("envs = [", "is not valid TOML"),
    ],
)
def test_bad_specs_name_the_field(tmp_path, text, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        spec_from_toml(_write(tmp_path, text))


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_expands_into_valid_train_configs(name):
    runs = PRESETS[name].unique_runs()
    assert runs and len({r.key for r in runs}) == len(runs)
    for run in runs:
        TrainConfig(**run.config)


def test_a_worker_that_cannot_write_out_says_so(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutNotWritable, match="cannot write --out .*filesystem every worker sees"):
        begin(blocker / "sweep", "train:x")
    record = begin(tmp_path / "sweep", "train:x")
    assert record["attempt"] == 1 and begin(tmp_path / "sweep", "train:x")["attempt"] == 2
    assert read_record(tmp_path / "sweep", "train:x")["attempt"] == 2


def _rows(path):
    return [{k: v for k, v in json.loads(line).items() if k != "sps"} for line in path.read_text().splitlines()]


def test_resume_between_episodes_replays_the_uninterrupted_run(tmp_path):
    torch.set_num_threads(1)
    td3 = TD3Config(learning_starts=100, batch_size=32, hidden=32)
    cfg = TrainConfig(
        env="Pendulum-v1", method="TC-RARL", steps=600, td3=td3, log_every=100, checkpoint_every=200, metrics="jsonl"
    )
    whole = Trainer(cfg, prepare_run_dir(tmp_path / "whole", cfg), progress=False)
    whole.run()

    def stop(trainer, row):
        if trainer.step == 400:  # just after the checkpoint at the end of the second 200-step episode
            trainer.stop(signal.SIGTERM)

    Trainer(cfg, prepare_run_dir(tmp_path / "cut", cfg), progress=False).run(callback=stop)
    resumed = Trainer(cfg, tmp_path / "cut", resume=True, progress=False)
    assert resumed.step == 400 and resumed.run() == "done"
    assert _rows(tmp_path / "cut" / "metrics.jsonl") == _rows(tmp_path / "whole" / "metrics.jsonl")
    for a, b in zip(whole.agent.core.actor.parameters(), resumed.agent.core.actor.parameters()):
        assert torch.equal(a, b)


@pytest.mark.parametrize("method", ["Oracle-RARL", "Stacked-TC-M2TD3"])
def test_training_a_finished_run_on_is_training_it_longer_at_once(tmp_path, method):
    # What lets the pendulum preset's longer budgets reuse the shorter runs of methods without a schedule over
    # the run's total steps (docs/sweep.md): 400 steps, then on to 600, is the 600-step run.
    torch.set_num_threads(1)
    td3 = TD3Config(learning_starts=100, batch_size=32, hidden=32)
    longer = TrainConfig(
        env="Pendulum-v1", method=method, steps=600, td3=td3, log_every=100, checkpoint_every=200, metrics="jsonl"
    )
    shorter = TrainConfig(**{**longer.to_json(), "td3": td3, "steps": 400})
    whole = Trainer(longer, prepare_run_dir(tmp_path / "whole", longer), progress=False)
    whole.run()
    assert Trainer(shorter, prepare_run_dir(tmp_path / "on", shorter), progress=False).run() == "done"
    on = Trainer(longer, tmp_path / "on", resume=True, progress=False)
    assert on.step == 400 and on.run() == "done"
    assert _rows(tmp_path / "on" / "metrics.jsonl") == _rows(tmp_path / "whole" / "metrics.jsonl")
    for a, b in zip(whole.agent.core.actor.parameters(), on.agent.core.actor.parameters(), strict=True):
        assert torch.equal(a, b)


def test_trainings_come_in_waves_of_seeds(tmp_path):
    spec = SweepSpec(
        "waves",
        (
            Grid("a", ("Pendulum-v1",), ("TD3", "DR"), (0, 1, 2), train={"steps": 10}, td3={"learning_starts": 5}),
            Grid("b", ("Pendulum-v1",), ("M2TD3",), (0,), train={"steps": 10}, td3={"learning_starts": 5}),
        ),
    )
    trains = [t.run.key for t in build_tasks(spec, tmp_path, "cpu") if t.kind == "train"]
    assert trains == [
        "Pendulum-v1/TD3/seed-0",
        "Pendulum-v1/DR/seed-0",
        "Pendulum-v1/M2TD3/seed-0",
        "Pendulum-v1/TD3/seed-1",
        "Pendulum-v1/DR/seed-1",
        "Pendulum-v1/TD3/seed-2",
        "Pendulum-v1/DR/seed-2",
    ]


def test_a_wave_of_seeds_plans_the_whole_specs_runs():
    whole = PRESETS["pendulum"]
    every = {r.key: (r.config, r.grid) for r in whole.unique_runs()}
    wave = whole.restricted("0-2,5", "main,40k,60k")
    runs = wave.runs()
    assert {r.config["seed"] for r in runs} == {0, 1, 2, 5}
    assert {r.grid for r in runs} == {"main", "40k", "60k"}
    assert len(runs) == 12 * 4
    # Same directory, same config: the whole spec's later sweep finds the wave's runs finished.
    assert all(every[r.key] == (r.config, r.grid) for r in runs)
    # The budget sweep's runs are the study's seeds 0-2.
    budget = {r.key: r.config for r in PRESETS["pendulum-budget"].runs()}
    assert budget == {r.key: r.config for r in whole.restricted("0-2", "main,40k,60k").runs()}


def test_the_hopper_study_trains_every_method_at_one_budget_and_its_budget_wave_is_seed_0():
    hopper = PRESETS["hopper"]
    runs = hopper.runs()
    assert len(runs) == 6 * 5 and {r.config["env"] for r in runs} == {"Hopper-v5"}
    assert {r.config["steps"] for r in runs} == {200_000}  # equal budgets, as the paper trains
    assert {(r.config["radius"], r.config["radius_units"]) for r in runs} == {(0.001, "raw")}
    assert {r.config["td3"]["learning_starts"] for r in runs} == {25_000}
    assert hopper.evaluation()["adversary_radius"] == 0.001 and hopper.protocols == ("static", "fixed", "tc-worst")
    budget = {r.key: r.config for r in PRESETS["hopper-budget"].runs()}
    assert PRESETS["hopper-budget"].protocols == ()
    assert budget == {r.key: r.config for r in hopper.restricted("0").runs()}


@pytest.mark.parametrize(
    ("seeds", "grids", "message"),
    [
        ("0-x", None, "--seeds '0-x': '0-x' is not a seed or a range like 0-2"),
        ("3-1", None, "the range '3-1' is empty"),
        ("42", None, "leave no run of spec 'pendulum'"),
        (None, "main,mian", "['mian'] not among ['main', '40k', '60k', 'radius-ablation']"),
    ],
)
def test_a_bad_wave_names_what_is_wrong(seeds, grids, message):
    with pytest.raises(ValueError) as info:
        PRESETS["pendulum"].restricted(seeds, grids)
    assert message in str(info.value)


def test_a_grid_swept_alone_keeps_the_directories_of_the_runs_it_shares(tmp_path):
    # The radius ablation's first radius is the main grid's run: swept without the main grid, it must still be
    # that run (found finished), not a second training under radius=... .
    whole = PRESETS["pendulum"]
    every = {r.key for r in whole.unique_runs()}
    alone = whole.restricted("0", "radius-ablation").unique_runs()
    assert len(alone) == 12 and {r.key for r in alone} <= every
    shared = [r.key for r in alone if "radius=" not in r.key]
    assert sorted(shared) == [f"Pendulum-v1/{m}/seed-0" for m in sorted(TC_ABLATION)]
    assert all(r.grid == "radius-ablation" for r in alone)
    # Its report goes beside the main one, not over it.
    wave = types.SimpleNamespace(spec=whole.restricted("0", "radius-ablation"), out=tmp_path)
    assert report_dir(wave, "radius-ablation") == tmp_path / "report-radius-ablation"
    assert report_dir(types.SimpleNamespace(spec=whole, out=tmp_path), "main") == tmp_path / "report"


def test_a_wave_keeps_a_grid_only_with_its_seeds():
    wave = PRESETS["pendulum"].restricted("0")
    assert [g.name for g in wave.grids] == ["main", "40k", "60k", "radius-ablation"]
    assert [g.name for g in PRESETS["pendulum"].restricted("1").grids] == ["main", "40k", "60k"]


def test_a_grid_joins_an_earlier_grids_report(tmp_path):
    spec = spec_from_toml(
        _write(
            tmp_path,
            """
envs = ["Pendulum-v1"]
methods = ["TD3"]
seeds = [0]
steps = 500
[td3]
learning_starts = 100
[[grid]]
name = "long"
methods = ["M2TD3"]
steps = 1000
report = "main"
""",
        )
    )
    assert [(g.name, g.report) for g in spec.grids] == [("main", None), ("long", "main")]
    assert spec.restricted(grids="long").grids[0].report is None
    grids = (Grid("a", ("Pendulum-v1",), ("TD3",), (0,)), Grid("b", ("Pendulum-v1",), ("DR",), (0,), report="mian"))
    with pytest.raises(ValueError, match=r"report 'mian' must name an earlier grid with its own report, one of \['a"):
        SweepSpec("x", grids)


ARCHIVE = Path(__file__).resolve().parents[3] / "paper_figures" / "results" / "pendulum"


@pytest.mark.skipif(not (ARCHIVE / "runs").is_dir(), reason="no committed archive of the pendulum study")
def test_the_pendulum_presets_eval_table_builds_the_adversary_its_archive_recorded():
    # The flat [eval] keys (adversary_steps, natures, planning_horizon, ...) nest into ProtocolSettings.adversary; the
    # adversary they build is the one whose settings each archived TC worst case recorded, so none is recomputed.
    assert json.loads((ARCHIVE / "sweep.json").read_text())["spec"] == "pendulum"
    built = json.loads(
        json.dumps(dataclasses.asdict(ProtocolSettings.from_flat(PRESETS["pendulum"].evaluation()).adversary))
    )
    files = sorted((ARCHIVE / "runs").rglob("tc_worst.json"))
    for path in files:
        recorded = json.loads(path.read_text())["settings"]
        same = {k: recorded[k] for k in built if k in recorded}
        assert len(same) >= 12 and same == {k: built[k] for k in same}, path
    assert files
