"""What a sweep runs: grids of envs x methods x seeds x any :class:`TrainConfig` / :class:`TD3Config` field, and
the evaluation sizes, from a preset or a TOML file.

A TOML spec (every key but ``envs``, ``methods`` and ``seeds`` optional)::

    name = "my-sweep"
    envs = ["Pendulum-v1"]
    methods = ["TD3", "M2TD3", "TC-M2TD3"]
    seeds = [0, 1, 2]
    steps = 20000                # any TrainConfig field; a list sweeps it
    radius = [0.001, 0.1]
    [td3]                        # any TD3Config field; a list sweeps it
    learning_starts = 1000
    [eval]                       # any ProtocolSizes field ('tcmdp evaluate' sizes, underscored)
    protocols = ["static", "fixed", "tc-worst"]
    grid_size = 10
    episodes = 5
    n_envs = 10                  # static grid points per shard task
    [[grid]]                     # more grids: each takes the top-level keys and overrides some
    name = "radius-ablation"
    methods = ["TC-RARL", "TC-M2TD3"]
    radius = [0.001, 0.01, 0.1]

Runs live in ``runs/ENV/METHOD[/FIELD=VALUE...]/seed-S`` (a field appears in the path when its grid sweeps it);
a run that two grids share (the same config) is trained once, under its first grid's name.
"""

from __future__ import annotations

import dataclasses
import itertools
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.evaluation.api import ProtocolSizes
from tcmdp.deep.evaluation.protocol import PROTOCOLS
from tcmdp.deep.methods import resolve_method
from tcmdp.deep.train import TrainConfig
from tcmdp.env_registry import ENV_NAMES

TRAIN_FIELDS = tuple(f.name for f in dataclasses.fields(TrainConfig) if f.name not in ("env", "method", "seed", "td3"))
TD3_FIELDS = tuple(f.name for f in dataclasses.fields(TD3Config))


def eval_defaults() -> dict[str, Any]:
    """The evaluation sizes a spec's ``[eval]`` table may set, with their defaults: the fields of
    :class:`~tcmdp.deep.evaluation.api.ProtocolSizes` (the sweep decides the other options per task)."""
    return dataclasses.asdict(ProtocolSizes())


@dataclass(frozen=True)
class Grid:
    """envs x methods x seeds x every list-valued field of ``train`` (TrainConfig) and ``td3`` (TD3Config)."""

    name: str
    envs: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    train: dict[str, Any] = field(default_factory=dict)
    td3: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.envs or not self.methods:
            raise ValueError(f"grid {self.name!r}: envs and methods must not be empty")
        unknown = [v for v in self.envs if v not in ENV_NAMES]
        if unknown:
            raise ValueError(f"grid {self.name!r}: envs {unknown} not known; choose from {list(ENV_NAMES)}")
        try:  # the registry's spelling of each method, whatever the letter case
            object.__setattr__(self, "methods", tuple(resolve_method(m).name for m in self.methods))
        except ValueError as exc:
            raise ValueError(f"grid {self.name!r}: methods: {exc}") from exc
        if not self.seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds):
            raise ValueError(f"grid {self.name!r}: seeds must be non-negative integers, got {list(self.seeds)!r}")
        for what, values, known in (("train", self.train, TRAIN_FIELDS), ("td3", self.td3, TD3_FIELDS)):
            unknown = sorted(set(values) - set(known))
            if unknown:
                raise ValueError(f"grid {self.name!r}: {unknown} are not {what} fields; known: {list(known)}")
            for key, value in values.items():
                if isinstance(value, list | tuple) and not value:
                    raise ValueError(f"grid {self.name!r}: {key} is an empty list")

    def swept(self) -> list[tuple[str, str, list]]:
        """``(section, field, values)`` of each field given as a list, in order."""
        return [
            (section, key, list(value))
            for section in ("train", "td3")
            for key, value in getattr(self, section).items()
            if isinstance(value, list | tuple)
        ]


@dataclass(frozen=True)
class SweepRun:
    """A run a sweep plans to train: where it lives, and its config as ``TrainConfig`` keyword arguments (the
    config is built in the task, so a bad one fails that task alone)."""

    key: str  # "ENV/METHOD[/FIELD=VALUE...]/seed-S", its path under DIR/runs
    config: dict[str, Any]
    grid: str
    labels: tuple[tuple[str, Any], ...]  # the swept fields' values (they split the grid's report)

    @property
    def steps(self) -> int:
        return int(self.config.get("steps", TrainConfig.steps))


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: its grids, and the evaluation options every run is evaluated with."""

    name: str
    grids: tuple[Grid, ...]
    eval: dict[str, Any] = field(default_factory=dict)
    protocols: tuple[str, ...] = PROTOCOLS

    def __post_init__(self) -> None:
        unknown = sorted(set(self.eval) - set(eval_defaults()))
        if unknown:
            raise ValueError(f"eval: {unknown} are not options of 'tcmdp evaluate'; known: {sorted(eval_defaults())}")
        bad = [p for p in self.protocols if p not in PROTOCOLS]
        if bad:
            raise ValueError(f"eval.protocols must be a list of {list(PROTOCOLS)} (or []), got {bad}")
        if len({g.name for g in self.grids}) != len(self.grids):
            raise ValueError(f"grid names must differ, got {[g.name for g in self.grids]}")

    def evaluation(self) -> dict[str, Any]:
        """Every evaluation size, the spec's values over :class:`~tcmdp.deep.evaluation.api.ProtocolSizes`' defaults."""
        return {**eval_defaults(), **self.eval}

    def runs(self) -> list[SweepRun]:
        """Every distinct run, in grid order (a config that two grids share is listed once, first name)."""
        seen: dict[str, SweepRun] = {}
        out: list[SweepRun] = []
        for grid in self.grids:
            swept = grid.swept()
            fixed_train = {k: v for k, v in grid.train.items() if not isinstance(v, list | tuple)}
            fixed_td3 = {k: v for k, v in grid.td3.items() if not isinstance(v, list | tuple)}
            for env, method, combo, seed in itertools.product(
                grid.envs, grid.methods, itertools.product(*(v for _, _, v in swept)), grid.seeds
            ):
                train, td3 = dict(fixed_train), dict(fixed_td3)
                for (section, key, _), value in zip(swept, combo):
                    (train if section == "train" else td3)[key] = value
                config = {"env": env, "method": method, "seed": seed, **train, "td3": td3}
                labels = tuple((key, value) for (_, key, _), value in zip(swept, combo))
                ident = repr(sorted((k, repr(v)) for k, v in {**config, "td3": sorted(td3.items())}.items()))
                if ident in seen:
                    run = seen[ident]
                    out.append(dataclasses.replace(run, grid=grid.name, labels=labels))
                    continue
                parts = [env, method, *(f"{k}={v}" for k, v in labels), f"seed-{seed}"]
                run = SweepRun("/".join(parts), config, grid.name, labels)
                seen[ident] = run
                out.append(run)
        return out

    def unique_runs(self) -> list[SweepRun]:
        """:meth:`runs` with each run directory once."""
        first: dict[str, SweepRun] = {}
        for run in self.runs():
            first.setdefault(run.key, run)
        return list(first.values())


def _grid(name: str, table: dict[str, Any], base: dict[str, Any]) -> Grid:
    merged = {**base, **table}
    td3 = {**base.get("td3", {}), **table.get("td3", {})}
    missing = [k for k in ("envs", "methods", "seeds") if k not in merged]
    if missing:
        raise ValueError(f"grid {name!r}: {missing} missing")
    train = {k: v for k, v in merged.items() if k not in ("name", "envs", "methods", "seeds", "td3", "grid", "eval")}
    return Grid(
        name,
        tuple(_as_list(merged["envs"])),
        tuple(_as_list(merged["methods"])),
        tuple(_as_list(merged["seeds"])),
        train,
        td3,
    )


def _as_list(value: Any) -> list:
    return list(value) if isinstance(value, list | tuple) else [value]


def spec_from_toml(path: str | Path) -> SweepSpec:
    """The :class:`SweepSpec` of a TOML file (format in this module's docstring)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"spec {str(path)!r} is not valid TOML: {exc}") from exc
    evaluation = dict(data.pop("eval", {}))
    protocols = tuple(_as_list(evaluation.pop("protocols", list(PROTOCOLS))))
    tables = data.pop("grid", [])
    name = data.pop("name", path.stem)
    grids = [_grid(t.get("name", f"grid-{i}"), t, data) for i, t in enumerate(tables, 1)] if tables else []
    if not tables or any(k in data for k in ("envs", "methods", "seeds")):
        grids.insert(0, _grid("main", {}, data))
    return SweepSpec(str(name), tuple(grids), evaluation, protocols)
