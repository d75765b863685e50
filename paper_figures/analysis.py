"""Analysis code behind the notebooks (``notebooks/0*.ipynb``): each function computes one table or figure.

The notebooks stay readable by calling these; everything here is exact (``theory`` solvers) except the deep
agents of notebook 04, which are trained with ``tcmdp.deep.train`` and then evaluated exactly on the discretised
pendulum. Values are the start-distribution values ``J = sum_s mu(s) v(s, psi_0)`` of ``tcmdp.theory.start_value``:
``worst`` lets nature also pick psi_0 (the robust objective), ``mean`` averages psi_0 over the grid.

Sizes: ``TCMDP_NOTEBOOK_SIZE`` (``full``, the default, or ``small``, the test suite's quick run) and
``TCMDP_NOTEBOOK_OUT`` (default ``paper_figures/notebooks``) are read by :func:`notebook_settings`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tcmdp import Ball
from tcmdp.deep.train.metrics import training_curve  # noqa: F401  (the notebooks' learning curves)
from tcmdp.io import (
    atomic_write_csv,
    atomic_write_json,
    atomic_write_text,
    portable_path,  # noqa: F401  (the notebooks name runs without the machine's paths)
)
from tcmdp.markdown import markdown_table
from tcmdp.plotting import save_figure
from tcmdp.theory import (
    TC,
    PerPsi,
    PsiRect,
    SaRect,
    best_stacked_policy,
    best_vanilla_policy,
    covering_l1_budget,
    lipschitz_constants,
    lipschitz_prime,
    policy_value,
    solve,
    start_value,
    worst_case_oracle,
)
from tcmdp.theory.mdp import ParametricMDP

REPO = Path(__file__).resolve().parent.parent
SIZES = ("small", "full")


# --- settings and outputs -------------------------------------------------------------------------------------
def notebook_settings(name: str) -> tuple[bool, Path]:
    """``(FULL, out_dir)`` for notebook ``name``: ``FULL`` unless ``TCMDP_NOTEBOOK_SIZE=small``; figures, tables
    and ``results.json`` go to ``$TCMDP_NOTEBOOK_OUT/name`` (default ``paper_figures/notebooks/name``)."""
    size = os.environ.get("TCMDP_NOTEBOOK_SIZE", "full")
    if size not in SIZES:
        raise ValueError(f"TCMDP_NOTEBOOK_SIZE must be one of {list(SIZES)}, got {size!r}")
    root = Path(os.environ.get("TCMDP_NOTEBOOK_OUT") or REPO / "paper_figures" / "notebooks")
    out = root / name
    out.mkdir(parents=True, exist_ok=True)
    return size == "full", out


def pendulum_sweep_dir() -> Path:
    """The Pendulum-v1 sweep notebook 04 reads at full size: ``$TCMDP_PENDULUM_SWEEP``, else the committed
    answer's archive ``paper_figures/results/pendulum`` (its ``runs/`` holds the study's agents, cut to their
    actors)."""
    return Path(os.environ.get("TCMDP_PENDULUM_SWEEP") or REPO / "paper_figures" / "results" / "pendulum")


def sweep_runs(sweep: Path, methods: list[str], seed: int = 0, env: str = "Pendulum-v1") -> dict[str, Path]:
    """The finished run directory of each method's ``seed`` in a sweep's first grid, or a ``FileNotFoundError``
    that says which is missing and how to make it."""
    runs = {m: Path(sweep) / "runs" / env / m / f"seed-{seed}" for m in methods}
    missing = [m for m, run in runs.items() if not (run / "done.json").is_file()]
    if missing:
        raise FileNotFoundError(
            f"no finished {env} run of {missing} (seed {seed}) under {sweep}: run 'tcmdp sweep pendulum --out "
            f"{sweep} --seeds {seed}' (docs/sweep.md gives its cost), or point TCMDP_PENDULUM_SWEEP at such a sweep"
        )
    return runs


def write_table(out: Path, stem: str, rows: list[dict[str, Any]], fields: list[str], digits: int = 3) -> str:
    """Write ``stem.csv`` and ``stem.md`` under ``out``; returns the Markdown (for display in the notebook)."""
    atomic_write_csv(out / f"{stem}.csv", rows, fields)

    def cell(x: Any) -> str:
        return f"{x:.{digits}f}" if isinstance(x, float | np.floating) else str(x)

    md = markdown_table(fields, [[cell(r.get(f, "")) for f in fields] for r in rows])
    atomic_write_text(out / f"{stem}.md", md)
    return md


def write_results(out: Path, results: dict[str, Any]) -> None:
    """The notebook's key numbers as ``results.json`` (what the test suite checks)."""
    atomic_write_json(out / "results.json", results)


def show_figure(fig: Any, stem: Path) -> None:
    """Save ``fig`` as ``stem.png`` / ``stem.pdf`` (``tcmdp.plotting.save_figure``) and display the PNG inline, so the
    executed notebook carries the figure in its outputs."""
    from IPython.display import Image, display

    display(Image(filename=str(save_figure(fig, stem)[0])))


# --- 01: conservatism ---------------------------------------------------------------------------------------
@dataclass
class FormulationPolicy:
    """The optimal deterministic policy of one formulation: ``actions`` is ``(S,)`` (vanilla: the formulation's
    value does not depend on psi) or ``(G, S)`` (oracle: it observes psi), with the formulation's own value."""

    name: str
    actions: np.ndarray
    value: float
    L: float | None = None

    @property
    def observes_psi(self) -> bool:
        return self.actions.ndim == 2


def formulation_policies(mdp: ParametricMDP, radii: list[float], tol: float = 1e-2) -> list[FormulationPolicy]:
    """Optimal policies of sa-rect L1 (the covering budget: its set holds every ``P_psi``), psi-rect, TC(L) for
    each ``L > 0`` in ``radii``, static (the per-psi optimum, ``= TC(0)``) and the nominal-psi optimum."""
    out = []
    sa = solve(SaRect(mdp, "l1", covering_l1_budget(mdp)), tol=tol)
    out.append(FormulationPolicy("sa-rect L1", sa.decision[0], start_value(mdp, sa.v)))
    pr = solve(PsiRect(mdp), tol=tol)
    out.append(FormulationPolicy("psi-rect", pr.decision[0], start_value(mdp, pr.v)))
    for L in radii:
        if L > 0:
            res = solve(TC(mdp, Ball(L)), tol=tol)
            out.append(FormulationPolicy(f"TC L={L:g}", res.decision.actions, start_value(mdp, res.v), L))
    static = solve(PerPsi(mdp), tol=tol)
    out.append(FormulationPolicy("static", static.decision.actions, start_value(mdp, static.v), 0.0))
    g0 = mdp.nominal_index()
    nominal = static.decision.actions[g0]
    out.append(FormulationPolicy("nominal", nominal, float(static.v[g0] @ mdp.start)))
    return out


def evaluate_policies(
    mdp: ParametricMDP, policies: list[FormulationPolicy], radii: list[float], tol: float = 1e-2
) -> list[dict[str, Any]]:
    """Every policy under the same tests: its exact static values ``J_g`` (worst and mean over the psi grid)
    and its exact worst case against the optimal TC adversary at each ``L`` (nature also picks psi_0)."""
    rows = []
    for p in policies:
        per_g = policy_value(mdp, p.actions) @ mdp.start
        row = {
            "policy": p.name,
            "observes psi": p.observes_psi,
            "own value": p.value,
            "static worst": float(per_g.min()),
            "static mean": float(per_g.mean()),
        }
        for L in radii:
            res = worst_case_oracle(mdp, Ball(L), p.actions, tol=tol)
            row[f"TC worst L={L:g}"] = start_value(mdp, res.v)
        rows.append(row)
    return rows


def plot_value_vs_L(ax: Any, rows: list[dict[str, Any]], optimum: dict[float, float], radii: list[float], title: str):
    """Each policy's exact TC worst case against L, with the TC optimum ``max_pi`` at each L (black)."""
    for r in rows:
        style = "-" if r["observes psi"] else "--"
        ax.plot(radii, [r[f"TC worst L={L:g}"] for L in radii], style, marker="o", ms=3, label=r["policy"])
    ax.plot(radii, [optimum[L] for L in radii], "k:", lw=2.5, label="TC optimum")
    ax.set_xlabel("L (adversary's radius, normalised L-inf)")
    ax.set_ylabel("worst-case value J")
    ax.set_title(title)


# --- 02: Lipschitz --------------------------------------------------------------------------------------------
def lipschitz_rows(models: dict[str, ParametricMDP], radii: list[float]) -> list[dict[str, Any]]:
    """``L_P(L)``, ``L_r(L)`` (exact on each model's grid) and Theorem 2's ``L'`` for each model and L."""
    rows = []
    for name, mdp in models.items():
        for L in radii:
            L_P, L_r = lipschitz_constants(mdp, Ball(L))
            rows.append(
                {
                    "model": name,
                    "gamma": mdp.gamma,
                    "L": L,
                    "L_P": L_P,
                    "L_r": L_r,
                    "L'": lipschitz_prime(mdp.gamma, L_P, L_r),
                    "J range": 1 / (1 - mdp.gamma),
                }
            )
    return rows


def theorem2_summary(label: str, check: Any, horizon_value: float) -> dict[str, Any]:
    """One row: does the bound hold, its tightness ``max_t drift/bound``, the ratio at ``t = 1``, and the first
    gap where the bound exceeds the range of J (``1/(1-gamma)``: beyond it the bound says nothing)."""
    vacuous = np.nonzero(check.bound >= horizon_value)[0]
    ratio = np.divide(check.drift, check.bound, out=np.zeros_like(check.drift), where=check.bound > 0)
    return {
        "sequence": label,
        "L'": check.L_prime,
        "holds": check.holds,
        "max ratio": check.tightness,
        "ratio t=1": float(ratio[0]),
        "ratio last t": float(ratio[-1]),
        "max drift": float(check.drift.max()),
        "vacuous from t": int(check.gaps[vacuous[0]]) if vacuous.size else None,
    }


# --- 03: information ------------------------------------------------------------------------------------------
def information_rows(
    mdp: ParametricMDP, radii: list[float], start_psi: str = "mean", tol: float = 1e-8, max_policies: int = 4096
) -> list[dict[str, Any]]:
    """Exact worst-case values under the optimal TC adversary of the best oracle (Theorem 1's fixed point), the
    best stacked and the best vanilla deterministic policies (brute force when small, else the heuristic of
    ``tcmdp.theory.policy_search``), with the psi-rect and static optima for reference, at each L. ``start_psi``:
    how psi_0 is drawn (``"mean"``: uniform on the grid, deep's reset; ``"worst"``: nature's choice)."""
    psi_rect = start_value(mdp, solve(PsiRect(mdp), tol=tol).v)
    static = start_value(mdp, solve(PerPsi(mdp), tol=tol).v, start_psi)
    rows = []
    for L in radii:
        ball = Ball(L)
        oracle = start_value(mdp, solve(TC(mdp, ball), tol=tol).v, start_psi)
        stacked = best_stacked_policy(mdp, ball, start_psi, max_policies=max_policies, tol=tol)
        vanilla = best_vanilla_policy(mdp, ball, start_psi, max_policies=max_policies, tol=tol)
        rows.append(
            {
                "L": L,
                "oracle": oracle,
                "stacked": stacked.value,
                "vanilla": vanilla.value,
                "psi-rect": psi_rect,
                "static": static,
                "oracle - vanilla": oracle - vanilla.value,
                "stacked search": stacked.method,
                "vanilla search": vanilla.method,
            }
        )
    return rows


# --- 04: theory against deep ----------------------------------------------------------------------------------
def to_gym_return(mdp: ParametricMDP, J: float, horizon: int | None = None) -> float:
    """A discretised-pendulum value (rewards ``r = 1 - c / c_max``) as a sum of gymnasium's reward ``-c``:
    ``-c = c_max (r - 1)``, so a discounted ``J`` is the return ``c_max (J - 1 / (1 - gamma))``, and an undiscounted
    sum ``J`` over ``horizon`` steps is the episode return ``c_max (J - horizon)`` (both always <= 0)."""
    from tcmdp.theory.models.pendulum import MAX_COST

    steps = 1.0 / (1.0 - mdp.gamma) if horizon is None else float(horizon)
    return float(MAX_COST * (J - steps))


def train_pendulum_agent(
    method: str,
    steps: int,
    out: Path,
    radius: float,
    seed: int = 0,
    learning_starts: int = 1000,
    progress: bool = False,
    radius_units: str = "normalized",
) -> Path:
    """Train ``method`` on Pendulum-v1 for ``steps`` env steps in ``out`` (reused when a finished run with the
    same config is there: ``done.json``). Returns the run directory. ``radius`` is in normalised units by default,
    the units of the theory side's ``Ball``, so that the run's L is the exact solvers' L."""
    from tcmdp.deep.agents import TD3Config
    from tcmdp.deep.train import TrainConfig, Trainer, prepare_run_dir
    from tcmdp.deep.train.rundir import is_done, mark_done

    cfg = TrainConfig(
        env="Pendulum-v1",
        method=method,
        steps=steps,
        seed=seed,
        radius=radius,
        radius_units=radius_units,
        checkpoint_every=steps,
        log_every=max(200, steps // 20),
        td3=TD3Config(learning_starts=min(learning_starts, steps // 2)),
    )
    if is_done(out, cfg):
        return out
    if Trainer(cfg, prepare_run_dir(out, cfg, overwrite=True), progress=progress).run() != "done":
        raise RuntimeError(f"training {method} in {out} was interrupted")
    mark_done(out, cfg)
    return out


def deep_tabular_policy(run_dir: Path, mdp: ParametricMDP) -> tuple[np.ndarray, str]:
    """A trained agent's deterministic actor as a tabular policy on the pendulum grid (``tcmdp.theory.tabular_policy``,
    torque split between the two nearest grid torques); returns ``(pi, variant)``."""
    from tcmdp.deep.train import load_agent

    agent, _ = load_agent(run_dir)
    return agent_tabular_policy(agent, mdp, str(run_dir)), agent.method.variant


def agent_tabular_policy(agent: Any, mdp: ParametricMDP, name: str = "the agent") -> np.ndarray:
    """A loaded deep agent's deterministic actor as a tabular policy on the pendulum grid (``(S, A)`` for a vanilla
    agent, ``(G, S, A)`` for an oracle one); a stacked agent, whose policy needs the previous step, is refused."""
    from tcmdp.deep.evaluation.policy import rowwise_policy
    from tcmdp.theory import tabular_policy

    variant = agent.method.variant
    if variant == "stacked":
        raise ValueError(f"a stacked agent has no tabular policy on (s, psi): {name}")
    return tabular_policy(mdp, rowwise_policy(agent.core.actor), oracle=variant == "oracle")


def deep_against_theory(mdp: ParametricMDP, policies: dict[str, np.ndarray], L: float, tol: float = 1e-2):
    """Each tabular policy's exact static values and exact worst case against the optimal TC adversary at L,
    next to the exact TC optimum at L (rows in both units: model value J and gymnasium discounted return)."""
    opt = solve(TC(mdp, Ball(L)), tol=tol)
    rows = [_theory_row(mdp, "exact TC optimum (oracle)", start_value(mdp, opt.v), opt.v, None)]
    pr = solve(PsiRect(mdp), tol=tol)
    policies = {"exact psi-rect policy (vanilla)": pr.decision[0], **policies}
    for name, pi in policies.items():
        res = worst_case_oracle(mdp, Ball(L), pi, tol=tol)
        rows.append(_theory_row(mdp, name, start_value(mdp, res.v), res.v, policy_value(mdp, pi) @ mdp.start))
    return rows, opt


def _theory_row(mdp: ParametricMDP, name: str, worst: float, v: np.ndarray, static: np.ndarray | None):
    row = {
        "agent": name,
        "TC worst J": worst,
        "TC worst (gym)": to_gym_return(mdp, worst),
        "TC mean-psi0 J": start_value(mdp, v, "mean"),
    }
    if static is not None:
        row |= {"static worst J": float(static.min()), "static mean J": float(static.mean())}
    return row


def extremal_sequence(gamma: float, L_P: float, L_r: float, horizon: int):
    """A two-state sequence built to push Theorem 2's bound: from the start state (reward ``1 - t L_r``) the
    chance of falling for ever into a zero-reward absorbing state grows by ``L_P / 2`` per step, so each step
    moves that kernel row by exactly ``L_P`` in L1 and the reward by exactly ``L_r``."""
    from tcmdp.theory import MDPSequence

    t = np.arange(horizon + 1)
    fall = np.minimum(1.0, t * L_P / 2)
    kernels = np.zeros((horizon + 1, 2, 1, 2))
    kernels[:, 0, 0, 0], kernels[:, 0, 0, 1], kernels[:, 1, 0, 1] = 1 - fall, fall, 1.0
    rewards = np.zeros((horizon + 1, 2, 1))
    rewards[:, 0, 0] = np.clip(1.0 - t * L_r, 0.0, 1.0)
    return MDPSequence(kernels, rewards, gamma, np.array([1.0, 0.0]), L_P, L_r)


def rollout_theory_adversary(
    mdp: ParametricMDP,
    act: Any,
    nature: np.ndarray | None,
    L: float,
    variant: str,
    episodes: int,
    seed: int = 0,
) -> np.ndarray:
    """Undiscounted Pendulum-v1 returns (200 steps) of ``act(obs, g) -> torque`` when psi is driven by the exact
    worst-case adversary of the theory solution: at each step the continuous state is mapped to its nearest grid
    state ``s``, the torque to its nearest grid torque ``a``, and nature moves psi from grid point ``g`` to
    ``nature[g, s, a]`` (a move within ``B(0, L)``, played through deep's TC nature). ``nature=None``: psi stays
    at psi_0. psi_0 is drawn uniformly from the grid (one per episode, seeded)."""
    from tcmdp.deep.envs import make_env

    grid = mdp.info["grid"]
    ball = Ball(L) if L > 0 else Ball(1.0)  # L = 0: nature never moves (x = 0)
    env = make_env("Pendulum-v1", nature="tc", variant=variant, ball=ball)
    u = mdp.space.normalize(mdp.points)
    n_torque = len(grid.torque)
    rng = np.random.default_rng(seed)
    returns = np.zeros(episodes)
    for ep in range(episodes):
        g = int(rng.integers(mdp.G))
        obs, _ = env.reset(seed=int(rng.integers(2**31)), options={"psi": mdp.points[g]})
        done = False
        while not done:
            torque = np.clip(np.asarray(act(obs, g), dtype=np.float32).reshape(1), -2.0, 2.0)
            x = np.zeros(mdp.space.d, dtype=np.float32)
            if nature is not None:
                s = int(grid.state_index(np.arctan2(obs[1], obs[0]), obs[2]))
                a = int(np.rint((torque[0] + 2.0) / 4.0 * (n_torque - 1)))
                g_next = int(nature[g, s, a] if nature.ndim == 3 else nature[g, s])
                x = ((u[g_next] - u[g]) / ball.radius).astype(np.float32)
                g = g_next
            obs, r, terminated, truncated, _ = env.step((torque, x))
            returns[ep] += r
            done = terminated or truncated
    env.close()
    return returns
