"""A deep agent as a tabular policy of the discretised pendulum, and its values there.

The discretised pendulum (:func:`tcmdp.theory.make_pendulum`) has exactly Pendulum-v1's dynamics with psi =
(mass, length) over the Psi of :mod:`tcmdp.deep.envs`. A trained agent's deterministic actor, read on its grid
(:func:`agent_tabular_policy`), is a policy the exact solvers evaluate: its static values over the psi grid and
its worst case against the optimal TC adversary (:func:`deep_against_theory`). :func:`to_gym_return` converts
the model's values to gymnasium returns.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tcmdp import Ball
from tcmdp.theory.formulations import TC, PsiRect
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.solvers import policy_value, solve
from tcmdp.theory.worst_case import start_value, worst_case_oracle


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
    from tcmdp.deep.train import TrainConfig
    from tcmdp.deep.train.api import train_run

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
    # A run of another config there (an earlier notebook size, say) is replaced; one of this config is reused.
    done = train_run(cfg, out, "auto", overwrite=True, progress=progress)
    if done.status == "interrupted":
        raise RuntimeError(f"training {method} in {out} was interrupted")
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
