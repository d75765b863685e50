"""Analysis code behind ``notebooks/05_ensembles.ipynb``: distributions over thousands of random models.

Every value is exact to ``tol`` (:func:`tcmdp.theory.batched.solve_batch`, safeguarded modified policy iteration
with the theory's stopping rule) and is a start value ``J = min_g mu . v[g]`` (nature also picks psi_0, as
:func:`tcmdp.theory.start_value` with ``"worst"``). An ordering "fails" on a model only where it is violated by more
than ``2 tol``, the most two answers within ``tol`` of theirs can differ by rounding of the solve alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tcmdp import Ball
from tcmdp.theory.batched import ModelBatch, robust_theorem2_batch, solve_batch, start_values

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def conservatism(batch: ModelBatch, radii: list[float], tol: float) -> dict[str, np.ndarray]:
    """Start values of psi-rect, TC at each radius and static on every model.

    Returns
    -------
    dict
        ``"psi-rect"`` and ``"static"`` of shape ``(B,)``, ``"tc"`` of shape ``(len(radii), B)``.
    """
    J = {f: start_values(batch, solve_batch(batch, f, tol=tol).v) for f in ("psi-rect", "static")}
    J["tc"] = np.stack([start_values(batch, solve_batch(batch, "tc", tol=tol, ball=Ball(L)).v) for L in radii])
    return J


def gap_fraction(J: dict[str, np.ndarray], tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Where TC(L) sits between psi-rect (0) and static (1): ``(J_TC - J_psi) / (J_static - J_psi)``.

    Returns
    -------
    tuple of ndarray
        The fractions ``(len(radii), B')`` over the models whose static and psi-rect values differ by more than
        ``1000 tol`` (so that each fraction is exact to ``2e-3``; on the others all formulations nearly agree), and
        the mask of those models.
    """
    spread = J["static"] - J["psi-rect"]
    keep = spread > 1000 * tol
    return (J["tc"][:, keep] - J["psi-rect"][keep]) / spread[keep], keep


def conservatism_rows(name: str, J: dict[str, np.ndarray], radii: list[float], tol: float) -> list[dict[str, Any]]:
    """One table row per radius: the gap fraction's quantiles and how often each claimed ordering fails."""
    frac, keep = gap_fraction(J, tol)
    rows = []
    for i, L in enumerate(radii):
        tc = J["tc"][i]
        row = {"ensemble": name, "L": L, "models": len(tc), "spread models": int(keep.sum())}
        row |= {f"q{int(q * 100)}": float(np.quantile(frac[i], q)) if frac.shape[1] else 0.0 for q in QUANTILES}
        row["psi-rect > TC"] = int(np.sum(J["psi-rect"] > tc + 2 * tol))
        row["TC > static"] = int(np.sum(tc > J["static"] + 2 * tol))
        row["TC rises with L"] = int(np.sum(tc > J["tc"][i - 1] + 2 * tol)) if i else 0
        rows.append(row)
    return rows


def l1_excess(batch: ModelBatch, tol: float) -> np.ndarray:
    """``J_sa-rect L1 - J_psi-rect`` per model, the L1 set at its covering budget (contains every ``P_g``)."""
    sa = start_values(batch, solve_batch(batch, "sa-rect l1", tol=tol).v)
    return sa - start_values(batch, solve_batch(batch, "psi-rect", tol=tol).v)


def l1_row(name: str, excess: np.ndarray, batch: ModelBatch, tol: float) -> dict[str, Any]:
    """How often and by how much sa-rect L1 (covering) exceeds psi-rect, also relative to ``1 / (1 - gamma)``."""
    over = excess > 2 * tol
    relative = excess * (1 - batch.gamma)
    return {
        "ensemble": name,
        "models": len(excess),
        "exceeds": int(over.sum()),
        "share": float(over.mean()),
        "median excess (exceeding)": float(np.median(excess[over])) if over.any() else 0.0,
        "max excess": float(excess.max()),
        "max excess x (1 - gamma)": float(relative.max()),
    }


def nominal_policies(batch: ModelBatch, tol: float) -> np.ndarray:
    """Each model's optimal deterministic policy at its nominal grid point, shape ``(B, S)``."""
    actions = solve_batch(batch, "nominal", tol=tol).actions
    return actions[np.arange(len(batch)), batch.nominal_index()]


def theorem2(batch: ModelBatch, radii: list[float], horizon: int, tol: float) -> dict[float, Any]:
    """Theorem 2's robust check of each model's nominal policy at every radius (``BatchTheorem2`` per radius)."""
    pi = nominal_policies(batch, tol)
    return {L: robust_theorem2_batch(batch, Ball(L), pi, horizon) for L in radii}


def reward_share(check: Any, gamma: np.ndarray) -> np.ndarray:
    """The rewards' part of ``L'``: ``(L_r / (1 - gamma)) / L'`` (0 where ``L' = 0``)."""
    out = np.zeros_like(check.L_prime)
    np.divide(check.L_r / (1 - gamma), check.L_prime, out=out, where=check.L_prime > 0)
    return out


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of two samples (0 where either is constant)."""
    rx, ry = (np.argsort(np.argsort(a)).astype(float) for a in (x, y))
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


def theorem2_row(name: str, L: float, check: Any, gamma: np.ndarray) -> dict[str, Any]:
    """The tightness ratio's distribution at one radius, and where the bound comes close to being attained."""
    t = check.tightness
    share = reward_share(check, gamma)
    tight = t > 0.5
    row = {"ensemble": name, "L": L, "models": len(t), "holds": float(check.holds.mean())}
    row |= {f"q{int(q * 100)}": float(np.quantile(t, q)) for q in QUANTILES}
    row |= {
        "max": float(t.max()),
        "ratio > 0.5": int(tight.sum()),
        "reward share (ratio > 0.5)": float(np.median(share[tight])) if tight.any() else 0.0,
        "reward share (all)": float(np.median(share)),
        "rank corr (share, ratio)": rank_correlation(share, t),
        "tightest at t=1": float(np.mean(check.tightest_gap == 1)),
    }
    return row
