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

    Each is ``J[b] = min_g mu_b . v[b, g]`` (:func:`tcmdp.theory.batched.start_values`: nature also picks psi_0) of
    the formulation's value, solved by :func:`tcmdp.theory.batched.solve_batch` to ``tol``.

    Parameters
    ----------
    batch : ModelBatch
        The ``B`` models.
    radii : list of float
        The TC adversary's radii ``L`` (one ``Ball(L)`` each).
    tol : float
        Guaranteed sup-norm error of each solve.

    Returns
    -------
    dict of str to ndarray
        ``"psi-rect"`` and ``"static"`` of shape ``(B,)``, ``"tc"`` of shape ``(len(radii), B)``.
    """
    J = {f: start_values(batch, solve_batch(batch, f, tol=tol).v) for f in ("psi-rect", "static")}
    J["tc"] = np.stack([start_values(batch, solve_batch(batch, "tc", tol=tol, ball=Ball(L)).v) for L in radii])
    return J


def gap_fraction(J: dict[str, np.ndarray], tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Where TC(L) sits between psi-rect (0) and static (1): ``(J_TC - J_psi) / (J_static - J_psi)``.

    Parameters
    ----------
    J : dict of str to ndarray
        Start values as :func:`conservatism` returns them: ``"psi-rect"`` and ``"static"`` of shape ``(B,)``,
        ``"tc"`` of shape ``(len(radii), B)``.
    tol : float
        The solves' tolerance; the models kept are those with ``J_static - J_psi > 1000 tol``.

    Returns
    -------
    tuple of ndarray
        The fractions ``(len(radii), B')`` over the models whose static and psi-rect values differ by more than
        ``1000 tol`` (so that each fraction is exact to ``2e-3``; on the others all formulations nearly agree), and
        the boolean mask ``(B,)`` of those models.
    """
    spread = J["static"] - J["psi-rect"]
    keep = spread > 1000 * tol
    return (J["tc"][:, keep] - J["psi-rect"][keep]) / spread[keep], keep


def conservatism_rows(name: str, J: dict[str, np.ndarray], radii: list[float], tol: float) -> list[dict[str, Any]]:
    """One table row per radius: the gap fraction's quantiles and how often each claimed ordering fails.

    The gap fraction is :func:`gap_fraction`'s ``(J_TC - J_psi) / (J_static - J_psi)``; an ordering fails on a
    model where it is violated by more than ``2 tol``: ``J_psi > J_TC(L)``, ``J_TC(L) > J_static``, or
    ``J_TC(L) > J_TC(L_prev)`` (TC's value rising with the radius, against the previous entry of ``radii``).

    Parameters
    ----------
    name : str
        The ensemble's name, the rows' ``"ensemble"``.
    J : dict of str to ndarray
        Start values as :func:`conservatism` returns them.
    radii : list of float
        The radii ``J["tc"]`` was solved at, in its order (ascending, for ``"TC rises with L"`` to mean what it
        says).
    tol : float
        The solves' tolerance.

    Returns
    -------
    list of dict
        One row per radius: ``"ensemble"``, ``"L"``, ``"models"`` (``B``), ``"spread models"`` (the models
        :func:`gap_fraction` keeps), the fraction's quantiles ``"q5"`` .. ``"q95"`` over those models (0 when
        there are none), and the failure counts ``"psi-rect > TC"``, ``"TC > static"`` and ``"TC rises with L"``
        (0 at the first radius).
    """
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
    """``J_sa-rect L1 - J_psi-rect`` per model, the L1 set at its covering budget (contains every ``P_g``).

    Parameters
    ----------
    batch : ModelBatch
        The ``B`` models.
    tol : float
        Guaranteed sup-norm error of each solve.

    Returns
    -------
    ndarray, shape ``(B,)``
        The excess of the sa-rectangular L1 start value over the psi-rectangular one.
    """
    sa = start_values(batch, solve_batch(batch, "sa-rect l1", tol=tol).v)
    return sa - start_values(batch, solve_batch(batch, "psi-rect", tol=tol).v)


def l1_row(name: str, excess: np.ndarray, batch: ModelBatch, tol: float) -> dict[str, Any]:
    """How often and by how much sa-rect L1 (covering) exceeds psi-rect, also relative to ``1 / (1 - gamma)``.

    A model counts as exceeding where its excess is above ``2 tol``; the relative excess is
    ``excess * (1 - gamma)``, the excess as a share of the range ``1 / (1 - gamma)`` of the values.

    Parameters
    ----------
    name : str
        The ensemble's name, the row's ``"ensemble"``.
    excess : ndarray, shape ``(B,)``
        :func:`l1_excess` of ``batch``.
    batch : ModelBatch
        The models (their discount factors).
    tol : float
        The solves' tolerance.

    Returns
    -------
    dict
        ``"ensemble"``, ``"models"``, ``"exceeds"`` (count), ``"share"`` (fraction of the models), ``"median excess
        (exceeding)"`` (over the exceeding models, 0 if none), ``"max excess"`` and ``"max excess x (1 - gamma)"``.
    """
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
    """Each model's optimal deterministic policy at its nominal grid point, shape ``(B, S)``.

    The greedy actions of the per-psi (``"nominal"``) solve at ``g_nom`` (:meth:`ModelBatch.nominal_index`).

    Parameters
    ----------
    batch : ModelBatch
        The ``B`` models.
    tol : float
        Guaranteed sup-norm error of the solve.

    Returns
    -------
    ndarray of int, shape ``(B, S)``
        The actions ``pi_b(s)``.
    """
    actions = solve_batch(batch, "nominal", tol=tol).actions
    return actions[np.arange(len(batch)), batch.nominal_index()]


def theorem2(batch: ModelBatch, radii: list[float], horizon: int, tol: float) -> dict[float, Any]:
    """Theorem 2's robust check of each model's nominal policy at every radius (``BatchTheorem2`` per radius).

    Each model's policy is the one :func:`nominal_policies` returns; the check is
    ``|J^R(pi, t0) - J^R(pi, t0 + t)| <= L' t``, ``L' = gamma / (1 - gamma)^2 L_P + L_r / (1 - gamma)``
    (:func:`tcmdp.theory.batched.robust_theorem2_batch`).

    Parameters
    ----------
    batch : ModelBatch
        The ``B`` models; their rewards must lie in [0, 1].
    radii : list of float
        Nature's one-step reaches ``L`` (one ``Ball(L)`` each).
    horizon : int
        The largest gap ``T``.
    tol : float
        Guaranteed sup-norm error of the solve for the nominal policies.

    Returns
    -------
    dict of float to BatchTheorem2
        The check of every model, per radius.
    """
    pi = nominal_policies(batch, tol)
    return {L: robust_theorem2_batch(batch, Ball(L), pi, horizon) for L in radii}


def reward_share(check: Any, gamma: np.ndarray) -> np.ndarray:
    """The rewards' part of ``L'``: ``(L_r / (1 - gamma)) / L'`` (0 where ``L' = 0``).

    Parameters
    ----------
    check : BatchTheorem2
        Theorem 2's check of ``B`` models (its ``L_r`` and ``L_prime``).
    gamma : ndarray, shape ``(B,)``
        The models' discount factors.

    Returns
    -------
    ndarray, shape ``(B,)``
        The share of ``L'`` due to the rewards, in ``[0, 1]``.
    """
    out = np.zeros_like(check.L_prime)
    np.divide(check.L_r / (1 - gamma), check.L_prime, out=out, where=check.L_prime > 0)
    return out


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of two samples (0 where either is constant).

    The Pearson correlation of the ranks (ties ranked in order of appearance, not averaged).

    Parameters
    ----------
    x, y : ndarray, shape ``(n,)``
        The paired samples.

    Returns
    -------
    float
        The correlation, in ``[-1, 1]``.
    """
    rx, ry = (np.argsort(np.argsort(a)).astype(float) for a in (x, y))
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


def theorem2_row(name: str, L: float, check: Any, gamma: np.ndarray) -> dict[str, Any]:
    """The tightness ratio's distribution at one radius, and where the bound comes close to being attained.

    The tightness ratio of a model is ``max_t drift / (L' t)`` (:attr:`BatchTheorem2.tightness`); the bound comes
    close where it exceeds 0.5. Alongside: the rewards' share of ``L'`` (:func:`reward_share`) and its rank
    correlation with the ratio.

    Parameters
    ----------
    name : str
        The ensemble's name, the row's ``"ensemble"``.
    L : float
        The radius ``check`` was made at.
    check : BatchTheorem2
        Theorem 2's check of ``B`` models at ``L``.
    gamma : ndarray, shape ``(B,)``
        The models' discount factors.

    Returns
    -------
    dict
        ``"ensemble"``, ``"L"``, ``"models"``, ``"holds"`` (the share of models where the bound holds), the
        ratio's quantiles ``"q5"`` .. ``"q95"`` and ``"max"``, ``"ratio > 0.5"`` (count), the median reward share
        over those models (``"reward share (ratio > 0.5)"``, 0 if none) and over all (``"reward share (all)"``),
        ``"rank corr (share, ratio)"`` and ``"tightest at t=1"`` (the share of models whose tightest gap is 1).
    """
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
