"""How conservative each robust formulation is: its optimal policy, then every policy under the same tests.

:func:`formulation_policies` solves each formulation (sa-rect L1 with the covering budget, psi-rect, TC(L),
static and the nominal psi's optimum) for its optimal deterministic policy; :func:`evaluate_policies` puts every
one of them through the same exact tests: its static values over the psi grid and its worst case against the
optimal TC adversary at each L. Values are start values ``J = sum_s mu(s) v(s, psi_0)``
(:func:`tcmdp.theory.start_value`: nature also picks psi_0 unless said otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tcmdp import Ball
from tcmdp.theory.formulations import TC, PerPsi, PsiRect, SaRect, covering_l1_budget
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.solvers import policy_value, solve
from tcmdp.theory.worst_case import start_value, worst_case_oracle


@dataclass
class FormulationPolicy:
    """The optimal deterministic policy of one formulation, with the formulation's own value.

    ``actions`` is ``(S,)`` (vanilla: the formulation's value does not depend on psi) or ``(G, S)`` (oracle: it
    observes psi).

    Attributes
    ----------
    name : str
        The formulation: ``"sa-rect L1"``, ``"psi-rect"``, ``"TC L=..."``, ``"static"`` or ``"nominal"``.
    actions : ndarray of int, shape ``(S,)`` or ``(G, S)``
        The policy's action per state (vanilla) or per grid point and state (oracle).
    value : float
        The formulation's own optimal start value ``J`` (:func:`tcmdp.theory.start_value`).
    L : float, optional
        The TC radius the policy is optimal for (``0.0`` for static, ``= TC(0)``); ``None`` for the others.
    """

    name: str
    actions: np.ndarray
    value: float
    L: float | None = None

    @property
    def observes_psi(self) -> bool:
        """Whether the policy is an oracle ``pi(g, s)`` (``actions`` of shape ``(G, S)``) rather than vanilla."""
        return self.actions.ndim == 2


def formulation_policies(mdp: ParametricMDP, radii: list[float], tol: float = 1e-2) -> list[FormulationPolicy]:
    """Optimal deterministic policies of the robust formulations, each with its own value.

    sa-rect L1 (the covering budget: its set holds every ``P_psi``), psi-rect, TC(L) for each ``L > 0`` in
    ``radii``, static (the per-psi optimum, ``= TC(0)``) and the nominal-psi optimum, in that order. Each value is
    the start value ``J = min_g sum_s mu(s) v[g, s]`` (``mu . v`` for a value independent of psi: nature also
    picks psi_0) of the formulation's optimal value, except the nominal policy's: ``mu . v_{g_nom}``, its value at
    the nominal psi.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    radii : list of float
        The TC radii ``L``; those ``<= 0`` are skipped (static stands for ``TC(0)``).
    tol : float
        Guaranteed sup-norm error of each solve.

    Returns
    -------
    list of FormulationPolicy
        One per formulation: vanilla for sa-rect L1, psi-rect and nominal, oracle for TC and static.
    """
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
    """Every policy under the same tests: its exact static values and its exact worst case at each ``L``.

    The static values are ``J_g = mu . v^pi_g`` with psi fixed at each grid point all episode
    (:func:`tcmdp.theory.solvers.policy_value`), their worst and mean over the grid; the worst case is the start
    value ``J = min_g mu . v^pi_B[g]`` against the optimal TC adversary of ``Ball(L)``
    (:func:`tcmdp.theory.worst_case.worst_case_oracle`; nature also picks psi_0).

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    policies : list of FormulationPolicy
        The policies, as :func:`formulation_policies` returns them.
    radii : list of float
        The adversary's radii ``L``.
    tol : float
        Guaranteed sup-norm error of each worst-case solve.

    Returns
    -------
    list of dict
        One row per policy: ``"policy"`` (its name), ``"observes psi"``, ``"own value"``, ``"static worst"``,
        ``"static mean"`` and ``"TC worst L=<L>"`` for each radius.
    """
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


def plot_value_vs_L(
    ax: Any, rows: list[dict[str, Any]], optimum: dict[float, float], radii: list[float], title: str
) -> None:
    """Each policy's exact TC worst case against L, with the TC optimum ``max_pi`` at each L (black).

    Oracle policies (those that observe psi) are drawn solid, vanilla ones dashed, the optimum dotted; the lines
    carry labels for a legend, which is left to the caller.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axes to draw on.
    rows : list of dict
        :func:`evaluate_policies`' rows, evaluated at every radius of ``radii``.
    optimum : dict of float to float
        The TC optimum's start value at each radius.
    radii : list of float
        The radii ``L`` on the x axis.
    title : str
        The axes' title.
    """
    for r in rows:
        style = "-" if r["observes psi"] else "--"
        ax.plot(radii, [r[f"TC worst L={L:g}"] for L in radii], style, marker="o", ms=3, label=r["policy"])
    ax.plot(radii, [optimum[L] for L in radii], "k:", lw=2.5, label="TC optimum")
    ax.set_xlabel("L (adversary's radius, normalised L-inf)")
    ax.set_ylabel("worst-case value J")
    ax.set_title(title)
