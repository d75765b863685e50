"""Which evaluations a report may use: run directories read, checked and made comparable.

A run directory (see ``tcmdp train``) holds ``config.json`` (``env``, ``method``, ``seed``, ``radius``) and, once
evaluated (``tcmdp evaluate``), ``eval/static.json``, ``eval/fixed.json`` and ``eval/tc_worst.json``, each with the
``settings`` it was computed under, including ``agent``: the evaluated agent file and the start of its SHA-256.

:func:`collect_runs` applies the report's rules, each excluded result named in a warning:

- a directory given several times (or a copy of one: the same evaluated agents) counts once;
- an evaluation whose agent file has changed since, or whose run has a later agent file (it was trained further),
  or that records no agent, is stale;
- within one env and protocol, every run's results must come from the same evaluation settings (grid size,
  episodes, radius, adversary steps, ...; the evaluation seed may differ): the settings most runs share are kept,
  on a tie those of the run given first, and the others are excluded;
- runs of one method trained under different settings in one env are different rows, never seeds: the row names
  every setting that differs (``TC-RARL L=0.01``, ``TD3 learning_starts=150``). The seed, the device and the
  bookkeeping (``checkpoint_every``, ``log_every``, ``metrics``) do not split rows, nor does the radius of a
  method that ignores it (one without ``TC-`` in its name);
- no run left with an evaluation is an error.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tcmdp.deep.train.config import TrainConfig
from tcmdp.io import file_sha256, read_json
from tcmdp.schedules import FIXED_ADVERSARIES

# metric -> (file under eval/, keys into its JSON, caption)
METRICS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "tc_worst": ("tc_worst.json", ("mean",), "time-constrained worst-case performance"),
    "static_worst": ("static.json", ("worst",), "static worst-case performance"),
    "static_average": ("static.json", ("average",), "static average-case performance"),
    **{
        f"fixed_{name}": ("fixed.json", ("schedules", name, "mean"), f"performance against a fixed {name} adversary")
        for name in FIXED_ADVERSARIES
    },
}
NATURE_METRIC = "tc_worst.{}"  # one nature's mean return in the TC worst case (eval/tc_worst.json's natures)
EVAL_FILES = tuple(dict.fromkeys(filename for filename, _, _ in METRICS.values()))
# Settings that do not make two evaluations incomparable: the agent is checked on its own, seeds are seeds, and
# a fixed-adversary file evaluated on fewer schedules still has comparable numbers for those it has.
_FREE_SETTINGS = ("agent", "seed", "schedules")
# Config fields that do not make two trainings different: the env is the table's column, the seed is what a row
# averages over, and the others change where a run is written, or name it (its run_id), not what it learns.
_FREE_CONFIG = ("env", "method", "seed", "device", "checkpoint_every", "log_every", "metrics", "run_id")
_RADIUS = ("radius", "radius_units")  # what only the TC methods' nature reads


@dataclass
class EvaluatedRun:
    """A trained run directory as the report reads it: what was trained, and the metrics of its evaluations that
    the report may use."""

    path: Path
    env: str
    method: str
    seed: int
    radius: float | None = None
    metrics: dict[str, float] = field(default_factory=dict)
    # eval file name -> its JSON (only the files that passed the checks)
    evals: dict[str, dict] = field(default_factory=dict)
    # the row this run belongs to (the method, or "method L=radius ..." naming what differs from its other runs)
    label: str = ""
    # the training settings that can tell two runs of one method apart (config.json, td3 fields flattened)
    settings: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.label = self.label or self.method


def _comparable(settings: dict) -> str:
    return json.dumps({k: v for k, v in settings.items() if k not in _FREE_SETTINGS}, sort_keys=True)


_AGENT_FILE = re.compile(r"agent-(\d+)\.pt")


def _agent_file(root: Path, name: str) -> Path:
    # ``tcmdp evaluate`` names agents/agent-STEP.pt (evaluations made before agent files were read: checkpoint.pt).
    return root / name if (root / name).is_file() else root / "agents" / name


def _latest_agent(root: Path) -> str | None:
    steps = [(int(m[1]), p.name) for p in (root / "agents").glob("agent-*.pt") if (m := _AGENT_FILE.fullmatch(p.name))]
    return max(steps)[1] if steps else None


def agent_is_current(root: Path, agent: str) -> bool:
    """Whether ``agent`` (``"FILE:SHA256-PREFIX"`` as ``tcmdp evaluate`` records it) is still the run's agent: the
    file is unchanged and, for an ``agent-STEP.pt``, no later agent file exists (the run was not trained further).
    An archive's actor file stands for the agent file it was cut from
    (:func:`~tcmdp.deep.train.checkpoint.agent_digest`)."""
    name, sep, digest = str(agent).rpartition(":")
    if not sep or not name or not digest:
        return False
    if _AGENT_FILE.fullmatch(name) and _latest_agent(root) != name:
        return False
    file = _agent_file(root, name)
    if not file.is_file():
        return False
    if file_sha256(file).startswith(digest):
        return True
    from tcmdp.deep.train.checkpoint import agent_digest

    try:
        return agent_digest(file).startswith(digest)
    except (ValueError, OSError):  # not a checksummed torch file (a report test's stand-in): another agent
        return False


def load_run(path: str | Path, warnings: list[str] | None = None) -> EvaluatedRun:
    """Read a run directory's config and its evaluation results whose agent is still the run's.

    Stale evaluations are left out, each with a message appended to ``warnings``."""
    root = Path(path)
    config_path = root / "config.json"
    if not config_path.is_file():
        raise ValueError(f"run directory {str(root)!r} has no config.json (is it a 'tcmdp train' output?)")
    config = read_json(config_path, "restore it (the run's training config), or leave the run out of the report")
    TrainConfig.from_json(config_path, device="cpu")  # its shape and values, each problem named with the file
    radius = config.get("radius")
    run = EvaluatedRun(
        root,
        config["env"],
        config["method"],
        int(config["seed"]),
        None if radius is None else float(radius),
        settings=training_settings(config),
    )
    for filename in EVAL_FILES:
        file = root / "eval" / filename
        if not file.is_file():
            continue
        try:
            result = read_json(file, f"run 'tcmdp evaluate {root}' again")
        except ValueError as exc:
            if warnings is not None:
                warnings.append(f"{exc}; excluded")
            continue
        settings = result.get("settings", {}) if isinstance(result, dict) else None
        agent = settings.get("agent", "") if isinstance(settings, dict) else ""
        if not isinstance(settings, dict):
            reason = "is not a result (a JSON object with a settings object)"
        elif not agent:
            reason = "records no evaluated agent (made before results carried one)"
        elif not agent_is_current(root, agent):
            reason = f"was computed for {agent}, which is no longer the run's latest agent (trained further since?)"
        else:
            run.evals[filename] = result
            continue
        if warnings is not None:
            warnings.append(f"{root}/eval/{filename} {reason}: excluded; run 'tcmdp evaluate {root}' again")
    if run.evals:
        _check_identity(root, config_path)
    _read_metrics(run, warnings if warnings is not None else [])
    return run


def _check_identity(root: Path, config_path: Path) -> None:
    """``ValueError`` when the run's latest agent file records another method, family or env than its config
    (a config edited by hand): its results would be reported as a method the agent was never trained as."""
    latest = _latest_agent(root)
    if latest is None:
        return
    from tcmdp.deep.train.checkpoint import check_identity, read_identity

    try:
        identity = read_identity(root / "agents" / latest)
    except (ValueError, OSError):  # not a checksummed torch file (a report test's stand-in): nothing recorded
        return
    check_identity(identity, TrainConfig.from_json(config_path, device="cpu"), root / "agents" / latest, config_path)


def _number(value: object) -> float | None:
    """``value`` as a finite float, or None when it is not one (missing, a string, NaN, infinite)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def _read_metrics(run: EvaluatedRun, warnings: list[str]) -> None:
    """The run's metrics from its result files; a file that lacks one of its metrics, or holds a value that is
    not a finite number, leaves that metric out with a warning naming the file and the key (never a report
    over one seed fewer, or a "nan", without a word)."""
    run.metrics = {}
    again = f"run 'tcmdp evaluate {run.path}' again"
    fixed = (run.evals.get("fixed.json") or {}).get("schedules")
    for metric, (filename, keys, _) in METRICS.items():
        if filename not in run.evals:
            continue
        if filename == "fixed.json" and isinstance(fixed, dict) and keys[1] not in fixed:
            continue  # a fixed-adversary file evaluated on fewer schedules: that schedule is not in it
        value = run.evals[filename]
        for key in keys:
            value = value.get(key) if isinstance(value, dict) else None
        number = _number(value)
        if number is None:
            path = ".".join(keys)
            warnings.append(f"{run.path}/eval/{filename}: {path} is {value!r}, not a finite number: left out; {again}")
        else:
            run.metrics[metric] = number
    # Results written before the protocol played several natures have no "natures": their one number is tc_worst.
    for name, result in ((run.evals.get("tc_worst.json") or {}).get("natures") or {}).items():
        number = _number(result.get("mean") if isinstance(result, dict) else None)
        if number is None:
            warnings.append(f"{run.path}/eval/tc_worst.json: natures.{name}.mean is not a finite number: left out")
        else:
            run.metrics[NATURE_METRIC.format(name)] = number


def nature_metrics(runs: Sequence[EvaluatedRun]) -> dict[str, str]:
    """``{metric: caption}`` of every nature the runs' TC worst case played, in the order first met: the
    metric ``tc_worst.NAME`` is that nature's mean return (the TC worst case is the lowest of them)."""
    out: dict[str, str] = {}
    for run in runs:
        for name in (run.evals.get("tc_worst.json") or {}).get("natures") or {}:
            out.setdefault(NATURE_METRIC.format(name), f"TC worst-case performance against the {name} nature alone")
    return out


def worst_nature_note(runs: Sequence[EvaluatedRun]) -> str | None:
    """The TC worst-case tables' footnote saying which nature gave each run's worst case (None without natures)."""
    counts: dict[str, int] = {}
    for run in runs:
        worst = (run.evals.get("tc_worst.json") or {}).get("worst_nature")
        if worst is not None:
            counts[worst] = counts.get(worst, 0) + 1
    if not counts:
        return None
    each = ", ".join(f"{name} in {n}" for name, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
    return f"TC worst case: the lowest of its natures' means, by run: {each} (each nature's own table follows)"


def _dedupe(paths: Iterable[str | Path], warnings: list[str]) -> list[Path]:
    seen: dict[Path, int] = {}
    order: list[Path] = []
    for p in paths:
        key = Path(p).resolve()
        if key not in seen:
            order.append(Path(p))
        seen[key] = seen.get(key, 0) + 1
    for p in order:
        if (n := seen[p.resolve()]) > 1:
            warnings.append(f"{p} was given {n} times: counted once")
    return order


def _drop_copies(runs: list[EvaluatedRun], warnings: list[str]) -> list[EvaluatedRun]:
    kept: dict[tuple, EvaluatedRun] = {}
    for run in runs:
        agents = tuple(sorted((f, r["settings"]["agent"]) for f, r in run.evals.items()))
        key = (run.env, run.method, run.seed, agents)
        if agents and key in kept:
            warnings.append(f"{run.path} holds the same evaluated agents as {kept[key].path} (a copy): counted once")
            continue
        kept.setdefault(key, run)
    return list(kept.values())


def _agree_settings(runs: list[EvaluatedRun], warnings: list[str]) -> None:
    """Within each (env, eval file), keep the results of the settings most runs share; drop the rest."""
    for filename in EVAL_FILES:
        for env in dict.fromkeys(r.env for r in runs):
            groups: dict[str, list[EvaluatedRun]] = {}
            for run in runs:
                if run.env == env and filename in run.evals:
                    groups.setdefault(_comparable(run.evals[filename].get("settings", {})), []).append(run)
            if len(groups) < 2:
                continue
            kept = max(groups, key=lambda k: len(groups[k]))  # max keeps the first of equals: the run given first
            for settings, members in groups.items():
                if settings == kept:
                    continue
                for run in members:
                    del run.evals[filename]
                    _read_metrics(run, [])  # its problems were said when it was read
                names = ", ".join(str(r.path) for r in members)
                warnings.append(
                    f"{env} {filename}: {names} evaluated with settings {settings}, the others with {kept}: "
                    "excluded (results of different evaluation settings are never averaged as seeds)"
                )


def training_settings(config: dict) -> dict[str, object]:
    """The fields of a run's ``config.json`` that can make two runs of one method in one env learn differently:
    every field but the free ones (the seed, the device, the bookkeeping), ``td3``'s fields flattened beside the
    others, and the radius only for a method that reads it (``TC-`` in its name)."""
    flat = {k: v for k, v in config.items() if k not in _FREE_CONFIG and k != "td3"}
    flat |= dict(config.get("td3") or {})
    if "TC-" not in str(config.get("method")):
        flat = {k: v for k, v in flat.items() if k not in _RADIUS}
    return flat


def _shown(key: str, value: object) -> str:
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return f"L={text}" if key == "radius" else f"{key}={text}"


def _label_settings(runs: list[EvaluatedRun]) -> None:
    """Give every run of a method whose runs in one env differ in a setting a row naming each such setting."""
    differing: dict[str, list[str]] = {}
    for method in dict.fromkeys(r.method for r in runs):
        mine = [r for r in runs if r.method == method]
        for env in dict.fromkeys(r.env for r in mine):
            here = [r.settings for r in mine if r.env == env]
            for key in dict.fromkeys(k for s in here for k in s):
                if len({json.dumps(s.get(key), sort_keys=True) for s in here}) > 1:
                    differing.setdefault(method, [])
                    if key not in differing[method]:
                        differing[method].append(key)
    for run in runs:
        keys = differing.get(run.method, [])
        run.label = " ".join([run.method, *(_shown(k, run.settings.get(k)) for k in keys)])


def collect_runs(paths: Iterable[str | Path]) -> tuple[list[EvaluatedRun], list[str]]:
    """The runs a report may use and the warnings naming what was left out (see the module's rules).

    Raises ``ValueError`` when no run is left with an evaluation."""
    warnings: list[str] = []
    paths = _dedupe(paths, warnings)
    runs = _drop_copies([load_run(p, warnings) for p in paths], warnings)
    _agree_settings(runs, warnings)
    _label_settings(runs)
    evaluated = [r for r in runs if r.metrics]
    if not evaluated:
        raise ValueError(
            f"none of the {len(runs)} run directories has a usable evaluation (eval/*.json whose agent is the "
            "run's current one); run 'tcmdp evaluate RUN_DIR' first"
            + ("" if not warnings else ": " + "; ".join(warnings))
        )
    unevaluated = [str(r.path) for r in runs if not r.metrics]
    if unevaluated:
        warnings.append(f"no usable evaluation in {', '.join(unevaluated)}: left out")
    return evaluated, warnings


def adversary_capped(runs: Sequence[EvaluatedRun]) -> list[str]:
    """The runs whose TC worst-case adversary stopped at its step cap, not converged: their number is an upper
    bound on the worst case of unknown slack."""
    return [
        f"{r.label}/{r.env}/seed {r.seed}"
        for r in runs
        if (r.evals.get("tc_worst.json") or {}).get("stop_reason") == "cap"
    ]


def cap_note(capped: Sequence[str]) -> str:
    """The tables' footnote (and the report's warning) naming the runs of :func:`adversary_capped`."""
    return (
        f"TC worst case: the adversary hit its step cap before its held-out score converged in {len(capped)} "
        f"run(s) ({', '.join(capped)}); their number is an upper bound on the worst case"
    )
