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
    [eval]                       # any 'tcmdp evaluate' size, underscored (ProtocolSettings.from_flat)
    protocols = ["static", "fixed", "tc-worst"]
    grid_size = 10
    episodes = 5
    n_envs = 10                  # static grid points per shard task
    [[grid]]                     # more grids: each takes the top-level keys and overrides some
    name = "radius-ablation"
    methods = ["TC-RARL", "TC-M2TD3"]
    radius = [0.001, 0.01, 0.1]
    [[grid]]
    name = "long"                # more steps for some methods, in the first grid's report
    methods = ["M2TD3"]
    steps = 40000
    report = "main"

Runs live in ``runs/ENV/METHOD[/FIELD=VALUE...]/seed-S`` (a field appears in the path when its grid sweeps it);
a run that two grids share (the same config) is trained once, under its first grid's name.

A spec is checked whole when it is made: every field's name, type and range, every run a grid makes, and every
value that names a directory (a swept ``VALUE``, a grid's ``report-NAME``) as one plain path part, so that
nothing a sweep writes leaves ``--out``. :class:`SpecError` lists every problem, one line each.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import sys
import typing
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from tcmdp.deep.agents import TD3Config
from tcmdp.deep.evaluation.api import ProtocolSettings, check_sizes_for
from tcmdp.deep.evaluation.protocol import PROTOCOLS
from tcmdp.deep.methods import resolve_method
from tcmdp.deep.train import TrainConfig
from tcmdp.env_registry import ENV_NAMES
from tcmdp.options import flat_fields, scalar_type

# Fields of TrainConfig a spec does not set as such: its grid's axes, and the sweep's --device option.
SET_ELSEWHERE = {"env": "envs", "method": "methods", "seed": "seeds", "device": "the --device option of tcmdp sweep"}
TRAIN_FIELDS = tuple(f.name for f in dataclasses.fields(TrainConfig) if f.name not in (*SET_ELSEWHERE, "td3"))
TD3_FIELDS = tuple(f.name for f in dataclasses.fields(TD3Config))
_HINTS = {"train": typing.get_type_hints(TrainConfig), "td3": typing.get_type_hints(TD3Config)}


class SpecError(ValueError):
    """Every problem found in a spec, one line each (``problems``), raised before anything runs."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        head = [] if len(self.problems) == 1 else [f"{len(self.problems)} problems in the spec, one a line:"]
        super().__init__("\n".join(head + self.problems))


def path_part_problem(part: str) -> str | None:
    """Why ``part`` cannot be one component of a path under ``--out`` (``None`` if it can): it must be a plain
    name, so that every file a sweep writes stays inside its directory.

    Parameters
    ----------
    part
        A run directory's component (``radius=0.1``) or a report's folder name.

    Returns
    -------
    str or None
        ``"is empty"``, ``"holds a NUL byte"``, ``"holds a path separator"``, ``"is '.' or '..'"`` or
        ``"is longer than 255 bytes"``; ``None`` for a plain name.
    """
    if not part:
        return "is empty"
    if "\0" in part:
        return "holds a NUL byte"
    if "/" in part or "\\" in part:
        return "holds a path separator"
    if part in (".", ".."):
        return "is '.' or '..'"
    if len(part.encode("utf-8", "surrogateescape")) > 255:
        return "is longer than 255 bytes"
    return None


def _fits(value: Any, kind: type) -> bool:
    if isinstance(value, bool):
        return kind is bool
    if kind is float:
        return isinstance(value, int | float)
    return isinstance(value, kind)


def value_problems(where: str, key: str, value: Any, hint: Any, sweepable: bool = True) -> list[str]:
    """The problems of a spec's ``key = value`` for a field annotated ``hint``: its type (an ``int`` field takes
    no ``bool`` or ``str``; a ``float`` field takes an ``int``), a finite float, and, for a swept field (a list),
    a non-empty list of distinct values each of which can name a run directory (``key=value``).

    Parameters
    ----------
    where
        What the problems start with (``"grid 'main'"``).
    key
        The field, as the problems name it (``td3.learning_starts``).
    value
        The spec's value: one, or a list of them when ``sweepable``.
    hint
        The field's annotation.
    sweepable
        Whether a list sweeps the field (the ``[eval]`` sizes are not swept).

    Returns
    -------
    list of str
        One line per problem, each naming ``where``, the field and the value; empty for a good value.
    """
    swept = sweepable and isinstance(value, list | tuple)
    if swept and not value:
        return [f"{where}: {key} is an empty list"]
    kind = scalar_type(hint, key)
    problems = []
    for v in value if swept else [value]:
        if not _fits(v, kind):
            problems.append(f"{where}: {key} = {v!r}: must be {kind.__name__}, got {type(v).__name__}")
        elif isinstance(v, float) and not math.isfinite(v):
            problems.append(f"{where}: {key} = {v!r}: must be finite")
        elif swept and (why := path_part_problem(f"{key.rpartition('.')[2]}={v}")) is not None:
            problems.append(f"{where}: {key} = {v!r} cannot name a run directory: '{key.rpartition('.')[2]}={v}' {why}")
    if swept and not problems:
        repeated = [v for i, v in enumerate(value) if v in list(value)[:i]]
        if repeated:
            problems.append(f"{where}: {key} lists {repeated[0]!r} more than once")
    return problems


def eval_defaults() -> dict[str, Any]:
    """The evaluation sizes a spec's ``[eval]`` table may set, with their defaults: the settings of
    :class:`~tcmdp.deep.evaluation.api.ProtocolSettings` under their flat names, ``tcmdp evaluate``'s options (the
    sweep decides the other options per task)."""
    return ProtocolSettings().flat()


@dataclass(frozen=True)
class Grid:
    """envs x methods x seeds x every list-valued field of ``train`` (TrainConfig) and ``td3`` (TD3Config).

    Construction checks every field (its name, type and range, and that every run of the grid is a valid
    :class:`~tcmdp.deep.train.TrainConfig` that learns) and raises :class:`SpecError` listing every problem.
    """

    name: str
    envs: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    train: dict[str, Any] = field(default_factory=dict)
    td3: dict[str, Any] = field(default_factory=dict)
    report: str | None = None
    """The name of an earlier grid whose report this grid's runs join (methods trained at other budgets, say);
    ``None``: a report of its own."""

    def __post_init__(self) -> None:
        problems = self._problems()
        if problems:
            raise SpecError(problems)

    def _problems(self) -> list[str]:
        where = f"grid {self.name!r}"
        problems = []
        if not isinstance(self.name, str):
            problems.append(f"{where}: its name must be a string, got {type(self.name).__name__}")
        elif (why := path_part_problem(self.name) or path_part_problem(f"report-{self.name}")) is not None:
            problems.append(f"{where}: its name cannot name a report folder (report-NAME): it {why}")
        if not self.envs or not self.methods:
            problems.append(f"{where}: envs and methods must not be empty")
        unknown = [v for v in self.envs if v not in ENV_NAMES]
        if unknown:
            problems.append(f"{where}: envs {unknown} not known; choose from {list(ENV_NAMES)}")
        methods = []
        for m in self.methods:
            try:  # the registry's spelling of each method, whatever the letter case
                if not isinstance(m, str):
                    raise ValueError(f"a method is a name, got {m!r}")
                methods.append(resolve_method(m).name)
            except ValueError as exc:
                problems.append(f"{where}: methods: {exc}")
        if len(methods) == len(self.methods):
            object.__setattr__(self, "methods", tuple(methods))
        if not self.seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in self.seeds):
            problems.append(f"{where}: seeds must be non-negative integers, got {list(self.seeds)!r}")
        for section, values, known in (("train", self.train, TRAIN_FIELDS), ("td3", self.td3, TD3_FIELDS)):
            elsewhere = sorted(set(values) & set(SET_ELSEWHERE)) if section == "train" else []
            for key in elsewhere:
                problems.append(f"{where}: {key} is not set here but by {SET_ELSEWHERE[key]}")
            unknown = sorted(set(values) - set(known) - set(elsewhere))
            if unknown:
                problems.append(f"{where}: {unknown} are not {section} fields; known: {list(known)}")
            for key in [k for k in values if k in known]:
                name = key if section == "train" else f"td3.{key}"
                typed = value_problems(where, name, values[key], _HINTS[section][key])
                problems += typed or _range_problems(where, section, key, values[key])
        if problems:
            return problems
        # Every combination of the swept values, as the trainer will build it (the seed aside: checked above).
        for config, _ in self.configs(seeds=self.seeds[:1]):
            try:
                cfg = TrainConfig(**config)
                cfg.check_learns()
                cfg.td3.require_memory()
            except ValueError as exc:
                line = f"{where}: {exc}"
                if line not in problems:
                    problems.append(line)
        return problems

    def swept(self) -> list[tuple[str, str, list]]:
        """``(section, field, values)`` of each field given as a list, in order."""
        return [
            (section, key, list(value))
            for section in ("train", "td3")
            for key, value in getattr(self, section).items()
            if isinstance(value, list | tuple)
        ]

    def configs(self, seeds: tuple[int, ...] | None = None) -> Iterator[tuple[dict[str, Any], tuple]]:
        """Each run's ``TrainConfig`` keyword arguments and its swept fields' ``(field, value)``, in the order
        envs x methods x swept values x ``seeds`` (default: the grid's)."""
        swept = self.swept()
        fixed_train = {k: v for k, v in self.train.items() if not isinstance(v, list | tuple)}
        fixed_td3 = {k: v for k, v in self.td3.items() if not isinstance(v, list | tuple)}
        for env, method, combo, seed in itertools.product(
            self.envs,
            self.methods,
            itertools.product(*(v for _, _, v in swept)),
            self.seeds if seeds is None else seeds,
        ):
            train, td3 = dict(fixed_train), dict(fixed_td3)
            for (section, key, _), value in zip(swept, combo):
                (train if section == "train" else td3)[key] = value
            yield (
                {"env": env, "method": method, "seed": seed, **train, "td3": td3},
                tuple((key, value) for (_, key, _), value in zip(swept, combo)),
            )


def _range_problems(where: str, section: str, key: str, value: Any) -> list[str]:
    """What :class:`TrainConfig` (or :class:`TD3Config`) says of each value of a field set alone over the
    defaults: the problems of one field, whatever the others hold (their combinations are checked after)."""
    problems = []
    for v in value if isinstance(value, list | tuple) else [value]:
        try:
            TrainConfig(**{key: v}) if section == "train" else TD3Config(**{key: v})
        except ValueError as exc:  # named by its field, if the config's message names what it checked instead
            problems.append(f"{where}: {exc}" if str(exc).startswith(key) else f"{where}: {key}: {exc}")
    return problems


@dataclass(frozen=True)
class SweepRun:
    """A run a sweep plans to train: where it lives, and its config as ``TrainConfig`` keyword arguments (the
    config is built in the task, so a bad one fails that task alone)."""

    key: str  # "ENV/METHOD[/FIELD=VALUE...]/seed-S", its path under DIR/runs
    config: dict[str, Any]
    grid: str
    labels: tuple[tuple[str, Any], ...]  # the swept fields' values (they split the grid's report)

    def __post_init__(self) -> None:
        for part in self.key.split("/"):
            if (why := path_part_problem(part)) is not None:
                raise ValueError(f"run key {self.key!r}: its part {part!r} {why}: every run stays inside --out/runs")

    @property
    def steps(self) -> int:
        return int(self.config.get("steps", TrainConfig.steps))


def eval_problems(evaluation: Any, protocols: Any) -> list[str]:
    """The problems of a spec's ``[eval]`` table and its ``protocols``: unknown names, types, and the ranges
    :class:`~tcmdp.deep.evaluation.api.ProtocolSettings` checks. One line each, empty when all is well."""
    if not isinstance(evaluation, dict):
        return [f"eval must be a table ([eval]), got {evaluation!r}"]
    problems = []
    known = eval_defaults()
    unknown = sorted(set(evaluation) - set(known))
    if unknown:
        problems.append(f"eval: {unknown} are not options of 'tcmdp evaluate'; known: {sorted(known)}")
    flats = flat_fields(ProtocolSettings)
    for key in [k for k in evaluation if k in known]:
        problems += value_problems("eval", key, evaluation[key], flats[key].hint, sweepable=False)
    bad = [p for p in protocols if p not in PROTOCOLS] if isinstance(protocols, list | tuple) else [protocols]
    if bad:
        problems.append(f"eval.protocols must be a list of {list(PROTOCOLS)} (or []), got {bad}")
    for key in [k for k in evaluation if k in known] if not problems else []:
        try:  # each size alone over the defaults, so that every bad one is named
            ProtocolSettings.from_flat({key: evaluation[key]})
        except ValueError as exc:
            problems.append(f"eval: {exc}")
    if not problems:
        try:  # then together (a radius in its units)
            ProtocolSettings.from_flat(evaluation)
        except ValueError as exc:
            problems.append(f"eval: {exc}")
    return problems


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: its grids, and the evaluation options every run is evaluated with (checked on construction:
    :class:`SpecError` lists every problem)."""

    name: str
    grids: tuple[Grid, ...]
    eval: dict[str, Any] = field(default_factory=dict)
    protocols: tuple[str, ...] = PROTOCOLS
    # The whole spec's grids when this one is cut from it (restricted): they name the runs, so that a run two
    # grids share keeps the directory the whole spec gives it when the grid that names it is cut.
    naming: tuple[Grid, ...] = ()

    def __post_init__(self) -> None:
        problems = eval_problems(self.eval, self.protocols)
        if len({g.name for g in self.grids}) != len(self.grids):
            problems.append(f"grid names must differ, got {[g.name for g in self.grids]}")
        for i, grid in enumerate(self.grids):
            own = [g.name for g in self.grids[:i] if g.report is None]
            if grid.report is not None and grid.report not in own:
                problems.append(
                    f"grid {grid.name!r}: report {grid.report!r} must name an earlier grid with its own report, "
                    f"one of {own}"
                )
        if not problems:
            sizes = ProtocolSettings.from_flat(self.eval)
            for env in dict.fromkeys(e for g in self.grids for e in g.envs):
                try:  # the adversary's radius against each env's Psi
                    check_sizes_for(sizes, env)
                except ValueError as exc:
                    problems.append(f"eval: {exc}")
        if problems:
            raise SpecError(problems)

    def evaluation(self) -> dict[str, Any]:
        """Every evaluation setting: the spec's values over the defaults of
        :class:`~tcmdp.deep.evaluation.api.ProtocolSettings`."""
        return {**eval_defaults(), **self.eval}

    def runs(self) -> list[SweepRun]:
        """Every run of every grid, in grid order: a config that two grids share is listed under each, with the
        directory the first grid of the whole spec that has it gives it (:attr:`naming`)."""

        def identity(config: dict[str, Any]) -> str:
            return repr(sorted((k, repr(v)) for k, v in {**config, "td3": sorted(config["td3"].items())}.items()))

        def directory(config: dict[str, Any], labels: tuple) -> str:
            return "/".join(
                [config["env"], config["method"], *(f"{k}={v}" for k, v in labels), f"seed-{config['seed']}"]
            )

        keys: dict[str, str] = {}  # a config's directory: named by the first grid of the whole spec that has it
        for grid in self.naming or self.grids:
            for config, labels in grid.configs():
                keys.setdefault(identity(config), directory(config, labels))
        seen: dict[str, SweepRun] = {}
        out: list[SweepRun] = []
        for grid in self.grids:
            for config, labels in grid.configs():
                ident = identity(config)
                if ident in seen:
                    run = seen[ident]
                    out.append(dataclasses.replace(run, grid=grid.name, labels=labels))
                    continue
                # A grid changed after the cut names its own new configs.
                run = SweepRun(keys.get(ident) or directory(config, labels), config, grid.name, labels)
                seen[ident] = run
                out.append(run)
        return out

    def restricted(self, seeds: str | None = None, grids: str | None = None) -> SweepSpec:
        """This spec cut to some of its grids and seeds: one wave of a study, which a later sweep of the whole
        spec on the same ``--out`` extends (every run's config, and so its directory, is the one the whole spec
        gives it).

        Parameters
        ----------
        seeds
            Seeds to keep in every grid, as ``"0-2"``, ``"3"`` or ``"0,4-6"``; ``None`` keeps all. A grid left
            with none of its seeds is dropped.
        grids
            Comma-separated grid names to keep; ``None`` keeps all.

        Returns
        -------
        SweepSpec
            The cut spec, under the same name and evaluation.
        """
        kept = list(self.grids)
        if grids is not None:
            names = [n.strip() for n in grids.split(",") if n.strip()]
            unknown = [n for n in names if n not in {g.name for g in self.grids}]
            if unknown or not names:
                raise ValueError(f"--grids {grids!r}: {unknown or 'no name'} not among {[g.name for g in self.grids]}")
            kept = [g for g in kept if g.name in names]
        if seeds is not None:
            wanted = parse_seeds(seeds)
            kept = [
                dataclasses.replace(g, seeds=tuple(s for s in g.seeds if s in wanted))
                for g in kept
                if any(s in wanted for s in g.seeds)
            ]
        if not kept:
            given = " ".join(f"--{k} {v!r}" for k, v in (("seeds", seeds), ("grids", grids)) if v is not None)
            raise ValueError(f"{given} leave no run of spec {self.name!r}")
        names = {g.name for g in kept}  # a grid whose report's grid is cut reports alone
        kept = [g if g.report in names or g.report is None else dataclasses.replace(g, report=None) for g in kept]
        return dataclasses.replace(self, grids=tuple(kept), naming=self.naming or self.grids)

    def unique_runs(self) -> list[SweepRun]:
        """:meth:`runs` with each run directory once."""
        first: dict[str, SweepRun] = {}
        for run in self.runs():
            first.setdefault(run.key, run)
        return list(first.values())


def parse_seeds(text: str) -> set[int]:
    """The seeds of ``text``: comma-separated integers and inclusive ranges (``"0-2,5"`` is {0, 1, 2, 5})."""
    seeds: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi if sep else lo)
        except ValueError:
            raise ValueError(f"--seeds {text!r}: {part.strip()!r} is not a seed or a range like 0-2") from None
        if first > last:
            raise ValueError(f"--seeds {text!r}: the range {part.strip()!r} is empty")
        seeds.update(range(first, last + 1))
    return seeds


def _table(where: str, value: Any, problems: list[str]) -> dict[str, Any]:
    """``value`` if it is a TOML table, else ``{}`` with a problem naming ``where``."""
    if isinstance(value, dict):
        return value
    problems.append(f"{where} must be a table ([{where}]), got {value!r}")
    return {}


def _grid(name: Any, table: dict[str, Any], base: dict[str, Any], problems: list[str]) -> Grid | None:
    """The grid of one ``[[grid]]`` table over the top-level keys ``base``; ``None`` with its problems appended
    to ``problems`` if it has any."""
    where = f"grid {name!r}"
    for key in ("eval", "grid"):
        if key in table:
            problems.append(f"{where}: [{key}] belongs at the top of the spec, not in a [[grid]] table")
    if "report" in base:
        problems.append(f"{where}: report (the grid whose report it joins) belongs in a [[grid]] table")
    merged = {**base, **table}
    td3 = {**_table("td3", base.get("td3", {}), []), **_table(f"grid.td3 of {where}", table.get("td3", {}), problems)}
    missing = [k for k in ("envs", "methods", "seeds") if k not in merged]
    if missing:
        problems.append(f"{where}: {missing} missing")
        return None
    not_train = ("name", "envs", "methods", "seeds", "td3", "grid", "eval", "report")
    train = {k: v for k, v in merged.items() if k not in not_train}
    try:
        return Grid(
            name,
            tuple(_as_list(merged["envs"])),
            tuple(_as_list(merged["methods"])),
            tuple(_as_list(merged["seeds"])),
            train,
            td3,
            table.get("report"),
        )
    except SpecError as exc:
        problems.extend(exc.problems)
        return None


def _as_list(value: Any) -> list:
    return list(value) if isinstance(value, list | tuple) else [value]


def spec_from_toml(path: str | Path) -> SweepSpec:
    """The :class:`SweepSpec` of a TOML file (format in this module's docstring).

    Raises
    ------
    SpecError
        Every problem of the spec, one line each: its structure, then each grid's fields, then ``[eval]``.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"spec {str(path)!r} is not valid TOML: {exc}") from exc
    problems: list[str] = []
    evaluation = dict(_table("eval", data.pop("eval", {}), problems))
    protocols = tuple(_as_list(evaluation.pop("protocols", list(PROTOCOLS))))
    _table("td3", data.get("td3", {}), problems)
    tables = data.pop("grid", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        problems.append(f"grid must be an array of tables ([[grid]]), got {tables!r}")
        tables = []
    name = data.pop("name", path.stem)
    if not isinstance(name, str):
        problems.append(f"name must be a string, got {name!r}")
    grids = (
        [_grid("main", {}, data, problems)]
        if not tables or any(k in data for k in ("envs", "methods", "seeds"))
        else []
    )
    grids += [_grid(t.get("name", f"grid-{i}"), t, data, problems) for i, t in enumerate(tables, 1)]
    problems += eval_problems(evaluation, protocols)
    if problems:
        raise SpecError(list(dict.fromkeys(problems)))
    return SweepSpec(str(name), tuple(g for g in grids if g is not None), evaluation, protocols)
