"""The exact bridge: trained Pendulum-v1 agents under the exact TC adversary of the discretised pendulum.

:func:`run_bridge` (the script ``python -m paper_figures.bridge RUN_DIR... --out DIR``) takes each agent's
deterministic actor onto the grid of ``tcmdp.theory.make_pendulum`` (the same dynamics and the same Psi: mass and
length) and computes, at every radius the discretised psi grid can resolve (multiples of its spacing, normalised
L-inf units, from 0 to the diameter 1):

- ``agent``: the exact worst-case value of the agent's tabular policy against the optimal TC adversary of that
  radius (nature also picks psi_0: the robust objective);
- ``tc_optimum``: the exact TC-robust optimum at that radius, ``max_pi`` of the same quantity (Theorem 1's
  fixed point: an oracle policy), so ``agent <= tc_optimum``;
- ``psi_rect``: the exact psi-rectangular optimum (nature picks any psi in Psi at every step), radius-free;

with the agent's exact static worst and mean values (psi fixed per episode). Values ``J`` are in the model's
units (rewards ``1 - c / c_max``); ``*_gym`` columns give the same value as a discounted sum of Pendulum-v1's
reward. Writes ``bridge.csv``, ``bridge.md``, ``bridge.json`` and ``bridge.png`` / ``bridge.pdf``.

``--radii 0,0.1,0.2`` restricts the radii (a nature with a large ball is the slow part: each backup takes a
minimum over every psi it reaches); ``--workers N`` solves N runs side by side as Ray tasks. Each run's rows are
kept in ``DIR/agents/`` as soon as they are solved, with the run's name and its agent's id, so a killed bridge
started again redoes only what was left, and a folder given another's ``agents/`` solves only the agents that
folder has not.
"""

from __future__ import annotations

import argparse
import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from tcmdp import Ball
from tcmdp.bridge.policy import deep_tabular_policy, to_gym_return
from tcmdp.io import atomic_write_json, portable_path, read_json
from tcmdp.markdown import write_table
from tcmdp.options import field_docs
from tcmdp.plotting import save_figure
from tcmdp.theory import (
    TC,
    PendulumConfig,
    PsiRect,
    make_pendulum,
    policy_value,
    solve,
    start_value,
    worst_case_oracle,
)
from tcmdp.theory.mdp import ParametricMDP

FIELDS = [
    "agent",
    "method",
    "seed",
    "trained_L",
    "L",
    "agent_J",
    "tc_optimum_J",
    "psi_rect_J",
    "agent_gym",
    "tc_optimum_gym",
    "psi_rect_gym",
    "static_worst_J",
    "static_mean_J",
]


def resolvable_radii(mdp: ParametricMDP) -> list[float]:
    """The normalised L-inf radii at which the psi grid's reachable sets change: every multiple ``j / (n_k - 1)``
    of a dimension's spacing, from 0 (nature never moves) to 1 (it reaches all of Psi in one step)."""
    u = mdp.space.normalize(mdp.points)
    radii = {0.0}
    for k in range(mdp.space.d):
        n = np.unique(np.round(u[:, k], 12)).size
        radii |= {round(j / (n - 1), 12) for j in range(n)} if n > 1 else set()
    return sorted(radii)


def trained_radius(run_dir: Path, mdp: ParametricMDP) -> float | None:
    """The run's training radius as a normalised L-inf radius on ``mdp``'s Psi (a raw-unit box of half-width r is
    held by the normalised ball of radius ``max_k r / width_k``); None for a method without a TC nature."""
    config = read_json(Path(run_dir) / "config.json", "restore the run's config")
    if "TC-" not in config["method"] or config.get("radius") is None:
        return None
    radius = float(config["radius"])
    # Runs made before radius_units existed were trained in normalised units.
    if config.get("radius_units", "normalized") == "raw":
        return float(np.max(radius / mdp.space.width))
    return radius


def one_blas_thread() -> Any:
    """A context in which numpy's BLAS runs on one thread, as in a Ray worker (Ray starts them with
    ``OMP_NUM_THREADS=1``): a BLAS on every core sums in another order, and values solved to ``tol`` differ in
    their last digits with the number of cores (the archive's check compares bytes)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def exact_references(mdp: ParametricMDP, radii: Sequence[float], tol: float, progress: bool = True):
    """The radius-free exact psi-rectangular optimum and the exact TC optimum at each radius (start values),
    solved on one BLAS thread (:func:`one_blas_thread`)."""
    with one_blas_thread():
        psi_rect = start_value(mdp, solve(PsiRect(mdp), tol=tol).v)
        optimum = {}
        for L in tqdm(radii, desc="TC optimum", unit="L", disable=not progress):
            optimum[L] = start_value(mdp, solve(TC(mdp, Ball(L)), tol=tol).v)
    return psi_rect, optimum


def reference_columns(mdp: ParametricMDP, L: float, references: tuple[float, dict[float, float]]) -> dict[str, float]:
    """A row's columns that do not depend on its agent: the exact TC optimum at ``L`` and the psi-rectangular
    optimum of ``references`` (:func:`exact_references`), in the model's units and as gymnasium returns."""
    psi_rect, optimum = references
    return {
        "tc_optimum_J": optimum[L],
        "psi_rect_J": psi_rect,
        "tc_optimum_gym": to_gym_return(mdp, optimum[L]),
        "psi_rect_gym": to_gym_return(mdp, psi_rect),
    }


def agent_rows(
    mdp: ParametricMDP,
    name: str,
    pi: np.ndarray,
    references: tuple[float, dict[float, float]],
    about: dict[str, Any] | None = None,
    tol: float = 1e-3,
) -> list[dict[str, Any]]:
    """One policy's rows, one per radius of ``references`` (from :func:`exact_references`): its exact TC worst
    case ``min over nature of J(pi)`` beside the exact optima, and its exact static worst and mean values."""
    static = policy_value(mdp, pi) @ mdp.start
    rows = []
    for L in references[1]:
        agent = start_value(mdp, worst_case_oracle(mdp, Ball(L), pi, tol=tol).v)
        best = reference_columns(mdp, L, references)
        rows.append(
            {
                "agent": name,
                **(about or {}),
                "L": L,
                "agent_J": agent,
                "tc_optimum_J": best["tc_optimum_J"],
                "psi_rect_J": best["psi_rect_J"],
                "agent_gym": to_gym_return(mdp, agent),
                "tc_optimum_gym": best["tc_optimum_gym"],
                "psi_rect_gym": best["psi_rect_gym"],
                "static_worst_J": float(static.min()),
                "static_mean_J": float(static.mean()),
            }
        )
    return rows


def bridge_rows(
    mdp: ParametricMDP,
    policies: dict[str, np.ndarray],
    radii: Sequence[float] | None = None,
    about: dict[str, dict[str, Any]] | None = None,
    tol: float = 1e-3,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """One row per (policy, radius): the policy's exact TC worst case next to the exact TC optimum and the exact
    psi-rectangular optimum (module docstring). ``policies``: name -> tabular policy on ``mdp`` (``(S,)``,
    ``(S, A)``, ``(G, S)`` or ``(G, S, A)``); ``about``: name -> extra columns (method, seed, trained_L). Solved
    on one BLAS thread (:func:`one_blas_thread`), as the archive's rows are."""
    radii = resolvable_radii(mdp) if radii is None else [float(L) for L in radii]
    references = exact_references(mdp, radii, tol, progress)
    rows = []
    with one_blas_thread():
        for name, pi in tqdm(policies.items(), desc="agents' TC worst case", unit="agent", disable=not progress):
            rows += agent_rows(mdp, name, pi, references, (about or {}).get(name), tol)
    return rows


def run_about(run_dir: Path, mdp: ParametricMDP) -> dict[str, Any]:
    """A Pendulum-v1 run's method, seed and training radius (normalised), or a ``ValueError`` naming the problem."""
    if not (Path(run_dir) / "config.json").is_file():
        raise ValueError(f"run directory {str(run_dir)!r} has no config.json (is it a 'tcmdp train' output?)")
    config = read_json(Path(run_dir) / "config.json", "restore the run's config")
    if config.get("env") != "Pendulum-v1":
        raise ValueError(f"the bridge needs Pendulum-v1 runs, got env {config.get('env')!r} in {run_dir}")
    return {"method": config["method"], "seed": config["seed"], "trained_L": trained_radius(run_dir, mdp)}


def _run_rows(mdp, run_dir: str, references, tol: float, root: str) -> list[dict[str, Any]]:
    """A run's rows: its actor tabularised on ``mdp``, then solved, torch and the BLAS on one thread (one task
    per core); the run is named relative to ``root``."""
    import torch

    torch.set_num_threads(1)
    with one_blas_thread():
        pi, _ = deep_tabular_policy(Path(run_dir), mdp)
        # Named relative to a directory: the tables are committed, and must not hold a machine's paths.
        name = portable_path(run_dir, root)
        return agent_rows(mdp, name, pi, references, run_about(Path(run_dir), mdp), tol)


def run_cache_path(out: Path, name: str, agent: str) -> Path:
    """Where the results of the run named ``name`` (its :func:`~tcmdp.io.portable_path`) for the agent ``agent``
    (:func:`latest_agent_id`) are kept under ``out``: ``out/agents/<hash of both>.json``. Named, not located, so
    that the kept results of an archive moved to another folder or machine are still found; the agent is in the hash so
    that two runs outside the naming folder with the same last parts of their paths keep a file each."""
    return out / "agents" / (hashlib.sha1(f"{name}\0{agent}".encode()).hexdigest()[:16] + ".json")


def read_kept(out: Path, name: str, agent: str, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The results kept under ``out`` (:func:`run_cache_path`) for the run named ``name`` and the agent
    ``agent``, when they were computed with ``settings``; ``None`` otherwise (nothing kept, or another run, agent
    or settings)."""
    path = run_cache_path(out, name, agent)
    kept = read_json(path, "delete it to compute the run again") if path.is_file() else {}
    return kept if (kept.get("settings"), kept.get("run"), kept.get("agent")) == (settings, name, agent) else None


def latest_agent_id(run_dir: Path) -> str:
    """The id ``FILE:SHA256[:16]`` of a run's latest agent (:func:`tcmdp.deep.train.checkpoint.agent_id`, as
    ``tcmdp evaluate`` records it): the same for the run and for its archived copy (cut to the actor), another
    for an agent trained again."""
    from tcmdp.deep.train.checkpoint import agent_file, agent_id

    return agent_id(agent_file(run_dir, None))


def runs_rows(
    mdp: ParametricMDP,
    run_dirs: Sequence[Path],
    radii: Sequence[float],
    tol: float,
    out: Path,
    settings: dict[str, Any],
    workers: int = 1,
    progress: bool = True,
    root: Path | None = None,
) -> list[dict[str, Any]]:
    """:func:`bridge_rows` for run directories, one Ray task per run on ``workers`` CPUs (serial for 1), each
    run named by its path relative to ``root`` (default: the current directory).

    Each run's rows are written to ``out/agents/`` as soon as they are computed (atomically, with the settings,
    the run's name and its agent's id), so a killed bridge started again redoes only the runs it had not
    finished; rows kept for the same name, agent and settings are read, wherever they were solved, with this
    bridge's exact optima (:func:`exact_references`, solved again each time) in place of the ones kept.
    """
    root = str(Path.cwd() if root is None else root)
    for run in run_dirs:  # refuse bad input before any solve
        run_about(run, mdp)
    # Solved again each time (seconds), so that every row, kept or new, holds the same optima.
    references = exact_references(mdp, radii, tol, progress)
    todo, rows, keys = [], {}, {}

    def keep(run: str, result: list[dict[str, Any]]) -> None:
        rows[run] = result
        name, agent = keys[run]
        kept = {"settings": settings, "run": name, "agent": agent, "rows": result}
        atomic_write_json(run_cache_path(out, name, agent), kept)

    for run in run_dirs:
        keys[str(run)] = name, agent = portable_path(run, root), latest_agent_id(Path(run))
        kept = read_kept(out, name, agent, settings)
        if kept is None:
            todo.append(str(run))
            continue
        # Rows kept from a bridge whose optima were solved elsewhere (another BLAS thread count, or another
        # CPU) take this bridge's: the agent's own values do not depend on them.
        current = [row | reference_columns(mdp, row["L"], references) for row in kept["rows"]]
        if current != kept["rows"]:
            keep(str(run), current)
        rows[str(run)] = current
    bar = tqdm(total=len(run_dirs), initial=len(rows), desc="agents' TC worst case", unit="agent", disable=not progress)
    if todo:
        if workers <= 1:
            for run in todo:
                keep(run, _run_rows(mdp, run, references, tol, root))
                bar.update()
        else:
            import ray

            # A local instance of its own, as the sweep starts: never a stale cluster that /tmp/ray still names.
            ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False)
            try:
                task = ray.remote(num_cpus=1)(_run_rows)
                shared = ray.put(mdp)
                pending = {task.remote(shared, run, references, tol, root): run for run in todo}
                while pending:
                    done, _ = ray.wait(list(pending), num_returns=1)
                    keep(pending.pop(done[0]), ray.get(done[0]))
                    bar.update()
            finally:
                ray.shutdown()
    bar.close()
    return [row for run in run_dirs for row in rows[str(run)]]


# A method's line per training radius, smallest first (a radius ablation's larger radii dashed, then dotted).
LINE_STYLES = ("-", "--", ":", "-.")


def plot_bridge(rows: list[dict[str, Any]], title: str = "Pendulum-v1: exact TC worst case of the trained agents"):
    """Per method (and training radius): the mean over seeds of the agents' exact TC worst case against L, the
    seeds' range shaded, with the exact TC optimum and the psi-rect value. A method trained at several radii (a
    radius ablation) keeps one colour, its smallest radius drawn solid and the larger ones dashed, then dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summary = summarise(rows)
    method_of = {_label(r): str(r.get("method", r["agent"])) for r in rows}
    radius = {_label(r): r.get("trained_L") for r in rows}
    # Each label's place among its method's labels, the untrained first, then by training radius.
    order = sorted(radius, key=lambda k: (radius[k] is not None, radius[k] or 0.0))
    rank = {k: [o for o in order if method_of[o] == method_of[k]].index(k) for k in order}
    colours = {m: f"C{i % 10}" for i, m in enumerate(dict.fromkeys(method_of[r["method"]] for r in summary))}
    fig, ax = plt.subplots(figsize=(8, 5))
    for label in dict.fromkeys(r["method"] for r in summary):
        mine = sorted((r for r in summary if r["method"] == label), key=lambda r: r["L"])
        L = [r["L"] for r in mine]
        style = {"color": colours[method_of[label]], "ls": LINE_STYLES[rank[label] % len(LINE_STYLES)]}
        (line,) = ax.plot(L, [r["agent_J_mean"] for r in mine], marker="o", ms=3, label=label, **style)
        if mine[0]["seeds"] > 1:
            lows, highs = [r["agent_J_min"] for r in mine], [r["agent_J_max"] for r in mine]
            ax.fill_between(L, lows, highs, color=line.get_color(), alpha=0.12)
    optimum = sorted({(r["L"], r["tc_optimum_J"]) for r in summary})
    ax.plot(*zip(*optimum), "k-", lw=2.5, label="exact TC optimum")
    ax.axhline(rows[0]["psi_rect_J"], color="grey", ls="--", lw=2, label="exact psi-rect optimum")
    ax.set_xlabel("L (the exact TC adversary's radius, normalised L-inf)")
    ax.set_ylabel("worst-case value J (nature picks psi_0)")
    ax.set_title(title)
    ax.legend(fontsize="x-small", ncol=2)
    fig.tight_layout()
    return fig


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per method and radius: the mean, lowest and highest exact TC worst case over its seeds (gym units too),
    beside the exact TC optimum at that radius."""
    groups: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((_label(row), float(row["L"])), []).append(row)
    out = []
    for (method, L), mine in sorted(groups.items(), key=lambda kv: (kv[0][1], -np.mean([r["agent_J"] for r in kv[1]]))):
        values = np.array([r["agent_J"] for r in mine])
        out.append(
            {
                "method": method,
                "L": L,
                "seeds": len(mine),
                "agent_J_mean": float(values.mean()),
                "agent_J_min": float(values.min()),
                "agent_J_max": float(values.max()),
                "agent_gym_mean": float(np.mean([r["agent_gym"] for r in mine])),
                "tc_optimum_J": mine[0]["tc_optimum_J"],
                "tc_optimum_gym": mine[0]["tc_optimum_gym"],
            }
        )
    return out


def _label(row: dict[str, Any]) -> str:
    """A row's method, with its training radius when it has one (the radius ablation's runs are their own rows)."""
    method = str(row.get("method", row["agent"]))
    trained = row.get("trained_L")
    return method if trained is None else f"{method} (trained L={trained:.2g})"


SUMMARY_FIELDS = [
    "method",
    "L",
    "seeds",
    "agent_J_mean",
    "agent_J_min",
    "agent_J_max",
    "agent_gym_mean",
    "tc_optimum_J",
    "tc_optimum_gym",
]


def write_bridge(rows: list[dict[str, Any]], out: Path, settings: dict[str, Any]) -> list[Path]:
    """``bridge.csv``, ``bridge.md``, ``bridge.json`` (rows and settings), the per-method ``summary.csv`` /
    ``summary.md`` (:func:`summarise`) and the figure, under ``out``."""
    write_table(out, "bridge", rows, FIELDS, digits=3)
    write_table(out, "summary", summarise(rows), SUMMARY_FIELDS, digits=2)
    atomic_write_json(out / "bridge.json", {"settings": settings, "rows": rows})
    written = [out / f"{stem}.{ext}" for stem in ("bridge", "summary") for ext in ("csv", "md")]
    return [*written, out / "bridge.json", *save_figure(plot_bridge(rows), out / "bridge")]


# The discretised pendulum of the bridge and of the exact nature: 11 psi points a dimension resolve L = 0.1.
GRID = PendulumConfig(n_theta=25, n_thdot=25, n_torque=9, n_psi=11)
GRID_FIELDS = ("n_theta", "n_thdot", "n_torque", "n_psi")
# The bridge's grid, tolerance, radii (None: every radius the grid resolves) and Ray workers by default.
DEFAULTS = {**{k: getattr(GRID, k) for k in GRID_FIELDS}, "tol": 1e-3, "radii": None, "workers": 1}


def add_grid_arguments(parser: argparse.ArgumentParser) -> None:
    """The options ``--n-theta``, ``--n-thdot``, ``--n-torque`` and ``--n-psi`` of the scripts that solve on the
    bridge's discretised pendulum, defaulting to :data:`GRID`, each with its :class:`PendulumConfig` field's help.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The script's parser.
    """
    docs = field_docs(PendulumConfig)
    for name in GRID_FIELDS:
        default = getattr(GRID, name)
        help_text = docs.get(name, "").split("\n\n")[0].replace("%", "%%") + f" (default {default})"
        parser.add_argument(f"--{name.replace('_', '-')}", type=int, default=default, help=help_text)


def run_bridge(
    run_dirs: Sequence[Path], out: Path, progress: bool = True, root: Path | None = None, **options: Any
) -> list[Path]:
    """The whole bridge of ``run_dirs`` into ``out``: the pendulum model of ``options`` over :data:`DEFAULTS`,
    :func:`runs_rows` at its radii (runs named relative to ``root``, default the current directory) and
    :func:`write_bridge`. Returns the files written; ``ValueError`` names an unknown option."""
    unknown = sorted(set(options) - set(DEFAULTS))
    if unknown:
        raise ValueError(f"bridge settings must be among {sorted(DEFAULTS)}, got {unknown}")
    o = {**DEFAULTS, **options}
    config = PendulumConfig(n_theta=o["n_theta"], n_thdot=o["n_thdot"], n_torque=o["n_torque"], n_psi=o["n_psi"])
    mdp = make_pendulum(config)
    radii = resolvable_radii(mdp) if o["radii"] is None else sorted(o["radii"])
    settings = {**vars(config), "tol": o["tol"], "radii": radii}
    rows = runs_rows(mdp, run_dirs, radii, o["tol"], out, settings, o["workers"], progress, root)
    return write_bridge(rows, out, settings)
