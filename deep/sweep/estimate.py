"""What a sweep will cost before it starts: worker-hours and wall time, per method and in total
(``tcmdp sweep SPEC --estimate``), from per-method rates measured by ``benchmarks/bench_sweep.py --rates``.

The rates record (``sweep_rates.json``, a benchmark record: commit, machine, threads, arguments) holds, for each
env it measured, every method's training rates and the evaluation protocols' costs, each task on one CPU with
torch on 1 thread as a sweep runs it. The model, for a run of ``steps`` with ``learning_starts``:

.. math::

    t_\\text{train} = \\frac{\\text{learning\\_starts}}{r_\\text{warm-up}}
        + \\frac{\\text{steps} - \\text{learning\\_starts}}{r_\\text{learn}(\\text{method})}, \\qquad
    t_\\text{static} = G^d\\, E\\, t_\\text{episode}, \\qquad
    t_\\text{fixed} = \\frac{5\\, E_\\text{fixed}\\, H}{r_\\text{rollout}}, \\qquad
    t_\\text{tc} = \\frac{\\text{adversary\\_steps}}{r_\\text{adversary}}
        + \\frac{E_\\text{tc}\\, H\\, C\\, H_\\text{plan}}{r_\\text{rollout}}

plus ``task_overhead_s`` per task, with :math:`G^d` the static grid's points (``grid_size`` to the power of the
env's psi dimensions), :math:`E` its episodes per point, :math:`E_\\text{fixed}` the episodes per fixed adversary
and :math:`H` their horizon. The TC worst case's first term is the learned nature's training, the second the
planning nature's lookaheads (:math:`E_\\text{tc}` evaluation episodes of :math:`H` steps, each step a lookahead of
:math:`H_\\text{plan}` steps for each of its :math:`C = 1 + 2^d + 2d + \\text{samples}` candidates, costed at the
rollout rate although they share batched policy calls); the ``horizon`` and ``search`` natures add, per episode,
their simulator steps, batched policy calls and rows (:func:`simulated`) at the seconds each costs
(:func:`load_lookahead_rates`, measured by ``benchmarks/bench_natures.py``). Each term counts only when its nature
runs. The TC
adversary's steps are its cap (it stops earlier once its score is flat), and episodes that end early cost less,
so the evaluation terms are upper bounds. An env the record did not measure
takes the rates of the record's first env, and the estimate says so. On ``N`` workers the wall time is the
worker-time over ``N`` (tasks packed perfectly), but never less than the longest run's training and its longest
evaluation task one after the other.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from tcmdp.deep.evaluation.horizon import REPLANS
from tcmdp.deep.evaluation.lookahead import fixed_candidates
from tcmdp.deep.evaluation.search import SearchConfig
from tcmdp.deep.evaluation.tc_worst import nature_names, tc_episodes
from tcmdp.deep.sweep.spec import SweepSpec
from tcmdp.env_registry import param_space

RATES_FILE = "sweep_rates.json"
LOOKAHEAD_FILE = "lookahead_rates.json"
FIXED_SCHEDULES = 5  # the fixed adversaries of the paper's protocol


def shipped_rates() -> Path:
    """The rates record shipped with tcmdp (measured on its reference machine)."""
    return Path(str(resources.files("tcmdp.deep.sweep") / RATES_FILE))


def load_rates(path: str | Path | None = None) -> dict[str, Any]:
    """The rates record at ``path`` (default :func:`shipped_rates`), checked for the fields the estimate reads.

    Raises
    ------
    ValueError
        Naming the file and the missing field, or a rate that is not positive.
    """
    path = Path(path) if path is not None else shipped_rates()
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"rates record {str(path)!r} cannot be read: {exc}") from exc
    extra = record.get("extra") if isinstance(record, dict) else None
    rates = extra.get("rates") if isinstance(extra, dict) else None
    if not isinstance(rates, dict) or not rates:
        raise ValueError(
            f"rates record {str(path)!r} has no extra.rates (an object of rates by env); write one with "
            "bench_sweep.py --rates"
        )
    for env, entry in rates.items():
        learning = entry.get("learning_sps") if isinstance(entry, dict) else None
        if not isinstance(learning, dict) or not learning:
            raise ValueError(f"rates record {str(path)!r}: {env} needs learning_sps, an object of rates by method")
        numbers = [entry.get(k) for k in ("warmup_sps", "rollout_sps", "adversary_sps", "static_episode_s")]
        numbers += list(learning.values())
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in numbers):
            raise ValueError(f"rates record {str(path)!r}: the rates of {env} must all be positive numbers")
    record["_path"] = str(path)
    return record


def load_lookahead_rates(path: str | Path | None = None) -> dict[str, Any]:
    """The simulating natures' rates record (default: shipped with tcmdp, ``benchmarks/bench_natures.py --rates``):
    per env, seconds per simulator step of a future and per batched policy call and row.

    Raises
    ------
    ValueError
        Naming the file and the env whose rates are missing or not positive.
    """
    path = Path(path) if path is not None else Path(str(resources.files("tcmdp.deep.sweep") / LOOKAHEAD_FILE))
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"lookahead rates record {str(path)!r} cannot be read: {exc}") from exc
    rates = record.get("extra", {}).get("rates") if isinstance(record, dict) else None
    if not isinstance(rates, dict) or not rates:
        raise ValueError(f"lookahead rates record {str(path)!r} has no extra.rates; write one with bench_natures.py")
    for env, entry in rates.items():
        values = [entry.get(k) if isinstance(entry, dict) else None for k in LOOKAHEAD_KEYS]
        if not all(isinstance(v, int | float) and v > 0 for v in values):
            raise ValueError(f"lookahead rates record {str(path)!r}: {env} needs positive {list(LOOKAHEAD_KEYS)}")
    return rates


LOOKAHEAD_KEYS = ("sim_step_s", "policy_call_s", "policy_row_s")


def simulated(nature: str, ev: dict[str, Any], d: int) -> tuple[float, float, float]:
    """Simulator steps, batched policy calls and policy rows of one evaluation episode of ``H = ev["horizon"]``
    steps for the ``horizon`` or ``search`` nature (upper bounds: futures that terminate cost less).

    ``horizon`` re-plans at ``t = 0, m, 2m, ...`` with ``C`` candidates (one more, the move being played, after the
    first), each re-plan ``C (H - t)`` steps; ``search`` runs ``rollouts // population`` generations of
    ``population`` whole episodes.
    """
    H, base = int(ev["horizon"]), len(fixed_candidates(d))
    if nature == "horizon":
        every = ev["horizon_replan_every"] or max(1, H // REPLANS)
        steps = calls = rows = 0.0
        for j, t in enumerate(range(0, H, every)):
            c = base + ev["horizon_samples"] + (1 if j else 0)
            steps, calls, rows = steps + c * (H - t), calls + (H - t - 1), rows + c * (H - t - 1)
        return steps, calls, rows
    population = SearchConfig.population
    generations = ev["search_rollouts"] // population
    return generations * population * H, generations * (H - 1), generations * population * (H - 1)


@dataclass
class MethodCost:
    """Worker-seconds of one method's runs: their trainings and their evaluations (overheads included)."""

    runs: int = 0
    train_s: float = 0.0
    eval_s: float = 0.0

    @property
    def total_s(self) -> float:
        return self.train_s + self.eval_s


@dataclass
class Estimate:
    """A sweep's cost on ``workers`` workers: per method, in total, the wall time and where the rates came from."""

    spec: str
    workers: int
    methods: dict[str, MethodCost]
    longest_run_s: float  # the longest run's training and its longest evaluation task, one after the other
    stand_ins: dict[str, str] = field(default_factory=dict)  # env not measured -> env whose rates it took
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def total_s(self) -> float:
        return sum(m.total_s for m in self.methods.values())

    @property
    def wall_s(self) -> float:
        return max(self.total_s / self.workers, self.longest_run_s)


def estimate(
    spec: SweepSpec, record: dict[str, Any], workers: int, lookahead: dict[str, Any] | None = None
) -> Estimate:
    """The cost of every task of ``spec`` from the rates of ``record`` (:func:`load_rates`), on ``workers``.

    Parameters
    ----------
    spec
        The sweep.
    record
        A rates record.
    workers
        Tasks side by side.
    lookahead
        The simulating natures' rates (:func:`load_lookahead_rates`; default the shipped ones).

    Returns
    -------
    Estimate
        Worker-seconds per method (training, evaluation), the wall time, and the envs whose rates stood in.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    rates, overhead = record["extra"]["rates"], float(record["extra"].get("task_overhead_s", 0.0))
    first = next(iter(rates))
    ev = spec.evaluation()
    lookahead = load_lookahead_rates() if lookahead is None else lookahead
    methods: dict[str, MethodCost] = {}
    stand_ins: dict[str, str] = {}
    longest = 0.0
    for run in spec.unique_runs():
        env, method = run.config["env"], run.config["method"]
        measured = env if env in rates else first
        if measured != env:
            stand_ins[env] = measured
        r = rates[measured]
        if method not in r["learning_sps"]:
            raise ValueError(f"rates record {record['_path']!r} has no learning rate of {method} on {measured}")
        starts = min(run.config.get("td3", {}).get("learning_starts", 25_000), run.steps)
        train = starts / r["warmup_sps"] + (run.steps - starts) / r["learning_sps"][method] + overhead
        evals = []
        if "static" in spec.protocols:
            points = ev["grid_size"] ** param_space(env).d
            shards = -(-points // min(ev["n_envs"], points))
            per_shard = points * ev["episodes"] * r["static_episode_s"] / shards
            evals += [per_shard + overhead] * shards + ([overhead] if shards > 1 else [])  # and their merge
        if "fixed" in spec.protocols:
            evals.append(FIXED_SCHEDULES * ev["fixed_episodes"] * ev["horizon"] / r["rollout_sps"] + overhead)
        if "tc-worst" in spec.protocols:
            natures = nature_names(ev["natures"])
            tc = ev["adversary_steps"] / r["adversary_sps"] if "learned" in natures else 0.0
            episodes = tc_episodes(ev["adversary_episodes"], ev["adversary_start_grid"], param_space(env).d)
            tc += len(natures) * episodes * ev["horizon"] / r["rollout_sps"]  # every nature plays the episodes
            if "planning" in natures:
                candidates = len(fixed_candidates(param_space(env).d)) + ev["planning_samples"]
                tc += episodes * ev["horizon"] * candidates * ev["planning_horizon"] / r["rollout_sps"]
            la = lookahead.get(env) or lookahead[next(iter(lookahead))]
            for name in ("horizon", "search"):
                if name in natures:
                    steps, calls, rows = simulated(name, ev, param_space(env).d)
                    per = steps * la["sim_step_s"] + calls * la["policy_call_s"] + rows * la["policy_row_s"]
                    tc += episodes * per
            evals.append(tc + overhead)
        cost = methods.setdefault(method, MethodCost())
        cost.runs += 1
        cost.train_s += train
        cost.eval_s += sum(evals)
        longest = max(longest, train + max(evals, default=0.0))
    keys = ("commit", "date", "machine", "threads", "args")
    source = {"path": record["_path"], **{k: record.get(k) for k in keys}, "smoke": record["extra"].get("smoke")}
    return Estimate(spec.name, workers, methods, longest, stand_ins, source)


def _hours(seconds: float) -> str:
    hours = seconds / 3600
    return f"{hours:,.1f} h" if hours < 48 else f"{hours:,.0f} h ({hours / 24:,.1f} days)"


def format_estimate(est: Estimate) -> str:
    """The estimate as ``tcmdp sweep --estimate`` prints it: where the rates come from, a table per method, the
    total and the wall time."""
    src, machine = est.source, est.source.get("machine") or {}
    threads = ", ".join(f"{k} {v}" for k, v in (src.get("threads") or {}).items())
    load = machine.get("load_average")
    lines = [
        f"Estimate of sweep {est.spec!r} on {est.workers} workers, from the rates in {src['path']}:",
        f"  measured on {machine.get('cpu', 'an unknown CPU')} ({machine.get('cores')} cores"
        + (f", load {load[0]:.1f}" if load else "")
        + f"), threads: {threads}; commit {str(src.get('commit'))[:7]}, {str(src.get('date'))[:10]}",
    ]
    if src.get("smoke"):
        lines.append(
            "  these rates were measured at a smoke size (runs of a few hundred steps, mostly start-up): a rough "
            "guide; 'python benchmarks/bench_sweep.py --rates' measures them at full size"
        )
    for env, other in sorted(est.stand_ins.items()):
        lines.append(f"  {env} was not measured: the rates of {other} stand in")
    lines += [
        "",
        f"{'method':<18} {'runs':>5} {'training':>14} {'evaluation':>14} {'worker-hours':>14} {'wall':>22}",
    ]
    for name, cost in est.methods.items():
        lines.append(
            f"{name:<18} {cost.runs:>5} {cost.train_s / 3600:>12,.1f} h {cost.eval_s / 3600:>12,.1f} h "
            f"{cost.total_s / 3600:>12,.1f} h {_hours(cost.total_s / est.workers):>22}"
        )
    runs = sum(c.runs for c in est.methods.values())
    train, evals = (sum(getattr(c, k) for c in est.methods.values()) for k in ("train_s", "eval_s"))
    lines.append(
        f"{'total':<18} {runs:>5} {train / 3600:>12,.1f} h {evals / 3600:>12,.1f} h {est.total_s / 3600:>12,.1f} h "
        f"{_hours(est.total_s / est.workers):>22}"
    )
    lines += [
        "",
        f"wall time on {est.workers} workers: {_hours(est.wall_s)} (worker-hours / workers, tasks packed perfectly; "
        f"never less than the longest run, {_hours(est.longest_run_s)}); a method's wall is its worker-hours / "
        "workers, as if it ran alone",
    ]
    return "\n".join(lines)
