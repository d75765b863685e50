"""The report's figures: training curves, the static grid, fixed-adversary results, evaluation-adversary curves,
schedules."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from tcmdp.ball import DEFAULT_RADIUS, Ball
from tcmdp.deep.report.runs import EvaluatedRun
from tcmdp.deep.report.tables import ENV_ORDER, ordered_rows, raw_table
from tcmdp.deep.train.metrics import training_curve
from tcmdp.env_registry import param_space
from tcmdp.io import read_json
from tcmdp.plotting import pyplot as _plt
from tcmdp.plotting import save_figure
from tcmdp.schedules import FIXED_ADVERSARIES, make_schedule
from tcmdp.schedules_cli import plot_schedules


def _envs(runs: Sequence[EvaluatedRun]) -> list[str]:
    present = {r.env for r in runs}
    return [e for e in ENV_ORDER if e in present] + sorted(present - set(ENV_ORDER))


def _mean_curve(curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and std of several (x, y) curves on the union of their x, each interpolated (no extrapolation)."""
    xs = np.unique(np.concatenate([x for x, _ in curves]))
    ys = np.full((len(curves), xs.size), np.nan)
    for i, (x, y) in enumerate(curves):
        inside = (xs >= x.min()) & (xs <= x.max())
        ys[i, inside] = np.interp(xs[inside], x, y)
    return xs, np.nanmean(ys, axis=0), np.nanstd(ys, axis=0)


def read_training_curve(run: EvaluatedRun) -> tuple[np.ndarray, np.ndarray] | None:
    """(step, mean episodic return) from the run's metrics.csv or metrics.jsonl, or None if it has none."""
    x, y = training_curve(run.path)
    return None if x.size == 0 else (x.astype(float), y)


def _per_env_figure(runs: Sequence[EvaluatedRun], draw, title: str, xlabel: str, ylabel: str):
    """One panel per env; ``draw(ax, env)`` plots a panel and says whether it drew anything. None if nothing was."""
    plt = _plt()
    envs = _envs(runs)
    fig, axes = plt.subplots(1, len(envs), figsize=(4.5 * len(envs), 3.4), squeeze=False)
    drawn = False
    for ax, env in zip(axes[0], envs):
        if draw(ax, env):
            drawn = True
            ax.legend(fontsize="x-small")
        ax.set_title(env)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
    fig.suptitle(title)
    fig.tight_layout()
    if not drawn:
        plt.close(fig)
        return None
    return fig


def _curves_figure(runs: Sequence[EvaluatedRun], read, title: str, xlabel: str):
    """Mean ± std over seeds of each method's curve ``read(run)``, one panel per env."""

    def draw(ax, env: str) -> bool:
        by_method: dict[str, list] = {}
        for run in runs:
            curve = read(run) if run.env == env else None
            if curve is not None:
                by_method.setdefault(run.label, []).append(curve)
        oracle, other = ordered_rows(by_method)
        for method in oracle + other:
            xs, mean, std = _mean_curve(by_method[method])
            (line,) = ax.plot(xs, mean, label=f"{method} (n={len(by_method[method])})", lw=1.2)
            ax.fill_between(xs, mean - std, mean + std, color=line.get_color(), alpha=0.15)
        return bool(by_method)

    return _per_env_figure(runs, draw, title, xlabel, "episodic return")


def training_curves(runs: Sequence[EvaluatedRun], out: Path) -> list[Path]:
    """Mean +- std over seeds of the training return, one panel per env, one line per method."""
    fig = _curves_figure(runs, read_training_curve, "Training curves (mean ± std over seeds)", "environment step")
    return [] if fig is None else save_figure(fig, out / "training_curves")


def mean_static_grid(runs: Sequence[EvaluatedRun]) -> tuple[list[np.ndarray], np.ndarray]:
    """The static protocol's mean return per psi grid point, averaged over ``runs`` (one env, one grid).

    Returns ``(axes, values)``: the grid's coordinates per psi dimension and an array of shape
    ``(len(axes[0]), ..., len(axes[d-1]))`` with ``values[i, j, ...]`` the mean return at
    ``(axes[0][i], axes[1][j], ...)``."""
    results = [r.evals["static.json"] for r in runs]
    psi = np.asarray(results[0]["psi"], dtype=float)
    axes = [np.unique(psi[:, k]) for k in range(psi.shape[1])]
    index = tuple(np.searchsorted(axes[k], psi[:, k]) for k in range(psi.shape[1]))
    values = np.full([len(a) for a in axes], np.nan)
    values[index] = np.mean([np.asarray(r["point_means"], dtype=float) for r in results], axis=0)
    return axes, values


def _grid_slices(axes: list[np.ndarray], values: np.ndarray) -> list[tuple[int, int, np.ndarray, str]]:
    """(x dim, y dim, 2-D array [x, y], what is held) for each picture: the grid itself for a 2-D Psi, the
    three planes through the worst point for a 3-D one, the line as a strip for a 1-D one."""
    worst = np.unravel_index(np.nanargmin(values), values.shape)
    if values.ndim == 1:
        return [(0, -1, values[:, None], "")]
    if values.ndim == 2:
        return [(0, 1, values, "")]
    out = []
    for held in reversed(range(values.ndim)):
        x, y = [k for k in range(values.ndim) if k != held][:2]
        plane = np.take(values, worst[held], axis=held)
        out.append((x, y, plane, f"{held}={axes[held][worst[held]]:.3g}"))
    return out


def static_grids(runs: Sequence[EvaluatedRun], out: Path) -> list[Path]:
    """Per env, per method: the mean return (over seeds) on the static psi grid as a heatmap, the worst point
    marked (a 3-D Psi is drawn as the three planes through its worst point). One shared colour scale per env."""
    plt = _plt()
    paths: list[Path] = []
    for env in _envs(runs):
        space = param_space(env)
        by_method: dict[str, list[EvaluatedRun]] = {}
        for run in runs:
            if run.env == env and "static.json" in run.evals:
                by_method.setdefault(run.label, []).append(run)
        if not by_method:
            continue
        oracle, other = ordered_rows(by_method)
        grids = {m: mean_static_grid(by_method[m]) for m in oracle + other}
        low = min(np.nanmin(v) for _, v in grids.values())
        high = max(np.nanmax(v) for _, v in grids.values())
        n_slices = len(_grid_slices(*next(iter(grids.values()))))
        # 3-D: one row of three planes per method; 2-D: the methods side by side, four to a row.
        n_cols = n_slices if n_slices > 1 else min(4, len(grids))
        n_rows = math.ceil(len(grids) * n_slices / n_cols)
        fig, axs = plt.subplots(
            n_rows, n_cols, figsize=(3.6 * n_cols + 0.8, 3.0 * n_rows + 0.4), squeeze=False, constrained_layout=True
        )
        panels = iter(axs.ravel())
        image = None
        for method, (axes, values) in grids.items():
            worst = np.unravel_index(np.nanargmin(values), values.shape)
            worst_psi = ", ".join(f"{axes[k][worst[k]]:.3g}" for k in range(values.ndim))
            for col, (x, y, plane, held) in enumerate(_grid_slices(axes, values)):
                ax = next(panels)
                ys = axes[y] if y >= 0 else np.array([0.0])
                image = ax.pcolormesh(axes[x], ys, plane.T, vmin=low, vmax=high, cmap="viridis", shading="nearest")
                ax.plot(axes[x][worst[x]], ys[worst[y]] if y >= 0 else 0.0, "rx", ms=10, mew=2)
                ax.set_xlabel(space.names[x])
                if y >= 0:
                    ax.set_ylabel(space.names[y])
                else:
                    ax.set_yticks([])
                if held:
                    k, value = held.split("=")
                    held = f", {space.names[int(k)]}={value}"
                ax.set_title(f"{method} (n={len(by_method[method])}){held}", fontsize="small")
                if col == 0:
                    ax.annotate(
                        f"worst {np.nanmin(values):.0f} at ({worst_psi})",
                        (0.02, 0.02),
                        xycoords="axes fraction",
                        color="white",
                        fontsize="x-small",
                    )
        for ax in panels:
            ax.set_visible(False)
        fig.colorbar(image, ax=axs, label="mean episodic return", shrink=0.8)
        fig.suptitle(f"{env}: static grid, mean return over seeds (x: worst point)", fontsize="medium")
        paths += save_figure(fig, out / f"static_grid_{env}")
    return paths


def read_adversary_curve(run: EvaluatedRun) -> tuple[np.ndarray, np.ndarray] | None:
    """(adversary step, agent's return) during the TC worst-case adversary's training, or None."""
    path = run.path / "eval" / "tc_worst.json"
    if not path.is_file():
        return None
    curve = read_json(path, f"run 'tcmdp evaluate {run.path} --protocol tc-worst' again").get("curve") or []
    if not curve:
        return None
    return np.array([c["step"] for c in curve], float), np.array([c["return"] for c in curve], float)


def adversary_curves(runs: Sequence[EvaluatedRun], out: Path) -> list[Path]:
    """The paper's sanity check: the frozen agent's return while the evaluation adversary trains (it should fall)."""
    title = "Agent return while the TC evaluation adversary trains"
    fig = _curves_figure(runs, read_adversary_curve, title, "adversary training step")
    return [] if fig is None else save_figure(fig, out / "adversary_curves")


def held_out_curves(runs: Sequence[EvaluatedRun], out: Path) -> list[Path]:
    """Each run's held-out score of the TC evaluation adversary, its stopping step marked: a dot where it
    converged, a cross where it hit the step cap (its number is then an upper bound on the worst case)."""

    def draw(ax, env: str) -> bool:
        colors: dict[str, str] = {}
        for run in runs:
            result = run.evals.get("tc_worst.json") or {}
            held_out = result.get("held_out") or []
            if run.env != env or not held_out:
                continue
            xs, ys = [h["step"] for h in held_out], [h["return"] for h in held_out]
            label = None if run.label in colors else run.label
            (line,) = ax.plot(xs, ys, lw=1.0, color=colors.get(run.label), label=label)
            colors.setdefault(run.label, line.get_color())
            capped = result.get("stop_reason") == "cap"
            ax.plot(xs[-1], ys[-1], "x" if capped else "o", color=line.get_color(), ms=7 if capped else 4)
        return bool(colors)

    title = "TC evaluation adversary's held-out score (o: converged, x: step cap)"
    fig = _per_env_figure(runs, draw, title, "adversary training step", "held-out return")
    return [] if fig is None else save_figure(fig, out / "adversary_held_out")


def fixed_adversaries(runs: Sequence[EvaluatedRun], out: Path) -> list[Path]:
    """Grouped bars per env: mean +- std over seeds of the return against each fixed schedule, per method."""
    tables = {name: raw_table(runs, f"fixed_{name}") for name in FIXED_ADVERSARIES}
    if not any(tables.values()):
        return []
    plt = _plt()
    envs = _envs(runs)
    fig, axes = plt.subplots(len(envs), 1, figsize=(9, 3.2 * len(envs)), squeeze=False)
    for ax, env in zip(axes[:, 0], envs):
        methods = sorted({m for t in tables.values() for m, row in t.items() if env in row})
        oracle, other = ordered_rows(dict.fromkeys(methods))
        methods = oracle + other
        width = 0.8 / max(1, len(methods))
        for i, method in enumerate(methods):
            means = [tables[s].get(method, {}).get(env) for s in FIXED_ADVERSARIES]
            x = np.arange(len(FIXED_ADVERSARIES)) + (i - (len(methods) - 1) / 2) * width
            ax.bar(
                x,
                [c.mean if c else np.nan for c in means],
                width,
                yerr=[c.std if c else 0 for c in means],
                label=method,
                capsize=2,
            )
        ax.set_xticks(np.arange(len(FIXED_ADVERSARIES)), FIXED_ADVERSARIES)
        radii = {
            r.evals["fixed.json"]["settings"].get("radius") for r in runs if r.env == env and "fixed.json" in r.evals
        }
        ax.set_title(f"{env}: fixed adversaries (L = {', '.join(f'{x:g}' for x in sorted(radii))})")
        ax.set_ylabel("episodic return")
        ax.legend(fontsize="x-small", ncol=3)
    fig.tight_layout()
    return save_figure(fig, out / "fixed_adversaries")


def schedule_trajectories(
    envs: Sequence[str], out: Path, radius: float = DEFAULT_RADIUS, horizon: int = 1000
) -> list[Path]:
    """The psi trajectory each fixed schedule draws (seed 0), one figure per env."""
    paths: list[Path] = []
    for env in envs:
        space = param_space(env)
        trajectories = {}
        for k, name in enumerate(FIXED_ADVERSARIES):
            schedule = make_schedule(name, space, ball=Ball(radius), horizon=horizon)
            schedule.reset(np.random.default_rng([0, k]))
            trajectories[name] = schedule.trajectory(horizon)
        fig = plot_schedules(trajectories, space, f"Fixed adversaries' psi on {env} (L={radius}, T={horizon})")
        paths += save_figure(fig, out / f"schedules_{env}")
    return paths
