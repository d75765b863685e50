"""Which nature finds the TC worst case at the radius it is reported at? Every archived Pendulum-v1 agent, each nature.

    python benchmarks/tc_natures.py paper_figures/results/pendulum --out runs/tc-natures --every 4 --workers 2

For every run of the archive's ``runs/`` that has a ``eval/tc_worst.json`` (the Pendulum-v1 study: 12 methods x
seeds 0-9, and the radius ablation's runs with ``--ablation``), the protocol's own episodes (psi_0 and seed of
each, from the result's settings: the static protocol's first episode at each of its 100 grid points, at the
study's radius L = 0.00128 normalised) are played again against

- ``zero`` (psi held at psi_0), whose returns must equal the archived ones bit for bit: the check that these are
  the protocol's episodes, on this machine's float paths;
- ``horizon`` (:class:`tcmdp.deep.evaluation.horizon.HorizonNature`, defaults) and ``search``
  (:class:`tcmdp.deep.evaluation.search.SearchNature`, defaults), the natures that simulate to the episode's end;

and the archived ``learned`` and ``planning`` returns of the same episodes are read beside them. ``--every k``
plays every k-th of the protocol's episodes (all at 1). ``--replan`` adds the horizon nature at other re-planning
intervals on the first ``--replan-runs`` runs, for the choice of the default.

Harm is ``zero - nature`` per episode, paired; each agent's harm of a nature is its mean with a 95% Student t
interval over the episodes. The headline comparison, per agent, is the TC worst case of the protocol as archived
(the lowest mean of learned, planning, zero) against the one with the new natures (the lowest of all five):
their paired difference over episodes with a Student t interval at the Bonferroni level ``1 - 0.05 / m``,
simultaneous over the ``m`` agents.

The runs go to Ray tasks (one CPU each, torch on one thread); each agent's result is written to
``OUT/agents/<method>-<seed>.json`` as soon as it is done and read back, not redone, on a rerun with the same
settings. The record is ``benchmarks/results/tc_natures.json`` and the page ``docs/tc_natures.md`` with its figure.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import records
from scipy import stats

from tcmdp.io import atomic_write_json, atomic_write_text, read_json
from tcmdp.plotting import save_figure

DOC = records.ROOT / "docs" / "tc_natures.md"
FIGURE = records.ROOT / "docs" / "figures" / "tc_natures"
ARCHIVED = ("learned", "planning", "zero")
PLAYED = ("zero", "horizon", "search")
HARMFUL = ("learned", "planning", "horizon", "search")  # the harmful ones, in the tables' order
CONFIDENCE = 0.95


def t_interval(values: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """``mean +- t_{n-1} s / sqrt(n)`` of ``values``."""
    values = np.asarray(values, dtype=float)
    mean = float(values.mean())
    if len(values) < 2:
        return mean, float("nan"), float("nan")
    half = float(stats.t.ppf((1 + confidence) / 2, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values)))
    return mean, mean - half, mean + half


def ray_map(fn, jobs: list[tuple[tuple, object]], workers: int):
    """``fn(*args)`` of each job ``(args, key)`` as a Ray task on one CPU, ``workers`` at a time; yields ``(key,
    result)`` as each finishes, with a progress bar (no Ray started when there is nothing to do, and none for one
    worker: the jobs then run in this process, one after another, with the same results)."""
    if not jobs:
        return
    from tqdm import tqdm

    if workers == 1:
        for args, key in tqdm(jobs, desc="agents", unit="agent"):
            yield key, fn(*args)
        return
    import ray

    # A fresh local instance, never a cluster another job started on this machine (it would refuse num_cpus).
    ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(fn)
        pending = {remote.remote(*args): key for args, key in jobs}
        with tqdm(total=len(pending), desc="agents", unit="agent") as bar:
            while pending:
                [done], _ = ray.wait(list(pending))
                yield pending.pop(done), ray.get(done)
                bar.update(1)
    finally:
        ray.shutdown()


def find_runs(archive: Path, ablation: bool) -> list[Path]:
    """The archive's runs with a TC worst-case result, the radius ablation's only with ``ablation``."""
    runs = sorted(p.parent.parent for p in (archive / "runs").glob("*/*/*/eval/tc_worst.json"))
    runs += (
        [] if not ablation else sorted(p.parent.parent for p in (archive / "runs").glob("*/*/*/*/eval/tc_worst.json"))
    )
    if not runs:
        raise SystemExit(f"tc_natures: no run with eval/tc_worst.json under {archive / 'runs'}")
    return runs


def run_name(run: Path) -> str:
    """``<method>-<seed>`` (``<method>-<radius>-<seed>`` for an ablation run)."""
    parts = run.parts[run.parts.index("runs") + 2 :]
    return "-".join(p.replace("seed-", "s").replace("radius=", "L") for p in parts)


def play_run(run: str, every: int, replans: tuple[int, ...]) -> dict:
    """Play the run's protocol episodes (every ``every``-th) against the natures of :data:`PLAYED` and the horizon
    nature at each re-planning interval of ``replans``; with the archived natures' returns of those episodes."""
    import torch

    from tcmdp import Ball
    from tcmdp.deep.envs import make_env
    from tcmdp.deep.evaluation.horizon import HorizonConfig, HorizonNature
    from tcmdp.deep.evaluation.natures import ZeroNature, nature_episodes
    from tcmdp.deep.evaluation.policy import rowwise_policy
    from tcmdp.deep.evaluation.search import SearchConfig, SearchNature
    from tcmdp.deep.evaluation.tc_worst import AdversaryConfig, tc_starts
    from tcmdp.deep.train.checkpoint import load_run_agent
    from tcmdp.env_registry import param_space

    torch.set_num_threads(1)
    archived = read_json(Path(run) / "eval" / "tc_worst.json")
    s = archived["settings"]
    agent, agent_id = load_run_agent(Path(run))
    policy = rowwise_policy(agent.core.actor)
    space = param_space("Pendulum-v1")
    cfg = AdversaryConfig(
        radius=s["radius"],
        units=s["units"],
        eval_episodes=s["eval_episodes"],
        start_grid=s["start_grid"],
        seed=s["seed"],
    )
    starts, first, n = tc_starts(cfg, space)
    chosen = np.arange(0, n, every)
    ball = Ball(s["radius"], units=s["units"])
    env = make_env("Pendulum-v1", nature="tc", variant=agent.method.variant, ball=ball)
    natures = {
        "zero": ZeroNature(space.d),
        "horizon": HorizonNature(policy, HorizonConfig(seed=s["seed"])),
        "search": SearchNature(policy, SearchConfig(seed=s["seed"])),
    }
    natures |= {f"horizon-m{m}": HorizonNature(policy, HorizonConfig(replan_every=m, seed=s["seed"])) for m in replans}
    out: dict = {"run": run, "agent": agent_id, "variant": agent.method.variant, "episodes": chosen.tolist()}
    for name, nature in natures.items():
        start = time.perf_counter()
        returns = [
            float(
                nature_episodes(env, policy, nature, first + int(e), 1, None if starts is None else starts[e : e + 1])[
                    0
                ]
            )
            for e in chosen
        ]
        out[name] = {"returns": returns, "seconds": time.perf_counter() - start, "cost": nature.cost()}
    for name in ARCHIVED:
        out[f"archived-{name}"] = [archived["natures"][name]["returns"][e] for e in chosen]
    out["zero_matches_archive"] = out["zero"]["returns"] == out["archived-zero"]
    return out


def agent_rows(results: list[dict], confidence: float) -> list[dict]:
    """Per agent: each nature's harm (mean, interval), the old and new worst case, and their simultaneous gap."""
    m = len(results)
    rows = []
    for r in results:
        zero = np.array(r["archived-zero"])
        returns = {
            "learned": np.array(r["archived-learned"]),
            "planning": np.array(r["archived-planning"]),
            "horizon": np.array(r["horizon"]["returns"]),
            "search": np.array(r["search"]["returns"]),
        }
        harm = {k: t_interval(zero - v, confidence) for k, v in returns.items()}
        old = min(("learned", "planning"), key=lambda k: returns[k].mean())
        old_returns = returns[old] if returns[old].mean() < zero.mean() else zero
        new = min(returns, key=lambda k: returns[k].mean())
        new_returns = returns[new] if returns[new].mean() < zero.mean() else zero
        gap = t_interval(old_returns - new_returns, 1 - (1 - confidence) / m)
        rows.append(
            {
                "agent": r["name"],
                "zero": float(zero.mean()),
                "harm": {k: list(v) for k, v in harm.items()},
                "old_worst": float(old_returns.mean()),
                "new_worst": float(new_returns.mean()),
                "new_worst_nature": new if returns[new].mean() < zero.mean() else "zero",
                "gap": list(gap),
                "zero_matches_archive": r["zero_matches_archive"],
            }
        )
    return rows


def cost_rows(results: list[dict]) -> dict:
    """Per nature played: seconds and simulator steps per episode, mean over agents."""
    out = {}
    names = dict.fromkeys(k for r in results for k, v in r.items() if isinstance(v, dict) and "seconds" in v)
    for name in names:
        played = [r[name] for r in results if name in r]
        out[name] = {
            "agents": len(played),
            "seconds_per_episode": float(np.mean([p["seconds"] / len(p["returns"]) for p in played])),
            "sim_steps_per_episode": float(np.mean([p["cost"]["sim_steps_per_step"] * 200 for p in played])),
        }
    return out


def replan_rows(results: list[dict], confidence: float) -> dict:
    """For the runs played at other re-planning intervals: the harm each interval adds over the default."""
    played = [r for r in results if any(k.startswith("horizon-m") for k in r)]
    if not played:
        return {}
    keys = sorted({k for r in played for k in r if k.startswith("horizon-m")}, key=lambda k: int(k[9:]))
    out = {}
    for key in keys:
        diffs = np.concatenate([np.array(r["horizon"]["returns"]) - np.array(r[key]["returns"]) for r in played])
        out[key] = {"runs": len(played), "extra_harm": list(t_interval(diffs, confidence))}
    return out


def fmt(v: list[float]) -> str:
    return f"{v[0]:+.1f} [{v[1]:+.1f}, {v[2]:+.1f}]"


def additions(rows: list[dict]) -> str:
    """What each nature adds over the others, over agents: the per-agent differences in harm."""

    def harm(r: dict, k: str) -> float:
        return r["harm"][k][0]

    best = [max(harm(r, "horizon"), harm(r, "search")) for r in rows]
    search = [harm(r, "search") - harm(r, "horizon") for r in rows]
    learned = [harm(r, "learned") - b for r, b in zip(rows, best)]
    above = {k: sum(harm(r, k) > b for r, b in zip(rows, best)) for k in ("learned", "planning")}
    return (
        "What each nature adds, over agents (mean and 95% Student t interval of the per-agent differences in "
        f"harm): search over horizon {fmt(t_interval(search))}, search the more harmful of the two on "
        f"{sum(d > 0 for d in search)} agents, and what it adds to the worst case (the better of the two, minus "
        f"horizon) {fmt(t_interval([max(d, 0.0) for d in search]))}; the learned adversary over the better of "
        f"horizon and search {fmt(t_interval(learned))}, more harmful than both on {above['learned']} agents; the "
        f"planning nature more harmful than both on {above['planning']}."
    )


def markdown(rows: list[dict], cost: dict, replan: dict, args: argparse.Namespace, n_episodes: int) -> str:
    m = len(rows)
    methods: dict[str, list[dict]] = {}
    for row in rows:
        methods.setdefault(row["agent"].rsplit("-s", 1)[0], []).append(row)
    lines = [
        "# The TC worst case at the study's radius: which nature finds it",
        "",
        f"Pendulum-v1, L = 0.00128 normalised (L-inf), the archived study's {m} agents, each on {n_episodes} of its TC "
        "protocol's 100 episodes (every "
        f"{args.every}-th: the static protocol's first episode at a grid point, its psi_0 and seed). Harm is the zero "
        "nature's return minus the nature's, per episode; higher is more harmful. `learned` and `planning` are the "
        "archived protocol's natures (their returns read from the archive, on the same episodes), `horizon` and "
        "`search` the natures that simulate to the episode's end, played here.",
        "",
        "## Per method: mean harm over seeds",
        "",
        "Each cell: the mean over the method's seeds of the agent's mean harm, with a 95% Student t interval over "
        "seeds.",
        "",
        "| method | seeds | learned | planning | horizon | search | worst case before | worst case now |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method, group in methods.items():
        cells = [fmt(t_interval([g["harm"][k][0] for g in group])) for k in HARMFUL]
        before = fmt(t_interval([g["zero"] - g["old_worst"] for g in group]))
        now = fmt(t_interval([g["zero"] - g["new_worst"] for g in group]))
        lines.append(f"| {method} | {len(group)} | " + " | ".join(cells) + f" | {before} | {now} |")
    resolved = sum(r["gap"][1] > 0 for r in rows)
    by = {k: sum(r["new_worst_nature"] == k for r in rows) for k in (*HARMFUL, "zero")}
    lines += [
        "",
        f"The worst case with the new natures is lower than the archived protocol's on {resolved} of {m} agents by an "
        f"interval that excludes 0 (paired over episodes, Student t at the Bonferroni level 1 - 0.05/{m}, "
        f"simultaneous over the {m} agents). The lowest nature, by agent: "
        + ", ".join(f"{k} {v}" for k, v in by.items() if v)
        + ". The zero nature's returns equal the archived ones bit for bit on "
        f"{sum(r['zero_matches_archive'] for r in rows)} of {m} agents.",
        "",
        additions(rows),
        "",
        "![each nature's harm per agent](figures/tc_natures.png)",
        "",
        "## Cost per episode (200 steps)",
        "",
        "| nature | seconds | simulator steps |",
        "|---|---|---|",
    ]
    for name, c in cost.items():
        lines.append(f"| {name} | {c['seconds_per_episode']:.3f} | {c['sim_steps_per_episode']:.0f} |")
    if replan:
        lines += [
            "",
            "## Re-planning interval",
            "",
            "Harm the horizon nature adds when it re-plans every m steps instead of the default (paired over "
            "episodes, mean and 95% Student t interval):",
            "",
            "| m | runs | extra harm |",
            "|---|---|---|",
        ]
        for key, v in replan.items():
            lines.append(f"| {key[9:]} | {v['runs']} | {fmt(v['extra_harm'])} |")
    lines += [
        "",
        "## Per agent",
        "",
        "Each nature's harm: mean with a 95% Student t interval over the agent's episodes. *gap*: archived worst case "
        f"minus the new one, with the simultaneous interval (Bonferroni over {m}).",
        "",
        "| agent | zero | learned | planning | horizon | search | gap |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = " | ".join(fmt(r["harm"][k]) for k in HARMFUL)
        lines.append(f"| {r['agent']} | {r['zero']:.1f} | {cells} | {fmt(r['gap'])} |")
    lines += [
        "",
        f"Generated by `python benchmarks/tc_natures.py {' '.join(records.portable(a) for a in args.argv)}`.",
        "",
    ]
    return "\n".join(lines)


def plot(rows: list[dict]):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 3.6))
    x = np.arange(len(rows))
    for k, marker in zip(HARMFUL, "ov^s"):
        ax.scatter(x, [r["harm"][k][0] for r in rows], s=12, marker=marker, label=k)
    ax.axhline(0, color="grey", lw=0.8)
    ax.set_xticks(x[::10], [r["agent"] for r in rows][::10], rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("harm (zero - nature)")
    ax.set_title("Pendulum-v1, L = 0.00128: each nature's harm per archived agent")
    ax.legend(ncol=4, fontsize=8)
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("archive", type=Path, help="the Pendulum-v1 archive (with runs/)")
    parser.add_argument("--out", type=Path, required=True, help="where each agent's result is kept")
    parser.add_argument("--every", type=int, default=1, help="play every k-th of the protocol's episodes")
    parser.add_argument("--workers", type=int, default=2, help="Ray workers (one CPU each)")
    parser.add_argument("--ablation", action="store_true", help="the radius ablation's runs too")
    parser.add_argument("--replan", default="20,200", help="other re-planning intervals of the horizon nature")
    parser.add_argument("--replan-runs", type=int, default=12, help="runs played at those intervals (the first ones)")
    parser.add_argument("--limit", type=int, default=0, help="only the first N runs (0: all)")
    parser.add_argument("--no-doc", action="store_true", help="leave docs/ as they are (a smoke run)")
    args = parser.parse_args(argv)
    args.argv = list(argv) if argv is not None else __import__("sys").argv[1:]
    if args.every < 1:
        parser.error(f"--every must be a positive integer, got {args.every}")
    runs = find_runs(args.archive, args.ablation)
    runs = runs[: args.limit] if args.limit else runs
    replans = tuple(int(m) for m in args.replan.split(",") if m.strip())
    settings = {"every": args.every, "replans": list(replans)}
    todo, results = [], {}
    for k, run in enumerate(runs):
        path = args.out / "agents" / f"{run_name(run)}.json"
        want = {**settings, "replans": list(replans) if k < args.replan_runs else []}
        if path.is_file() and read_json(path).get("settings") == want:
            results[run] = read_json(path)
        else:
            todo.append((run, path, want))
    jobs = [((str(run), args.every, tuple(w["replans"])), (run, path, w)) for run, path, w in todo]
    for (run, path, want), result in ray_map(play_run, jobs, args.workers):
        result = {"settings": want, "name": run_name(run), **result}
        atomic_write_json(path, result)
        results[run] = result
    ordered = [results[run] for run in runs]
    for r in ordered:
        r["name"] = run_name(Path(r["run"]))
    rows = agent_rows(ordered, CONFIDENCE)
    cost, replan = cost_rows(ordered), replan_rows(ordered, CONFIDENCE)
    n_episodes = len(ordered[0]["episodes"])
    if not args.no_doc:
        atomic_write_text(DOC, markdown(rows, cost, replan, args, n_episodes))
        save_figure(plot(rows), FIGURE)
    records.write_record(
        "tc_natures",
        args={k: v for k, v in vars(args).items() if k != "argv"},
        threads={"torch per worker": 1, "workers": args.workers},
        rounds={r["name"]: {k: v for k, v in r.items() if k not in ("settings", "name")} for r in ordered},
        targets=[],
        unit="episodic returns; seconds of wall time per worker",
        extra={"agents": rows, "cost": cost, "replan": replan},
    )
    print(json.dumps({"cost": cost, "replan": replan}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
