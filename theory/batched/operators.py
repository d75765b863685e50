"""The exact backups and a safeguarded solve of :mod:`tcmdp.theory`, in jax, over a :class:`ModelBatch`.

Each backup is written for one model and mapped over the batch with ``jax.vmap``; every call runs in float64
(``jax.enable_x64`` around the call only, so a caller's own jax code keeps its precision). The equations are those
of :mod:`tcmdp.theory.operators`, from the one-step backup ``W[g, s, a] = r[g, s, a] + gamma (P_g v_g)[s, a]``:

- ``"nominal"``, every psi: ``(T v)[g, s] = max_a W[g, s, a]``;
- ``"psi-rect"``: ``(T v)[s] = max_a min_g W[g, s, a]``, ``v`` independent of psi;
- ``"tc"``, the time-constrained operator on ``(g, s)`` (Theorem 1 of "Time-Constrained Robust MDPs",
  arXiv:2406.08395; nature sees the action): ``(T v)[g, s] = max_a min_{g' in N(g)} W[g', s, a]``, the min a
  min-filter over the neighbour table of :func:`neighbour_table`;
- ``"sa-rect l1"``, the L1 ball of a budget per ``(s, a)`` around the nominal grid point's kernel, with its
  rewards: ``(T v)[s] = max_a r_nom[s, a] + gamma min_{||p - P_nom(.|s,a)||_1 <= budget} p . v`` (the sort-based
  inner solution of :func:`tcmdp.theory.inner.l1_worst`);
- ``"static"``: nature fixes psi for the whole episode; its values are the nominal ones at every psi, and its
  start value is their worst, ``min_g mu . v[g]`` (:func:`start_values`), as :class:`tcmdp.theory.PerPsi` with
  :func:`tcmdp.theory.start_value` (a solve only: its backup is the nominal one).

:func:`solve_batch` is :func:`tcmdp.theory.solvers.safeguarded_mpi` for every model at once: from
:func:`tcmdp.theory.solvers.stopping.lower_start`, sweeps of the chain frozen at each backup's decisions propose
the next iterate and the safeguard keeps it or takes the value-iteration step, until value iteration's rule
``gamma / (1 - gamma) ||T v - v||_inf <= tol`` guarantees ``||T v - v*||_inf <= tol`` (the contraction of
Theorem 1), each model stopping at its own iteration inside one ``lax.while_loop``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from tcmdp import Ball
from tcmdp.theory.batched.ensembles import ModelBatch
from tcmdp.theory.neighbourhood import PsiNeighbourhood
from tcmdp.theory.solvers.mpi import MPIConfig
from tcmdp.theory.solvers.safeguard import SLACK
from tcmdp.theory.solvers.stopping import TOL_ULPS

FORMULATIONS = ("nominal", "psi-rect", "tc", "sa-rect l1", "static")


def neighbour_table(batch: ModelBatch, ball: Ball) -> np.ndarray:
    """``table[j, g]``: the j-th member of ``N(g) = {g' : ||psi_g' - psi_g|| <= L}`` on the batch's grid.

    The table of :class:`tcmdp.theory.neighbourhood.PsiNeighbourhood` (``shifted``): ``min_j w[table[j]]`` is its
    erosion. A ball in normalised units has the same neighbourhoods on every model's grid; one in raw units only
    when every model has the same box.

    Parameters
    ----------
    batch : ModelBatch
        The models.
    ball : Ball
        Nature's one-step reach ``B(0, L)``.

    Returns
    -------
    ndarray of int, shape ``(J, G)``
        The neighbour table.
    """
    if ball.units != "normalized" and not (np.all(batch.low == batch.low[0]) and np.all(batch.high == batch.high[0])):
        raise ValueError(f"ball.units must be 'normalized' for models on different boxes Psi, got {ball.units!r}")
    return np.asarray(PsiNeighbourhood(batch.model(0), ball).shifted)


# ----- one model's backups (vmapped below) ----------------------------------------------------------------------
def q_values(P: jnp.ndarray, r: jnp.ndarray, gamma: jnp.ndarray, v: jnp.ndarray) -> jnp.ndarray:
    """``W[g, s, a] = r[g, s, a] + gamma sum_s' P_g(s' | s, a) v[g, s']`` of one model (``v`` of shape (S,): every g).

    Parameters
    ----------
    P : jax array, shape ``(G, S, A, S)``
        The kernel.
    r : jax array, shape ``(G, S, A)``
        The rewards.
    gamma : jax array, shape ``()``
        The discount.
    v : jax array, shape ``(G, S)`` or ``(S,)``
        The value.

    Returns
    -------
    jax array, shape ``(G, S, A)``
        ``W``.
    """
    if v.ndim == 1:
        return r + jnp.einsum("gsat,t->gsa", P, gamma * v)
    return r + jnp.einsum("gsat,gt->gsa", P, gamma * v)


def l1_minimiser(p0: jnp.ndarray, v: jnp.ndarray, budget: jnp.ndarray) -> jnp.ndarray:
    """The minimiser of ``min { p . v : p in simplex, ||p - p0||_1 <= budget }`` for rows ``p0[..., s']`` (dense form
    of ``l1_worst``).

    Moves ``eps = min(budget / 2, 1 - p0[i*])`` of mass onto ``i* = argmin v``, taking it from the largest ``v``
    first.

    Parameters
    ----------
    p0 : jax array, shape ``(..., S)``
        Nominal rows.
    v : jax array, shape ``(S,)``
        The value.
    budget : jax array, shape ``(...)``
        L1 budgets, ``>= 0``.

    Returns
    -------
    jax array, shape ``(..., S)``
        The minimising rows ``p`` (the minima are ``p . v``).
    """
    i_star = jnp.argmin(v)
    order = jnp.argsort(-v, stable=True)
    p_sorted = p0[..., order]
    eps = jnp.minimum(budget / 2.0, 1.0 - p0[..., i_star])
    before = jnp.cumsum(p_sorted, axis=-1) - p_sorted
    removed = jnp.clip(eps[..., None] - before, 0.0, p_sorted)
    return (p0 - removed[..., jnp.argsort(order)]).at[..., i_star].add(eps)


def _linearised(kind: str, m: dict, table: jnp.ndarray, v: jnp.ndarray) -> tuple:
    """One model's backup of ``kind`` (module docstring) with its decisions, as the frozen chain they make.

    ``m`` holds the model's arrays. Returns ``(T v, a, r_d, P_d, src)``: the greedy actions ``a`` (the first among
    ties, as numpy's) and, with nature's choice frozen too, ``(T^d u)[i] = r_d[i] + gamma P_d[i] . u[src[i]]`` for
    every entry ``i`` of the value (``u`` seen as ``(G, S)``, one row for the values independent of psi), so that
    ``T^d v = T v``.
    """
    if kind == "sa-rect l1":
        p = l1_minimiser(m["P0"], v, m["budget"])  # (S, A, S)
        w = m["r0"] + m["gamma"] * (p @ v)
        a = jnp.argmax(w, axis=-1)
        s = jnp.arange(v.shape[0])
        return w[s, a], a, m["r0"][s, a], p[s, a], jnp.zeros_like(a)
    w = q_values(m["P"], m["r"], m["gamma"], v)  # (G, S, A)
    G, S, _ = w.shape
    if kind == "psi-rect":
        w_min, at = jnp.min(w, axis=0), jnp.argmin(w, axis=0)  # nature's psi per (s, a)
    elif kind == "tc":
        wt = w[table]  # (J, G, S, A)
        w_min, at = jnp.min(wt, axis=0), table[jnp.argmin(wt, axis=0), jnp.arange(G)[:, None, None]]
    else:
        w_min, at = w, jnp.broadcast_to(jnp.arange(G)[:, None, None], w.shape)
    a = jnp.argmax(w_min, axis=-1)
    tv = jnp.max(w_min, axis=-1)
    # kept out of the gathers' fusions below, where XLA may recompute the argmin and argmax per gathered element
    a, g = lax.optimization_barrier((a, jnp.take_along_axis(at, a[..., None], axis=-1)[..., 0]))
    s = jnp.arange(S)
    r_d, P_d = m["r"][g, s, a], m["P"][g, s, a]
    return tv, a, r_d, P_d, g if v.ndim == 2 else jnp.zeros_like(g)


_MPI = MPIConfig()


def _cap(gamma: jnp.ndarray, tol: jnp.ndarray, residual: jnp.ndarray) -> jnp.ndarray:
    """:func:`tcmdp.theory.solvers.stopping.iteration_cap` at the safeguard's rate ``gamma + 2 SLACK (1 - gamma)``,
    in jax (inside the loop, from the first backup's residual)."""
    rate = gamma + 2 * SLACK * (1.0 - gamma)
    need = jnp.where(gamma == 0, jnp.inf, tol * (1.0 - gamma) / jnp.where(gamma == 0, 1.0, gamma))
    start = (1.0 + gamma) * residual / (1.0 - gamma)
    return jnp.where(start <= need, 10, 2 * jnp.ceil(jnp.log(need / start) / jnp.log(rate)).astype(int) + 10)


def _min_max(x: tuple, y: tuple) -> tuple:
    """The reducer of ``(min, max)`` pairs (one pass over an array for both)."""
    return jnp.minimum(x[0], y[0]), jnp.maximum(x[1], y[1])


def _mpi(linearised, gamma: jnp.ndarray, v: jnp.ndarray, tol: jnp.ndarray) -> tuple:
    """One model's safeguarded modified policy iteration (:func:`tcmdp.theory.solvers.safeguarded_mpi`), from ``v``.

    Each outer iteration freezes the decisions of ``T v`` (``linearised``, :func:`_linearised`), sweeps the frozen
    chain ``u <- T^d u`` from ``u = T v`` in pairs, up to ``m`` sweeps rounded up to even (gathers and dot
    products, no max or min), shifts the result by ``gamma / (1 - gamma)`` times the midpoint of the last sweep's
    change ``d`` (the centre of MacQueen's bounds ``u + gamma / (1 - gamma) [min d, max d]`` on the chain's fixed
    point: the sweeps shrink ``d``'s spread fast but its mean only by gamma per sweep, so they stop once
    ``max d - min d <= inner_rtol ||T v - v||`` after a pair; one test per pair halves the loop's tests), backs
    up ``u`` and keeps it only under the safeguard of :func:`tcmdp.theory.solvers.safeguard.safeguarded` (monotone
    test with its slack while every step passed it, else ``||T u - u|| <= gamma ||T v - v||``); a rejected
    candidate makes the next iteration the value-iteration step ``v <- T v``. ``m`` starts at ``start_inner``,
    doubles after an acceptance up to ``max_inner`` and is divided by ``shrink`` after a rejection, as in
    :class:`tcmdp.theory.solvers.MPIConfig`'s defaults. It stops by value iteration's rule,
    ``gamma / (1 - gamma) ||T v - v||_inf <= tol``, or at :func:`_cap` outer iterations from the first residual.

    Returns ``(T v, ||T v - v||_inf, outer iterations, backups, sweeps, the greedy actions of the backup T v)``.
    """
    factor = gamma / (1.0 - gamma)

    def sweeps(u, lin, count, rtol):
        _, _, r_d, P_d, src = lin
        # successors on the second axis: the sum over them runs along rows, vectorised over the entries
        P_t = jnp.swapaxes(P_d, -1, -2)

        def sweep(x):
            return r_d + gamma * jnp.sum(P_t * jnp.swapaxes(x.reshape(-1, x.shape[-1])[src], -1, -2), axis=-2)

        def body(c):  # two sweeps, then the spread of the last one's change (one loop test per two sweeps)
            half = sweep(c[1])
            nxt = sweep(half)
            lo, hi = lax.reduce((nxt - half,) * 2, (jnp.inf, -jnp.inf), _min_max, tuple(range(nxt.ndim)))
            return c[0] + 2, nxt, lo, hi

        def going(c):
            return (c[0] < count) & ((c[0] == 0) | (c[3] - c[2] > rtol))

        zero = jnp.zeros((), u.dtype)
        j, u, lo, hi = lax.while_loop(going, body, (jnp.asarray(0), u, zero, zero))
        return j, u + factor * 0.5 * (lo + hi)

    def cond(c):
        return (factor * c[3] > tol) & (c[7] < cap)

    def body(c):
        v, tv, lin, res, monotone, m, pending, k, backups, swept = c
        j, u = sweeps(tv, lin, jnp.where(pending, 0, m), _MPI.inner_rtol * res)
        lin_u = linearised(u)
        tu = lin_u[0]
        res_u = jnp.max(jnp.abs(tu - u))
        slack = SLACK * (1.0 - gamma) * res
        passes = monotone & jnp.all(tu >= u - slack) & jnp.all(u >= tv - slack)
        shrinks = res_u <= gamma * res
        accept = ~pending & (passes | shrinks)
        take = pending | accept  # after a rejection u = T v: the value-iteration step
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(take, a, b), (tv, tu, lin_u, res_u), (v, tv, lin, res))
        m = jnp.where(
            pending, m, jnp.where(accept, jnp.minimum(2 * m, _MPI.max_inner), jnp.maximum(1, m // _MPI.shrink))
        )
        monotone = monotone & (pending | passes | ~shrinks)
        k = k + jnp.where(pending, 0, 1)
        return (*new, monotone, m, ~pending & ~accept, k, backups + 1, swept + j)

    lin = linearised(v)
    res = jnp.max(jnp.abs(lin[0] - v))
    start = (v, lin[0], lin, res, jnp.all(lin[0] >= v), jnp.asarray(max(1, _MPI.start_inner)), jnp.asarray(False))
    cap = _cap(gamma, tol, res)
    out = lax.while_loop(cond, body, (*start, jnp.asarray(0), jnp.asarray(1), jnp.asarray(0)))
    return out[1], out[3], out[7], out[8], out[9], out[2][1]


@cache
def _compiled(kind: str, what: str, chunk: int = 1):
    """The jitted ``what`` (``"backup"``, ``"loop"``) of formulation ``kind``, over a batch of models.

    ``"loop"`` takes ``B`` models, a multiple of ``chunk``, and runs one chunk's while loop, from
    :func:`tcmdp.theory.solvers.stopping.lower_start` (``min r / (1 - gamma)`` everywhere) to its end, before the
    next (``lax.map``): a chunk's kernels stay in cache for all its backups, where a loop over the whole batch
    would stream every kernel from memory at every iteration (several times slower).
    """

    def backup(m, table, v):
        return _linearised(kind, m, table, v)[0]

    def loop(m, table, shape, tol):
        v = jnp.full(shape, m["r_min"] / (1.0 - m["gamma"]))
        return _mpi(lambda u: _linearised(kind, m, table, u), m["gamma"], v, tol)

    if what == "loop":

        def chunked(m, t, tol, shape):
            # (B, ...) -> (B / chunk, chunk, ...) inside the jit, where the reshape costs no copy
            if chunk == 1:  # one model at a time: its while loops stop on its own tests, no vmapped selects
                return lax.map(lambda x: loop(x, t, shape, tol), m)
            split = jax.tree_util.tree_map(lambda x: x.reshape(-1, chunk, *x.shape[1:]), m)
            out = lax.map(jax.vmap(lambda x: loop(x, t, shape, tol)), split)
            return jax.tree_util.tree_map(lambda x: x.reshape(-1, *x.shape[2:]), out)

        return jax.jit(chunked, static_argnums=3)
    return jax.jit(jax.vmap(backup, in_axes=(0, None, 0)))


def _padded(x: jnp.ndarray, chunk: int) -> jnp.ndarray:
    """``x`` of shape ``(B, ...)`` with its last model repeated up to a multiple of ``chunk`` models."""
    pad = -len(x) % chunk
    return jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]) if pad else x


def covering_l1_budget_batch(batch: ModelBatch) -> np.ndarray:
    """``budget[b, s, a] = max_g ||P_g(.|s,a) - P_nom(.|s,a)||_1`` (:func:`tcmdp.theory.covering_l1_budget`).

    Parameters
    ----------
    batch : ModelBatch
        The models (the centre is each one's :meth:`ModelBatch.nominal_index`).

    Returns
    -------
    ndarray, shape ``(B, S, A)``
        The budgets.
    """
    with jax.enable_x64(True):
        P = jnp.asarray(batch.kernel)
        nom = jnp.asarray(batch.nominal_index())
        return np.asarray(_covering(P, nom))


@jax.jit
@jax.vmap
def _covering(P, g):
    return jnp.max(jnp.sum(jnp.abs(P - P[g]), axis=-1), axis=0)


def _arrays(batch: ModelBatch, kind: str, budget: np.ndarray | float | None) -> dict:
    """The per-model arrays the backups of ``kind`` read, as float64 jax arrays (inside ``enable_x64``)."""
    if kind == "sa-rect l1":
        B, _, S, A = batch.shape
        if budget is None:
            budget = covering_l1_budget_batch(batch)
        budget = np.broadcast_to(np.asarray(budget, dtype=float), (B, S, A))
        if np.any(~np.isfinite(budget)) or np.any(budget < 0):
            raise ValueError("budget must be finite and >= 0")
        nom = batch.nominal_index()
        m = {"P0": batch.kernel[np.arange(B), nom], "r0": batch.reward[np.arange(B), nom], "budget": budget}
    else:
        m = {"P": batch.kernel, "r": batch.reward}
    m["gamma"], m["r_min"] = batch.gamma, batch.reward.min(axis=(1, 2, 3))
    # device_put reads an aligned float64 array in place (ModelBatch keeps its kernels so); asarray would copy it
    return {k: jax.device_put(np.asarray(x, dtype=np.float64)) for k, x in m.items()}


def _table(batch: ModelBatch, kind: str, ball: Ball | None) -> np.ndarray:
    if kind not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {list(FORMULATIONS)}, got {kind!r}")
    if kind == "tc":
        if not isinstance(ball, Ball):
            raise ValueError(f"ball must be a Ball for the tc formulation, got {ball!r}")
        return neighbour_table(batch, ball)
    return np.zeros((1, batch.shape[1]), dtype=np.int64)


def value_shape(batch: ModelBatch, formulation: str) -> tuple[int, ...]:
    """The shape of the values of ``formulation`` on ``batch``.

    Parameters
    ----------
    batch : ModelBatch
        The models.
    formulation : str
        One of ``FORMULATIONS``.

    Returns
    -------
    tuple of int
        ``(B, G, S)`` for nominal, static and tc (a value per psi), ``(B, S)`` for psi-rect and sa-rect l1.
    """
    B, G, S, _ = batch.shape
    return (B, G, S) if formulation in ("nominal", "static", "tc") else (B, S)


def backup_batch(
    batch: ModelBatch,
    formulation: str,
    v: np.ndarray,
    ball: Ball | None = None,
    budget: np.ndarray | float | None = None,
) -> np.ndarray:
    """One backup ``T v`` of ``formulation`` (module docstring) on every model of the batch.

    Parameters
    ----------
    batch : ModelBatch
        The models.
    formulation : str
        ``"nominal"``, ``"psi-rect"``, ``"tc"`` or ``"sa-rect l1"`` (``"static"`` has the nominal backup).
    v : ndarray
        Values of shape :func:`value_shape`.
    ball : Ball, optional
        Nature's reach (``"tc"``).
    budget : float or ndarray, shape ``(B, S, A)``, optional
        The L1 budgets (``"sa-rect l1"``; default :func:`covering_l1_budget_batch`).

    Returns
    -------
    ndarray
        ``T v``, the shape of ``v``.
    """
    kind = "nominal" if formulation == "static" else formulation
    table = _table(batch, kind, ball)
    v = np.asarray(v, dtype=float)
    if v.shape != value_shape(batch, kind):
        raise ValueError(f"v must have shape {value_shape(batch, kind)} for {formulation}, got {v.shape}")
    with jax.enable_x64(True):
        return np.asarray(_compiled(kind, "backup")(_arrays(batch, kind, budget), jnp.asarray(table), jnp.asarray(v)))


@dataclass(frozen=True)
class BatchSolution:
    """The answer of :func:`solve_batch`, one entry per model.

    Attributes
    ----------
    v : ndarray
        ``T v_k``, within ``tol`` of ``v*`` in the sup norm wherever ``converged``; shape :func:`value_shape`.
    actions : ndarray of int
        The greedy actions of the last backup, the one that gave ``v`` (``solve``'s ``decision``), ``(B, G, S)`` or
        ``(B, S)``.
    iterations : ndarray of int, shape ``(B,)``
        Backups per model (candidates' and value-iteration steps').
    sweeps : ndarray of int, shape ``(B,)``
        Sweeps of frozen chains per model.
    residual : ndarray, shape ``(B,)``
        The last ``||v_k - v_{k-1}||_inf``.
    bound : ndarray, shape ``(B,)``
        ``gamma / (1 - gamma) residual``: the guaranteed error.
    converged : ndarray of bool, shape ``(B,)``
        ``bound <= tol`` (False where the iteration cap came first).
    """

    v: np.ndarray
    actions: np.ndarray
    iterations: np.ndarray
    sweeps: np.ndarray
    residual: np.ndarray
    bound: np.ndarray
    converged: np.ndarray


def tol_floor_batch(batch: ModelBatch) -> np.ndarray:
    """Per model, the smallest ``tol`` float64 can certify (:func:`tcmdp.theory.solvers.stopping.tol_floor`).

    Parameters
    ----------
    batch : ModelBatch
        The models (their rewards' scale and gamma).

    Returns
    -------
    ndarray, shape ``(B,)``
        ``TOL_ULPS * eps * gamma / (1 - gamma) * max(|r|, 1) / (1 - gamma)``.
    """
    g = batch.gamma
    scale = np.maximum(np.abs(batch.reward).max(axis=(1, 2, 3)), 1.0) / (1.0 - g)
    return TOL_ULPS * np.finfo(float).eps * g / (1.0 - g) * scale


def solve_batch(
    batch: ModelBatch,
    formulation: str,
    tol: float = 1e-6,
    ball: Ball | None = None,
    budget: np.ndarray | float | None = None,
    chunk: int = 1,
) -> BatchSolution:
    """Safeguarded modified policy iteration on every model at once, each to ``||v - v*||_inf <= tol``.

    The safeguard, stopping rule and cap (:func:`tcmdp.theory.solvers.stopping.iteration_cap` from the first
    residual, at the safeguard's rate) of :func:`tcmdp.theory.solvers.safeguarded_mpi`, with its frozen-chain
    sweeps extrapolated (:func:`_mpi`), so the values agree with :func:`tcmdp.theory.solve`'s to within ``2 tol``.

    Parameters
    ----------
    batch : ModelBatch
        The models.
    formulation : str
        One of ``FORMULATIONS``: ``"nominal"``, ``"psi-rect"``, ``"tc"``, ``"sa-rect l1"``, ``"static"``.
    tol : float
        Guaranteed sup-norm error, above every model's :func:`tol_floor_batch`.
    ball : Ball, optional
        Nature's reach (``"tc"``).
    budget : float or ndarray, shape ``(B, S, A)``, optional
        The L1 budgets (``"sa-rect l1"``; default :func:`covering_l1_budget_batch`, the covering one).
    chunk : int
        Models iterated together (a vmapped while loop, each model waiting for the chunk's slowest), one chunk
        after another; 1, the default, runs each model's own loops (no vmap). Small chunks keep their kernels in
        cache (``benchmarks/bench_batched.py`` measures the choice).

    Returns
    -------
    BatchSolution
        Values, greedy actions, iterations and the guarantees.
    """
    kind = "nominal" if formulation == "static" else formulation
    table = _table(batch, kind, ball)
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1, got {chunk!r}")
    if not (isinstance(tol, (int, float, np.floating)) and tol > 0):
        raise ValueError(f"tol must be a number > 0, got {tol!r}")
    g = batch.gamma
    scale = np.maximum(np.abs(batch.reward).max(axis=(1, 2, 3)), 1.0) / (1.0 - g)
    if not np.isfinite(tol) or np.any(tol >= scale):
        b = int(np.argmin(scale))
        raise ValueError(
            f"tol={tol:g} is at or above the values' whole range of model {b} ({scale[b]:.3g} = max(|r|, 1) / "
            f"(1 - gamma)): any value would meet it, so the answer would mean nothing; use tol < {scale[b]:.3g}"
        )
    floor = tol_floor_batch(batch)
    if np.any(tol < floor):
        b = int(np.argmax(floor))
        raise ValueError(f"tol={tol:g} is below what float64 can certify for model {b}: use tol >= {floor[b]:.1e}")
    with jax.enable_x64(True):
        m, t = _arrays(batch, kind, budget), jnp.asarray(table)
        c = min(int(chunk), len(batch))
        m = jax.tree_util.tree_map(lambda x: _padded(x, c), m)
        out = _compiled(kind, "loop", c)(m, t, jnp.float64(tol), value_shape(batch, kind)[1:])
        v, residual, _, backups, sweeps, actions = (x[: len(batch)] for x in out)
        v, residual, backups, sweeps, actions = (np.asarray(x) for x in (v, residual, backups, sweeps, actions))
    bound = batch.gamma / (1.0 - batch.gamma) * residual
    return BatchSolution(v, actions, backups, sweeps, residual, bound, bound <= tol)


def start_values(batch: ModelBatch, v: np.ndarray) -> np.ndarray:
    """``J[b] = min_g sum_s mu_b(s) v[b, g, s]`` (or ``mu_b . v[b]``): :func:`tcmdp.theory.start_value`, worst psi_0.

    Parameters
    ----------
    batch : ModelBatch
        The models (their start distributions).
    v : ndarray, shape ``(B, G, S)`` or ``(B, S)``
        Values.

    Returns
    -------
    ndarray, shape ``(B,)``
        ``J`` per model.
    """
    v = np.asarray(v, dtype=float)
    if v.ndim == 2:
        return np.einsum("bs,bs->b", batch.start, v)
    return np.einsum("bgs,bs->bg", v, batch.start).min(axis=1)
