"""``ParametricMDP``: a finite MDP whose kernel depends on a parameter psi on a grid (docs/design.md#formulations).

Indexing convention used everywhere in ``theory``: ``g`` is a psi grid point, ``s`` a state, ``a`` an action.
The kernel is stored either dense, ``P[g, s, a, s']`` of shape ``(G, S, A, S)``, or as one scipy CSR matrix
``K`` of shape ``(G*S*A, G*S)``, row ``(g*A + a)*S + s`` (see :meth:`ParametricMDP.row_index`) and column
``g*S + s'``. The CSR form is block-diagonal in g, so ``K @ v.ravel()`` computes ``P_g v_g`` for every psi at
once (one mat-vec): this is why the augmented TC game costs barely more than the per-psi backups. Rows are
ordered (g, a, s) rather than (g, s, a) because the backups reduce over a: with S contiguous those reductions
run several times faster (docs/theory.md); arrays are still exposed as ``W[g, s, a]`` (a transposed view).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from tcmdp import ParamSpace
from tcmdp.memory import require_memory

ROW_SUM_TOL = 1e-9


def _index(flat: int, shape: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(int(i) for i in np.unravel_index(int(flat), shape))


@dataclass(frozen=True)
class Coarsening:
    """A coarser grid of the same model, and the map of its values onto this one's states (for grid refinement).

    A model that offers one is solved by :func:`tcmdp.theory.solvers.solve` from its coarser grid's answer
    (:func:`tcmdp.theory.solvers.solve_refined`): the coarser model has the same actions, psi grid and gamma on
    fewer states, and may offer a coarser grid of its own.

    Parameters
    ----------
    build : callable
        ``build() -> ParametricMDP``: the coarser model, built only when refinement runs.
    upsample : callable
        ``upsample(coarse, v, fine) -> ndarray``: a value ``v[g, s]`` of the model ``coarse`` (what ``build``
        returned), mapped onto the states of ``fine`` (the model offering this coarsening), shape ``(G, S_fine)``.
    """

    build: Callable[[], ParametricMDP]
    upsample: Callable[[ParametricMDP, np.ndarray, ParametricMDP], np.ndarray]


@dataclass(eq=False)
class ParametricMDP:
    """A finite parametric MDP ``(S, A, {P_psi}_{psi in grid}, r, gamma)``.

    One kernel ``P_g(s' | s, a)`` and reward ``r[g, s, a]`` per grid point ``psi_g`` (module docstring for the
    storage). Construction validates everything and raises ``ValueError`` naming the offending index; it sets
    ``S``, ``A`` and ``G`` (states, actions, grid points).

    Parameters
    ----------
    space : ParamSpace
        The parameter box Psi.
    points : ndarray, shape ``(G, d)``
        The psi grid in physical units. Use :meth:`on_grid` for a regular grid.
    kernel : ndarray or sparse matrix
        Dense ``(G, S, A, S)`` array or sparse ``(G*S*A, G*S)`` matrix, block-diagonal in g.
    reward : ndarray
        ``r[g, s, a]`` of shape ``(G, S, A)`` or ``r[s, a]`` (the same for every psi).
    gamma : float
        Discount factor, ``0 <= gamma < 1``.
    start : ndarray, shape ``(S,)``, optional
        Start distribution ``mu`` over states (default uniform).
    grid_shape : tuple of int, optional
        Points per psi dimension when ``points`` is the regular grid ``space.grid(grid_shape)`` (enables the
        min-filter TC adversary); ``None`` for an irregular set of points.
    info : dict, optional
        Model-specific metadata (state grids, torque values, ...).
    coarsening : Coarsening, optional
        A coarser grid of this model, which :func:`tcmdp.theory.solvers.solve` refines from (the pendulum offers
        one); None: solved on this grid alone.
    """

    space: ParamSpace
    points: np.ndarray
    kernel: np.ndarray | sp.csr_matrix
    reward: np.ndarray
    gamma: float
    start: np.ndarray | None = None
    grid_shape: tuple[int, ...] | None = None
    info: dict[str, Any] = field(default_factory=dict)
    coarsening: Coarsening | None = None

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=float)
        if points.ndim != 2 or len(points) == 0:
            raise ValueError(f"points must have shape (G, {self.space.d}) with G >= 1, got {points.shape}")
        self.points = self.space.check(points, "points")
        outside = ~np.all((self.points >= self.space.low) & (self.points <= self.space.high), axis=1)
        if outside.any():
            g = int(np.flatnonzero(outside)[0])
            raise ValueError(f"points must lie in Psi {self.space!r}: point {g} is {self.points[g].tolist()}")
        G = len(self.points)
        try:
            gamma = float(self.gamma)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"gamma must be a number with 0 <= gamma < 1, got {self.gamma!r}") from exc
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must satisfy 0 <= gamma < 1, got {self.gamma!r}")
        self.gamma = float(self.gamma)
        if sp.issparse(self.kernel):
            self.kernel, S, A = _check_sparse_kernel(self.kernel, G)
        else:
            self.kernel, S, A = _check_dense_kernel(self.kernel, G)
        self.S, self.A, self.G = S, A, G
        self.reward = _check_reward(self.reward, G, S, A)
        if self.start is None:
            self.start = np.full(S, 1.0 / S)
        self.start = _check_distribution(self.start, S, "start")
        if self.grid_shape is not None:
            self.grid_shape = tuple(int(n) for n in self.grid_shape)
            expected = self.space.grid(self.grid_shape)
            if expected.shape != self.points.shape or not np.allclose(expected, self.points, rtol=0, atol=1e-12):
                raise ValueError(f"grid_shape {self.grid_shape} does not match points: points must be space.grid")
        self._csr: sp.csr_matrix | None = self.kernel if sp.issparse(self.kernel) else None
        self._reward_rows: np.ndarray | None = None
        self._row_width: int | None = None

    @classmethod
    def on_grid(
        cls,
        space: ParamSpace,
        grid_shape: int | tuple[int, ...],
        kernel: np.ndarray | sp.csr_matrix,
        reward: np.ndarray,
        gamma: float,
        **kwargs: Any,
    ) -> ParametricMDP:
        """Build on the regular grid ``space.grid(grid_shape)`` (last dimension fastest).

        Parameters
        ----------
        space : ParamSpace
            The parameter box Psi.
        grid_shape : int or tuple of int
            Points per psi dimension (one int: the same in every dimension).
        kernel, reward, gamma :
            As for the class.
        **kwargs
            ``start``, ``info``, ``coarsening``.

        Returns
        -------
        ParametricMDP
            The model, with ``grid_shape`` set.
        """
        shape = (int(grid_shape),) * space.d if np.isscalar(grid_shape) else tuple(grid_shape)
        return cls(space, space.grid(shape), kernel, reward, gamma, grid_shape=shape, **kwargs)

    # ----- kernel access -------------------------------------------------------------------------------------
    @property
    def is_sparse(self) -> bool:
        """Whether the kernel is stored as the sparse ``(G*S*A, G*S)`` matrix (else dense ``(G, S, A, S)``)."""
        return sp.issparse(self.kernel)

    @property
    def csr(self) -> sp.csr_matrix:
        """The kernel as the block-diagonal CSR matrix ``(G*S*A, G*S)`` (built once from a dense kernel)."""
        if self._csr is None:
            A, S = self.A, self.S
            self._csr = sp.block_diag([P.transpose(1, 0, 2).reshape(A * S, S) for P in self.kernel], format="csr")
        return self._csr

    def row_index(self, g: np.ndarray | int, s: np.ndarray | int, a: np.ndarray | int) -> np.ndarray | int:
        """Row of ``(g, s, a)`` in the CSR kernel: ``(g*A + a)*S + s``.

        Parameters
        ----------
        g, s, a : int or ndarray of int
            Grid point, state and action (broadcast together).

        Returns
        -------
        int or ndarray of int
            The rows.
        """
        return (np.asarray(g) * self.A + np.asarray(a)) * self.S + np.asarray(s)

    @property
    def reward_rows(self) -> np.ndarray:
        """``r[g, s, a]`` flattened in the CSR kernel's row order (``reward_rows[row_index(g, s, a)]``), cached."""
        if self._reward_rows is None:
            self._reward_rows = np.ascontiguousarray(np.moveaxis(self.reward_full, 2, 1)).ravel()
            self._reward_rows.setflags(write=False)
        return self._reward_rows

    @property
    def row_width(self) -> int:
        """Entries per CSR row when every row has the same number (the pendulum's 4), else 0 (cached)."""
        if self._row_width is None:
            K = self.csr
            width = K.nnz // max(K.shape[0], 1)
            self._row_width = int(width if width and np.all(np.diff(K.indptr) == width) else 0)
        return self._row_width

    @property
    def reward_full(self) -> np.ndarray:
        """``r[g, s, a]`` broadcast to shape ``(G, S, A)``."""
        return np.broadcast_to(self.reward, (self.G, self.S, self.A))

    def expected_next(self, v: np.ndarray) -> np.ndarray:
        """``(P_g v_g)[s, a] = sum_s' P_g(s'|s, a) v[g, s']`` for every g at once.

        Parameters
        ----------
        v : ndarray, shape ``(G, S)``
            A value per grid point; pass ``np.broadcast_to(v, (G, S))`` for a psi-independent one.

        Returns
        -------
        ndarray, shape ``(G, S, A)``
            The expected next values.
        """
        v = np.asarray(v, dtype=float)
        if v.shape != (self.G, self.S):
            raise ValueError(f"v must have shape ({self.G}, {self.S}), got {v.shape}")
        if self.is_sparse:
            out = self.kernel @ np.ascontiguousarray(v).ravel()
            return out.reshape(self.G, self.A, self.S).transpose(0, 2, 1)
        return np.einsum("gsat,gt->gsa", self.kernel, v, optimize=True)

    def q_values(self, v: np.ndarray) -> np.ndarray:
        """``W[g, s, a] = r[g, s, a] + gamma * (P_g v_g)[s, a]``: the one-step backup for every psi.

        gamma multiplies ``v`` (G*S numbers) rather than the result (G*S*A): one pass fewer over W.

        Parameters
        ----------
        v : ndarray, shape ``(G, S)``
            The next value.

        Returns
        -------
        ndarray, shape ``(G, S, A)``
            ``W``.
        """
        w = self.expected_next(self.gamma * np.asarray(v, dtype=float))
        w += self.reward
        return w

    def kernel_at(self, g: int) -> np.ndarray:
        """The dense kernel ``P_g[s, a, s']`` of one grid point (small models, tests, Lipschitz tools).

        Parameters
        ----------
        g : int
            Grid point.

        Returns
        -------
        ndarray, shape ``(S, A, S)``
            ``P_g(s' | s, a)``.
        """
        if self.is_sparse:
            S, A = self.S, self.A
            return self.block(g).toarray().reshape(A, S, S).transpose(1, 0, 2)
        return np.asarray(self.kernel[g])

    def block(self, g: int) -> sp.csr_matrix:
        """The CSR block of one grid point: row ``a*S + s`` is ``P_g(. | s, a)``.

        Parameters
        ----------
        g : int
            Grid point.

        Returns
        -------
        scipy.sparse.csr_matrix, shape ``(A*S, S)``
            The block (a slice of :attr:`csr`).
        """
        S, A = self.S, self.A
        return self.csr[g * S * A : (g + 1) * S * A, g * S : (g + 1) * S]

    def nominal_index(self) -> int:
        """The grid point standing for the nominal psi: the one nearest ``space.nominal`` in normalised units.

        ``g_nom = argmin_g ||normalize(psi_g) - normalize(psi_nominal)||_2`` (the first, if tied). It is the
        nominal itself only when the grid contains it: the pendulum's default 11 points per dimension give
        ``(0.95, 0.95)`` for the nominal ``(1, 1)`` (see :mod:`tcmdp.theory.models.pendulum`).

        Returns
        -------
        int
            The grid index ``g_nom``.
        """
        u = self.space.normalize(self.points)
        return int(np.argmin(np.linalg.norm(u - self.space.normalize(self.space.nominal), axis=1)))

    def kernel_nbytes(self) -> int:
        """Memory held by the kernel's arrays.

        Returns
        -------
        int
            Bytes (data, indices and row pointers of a sparse kernel).
        """
        if self.is_sparse:
            k = self.kernel
            return int(k.data.nbytes + k.indices.nbytes + k.indptr.nbytes)
        return int(np.asarray(self.kernel).nbytes)

    def require_unit_rewards(self, context: str) -> None:
        """Raise ``ValueError`` naming the first ``r[g, s, a]`` outside ``[0, 1]`` (Theorem 2 assumes it).

        Parameters
        ----------
        context : str
            What needs it, for the message.

        Raises
        ------
        ValueError
            If a reward lies outside [0, 1].
        """
        r = self.reward_full
        bad = np.flatnonzero((r < 0) | (r > 1))
        if bad.size:
            g, s, a = _index(bad[0], r.shape)
            raise ValueError(f"{context} needs rewards in [0, 1]: reward[g={g}, s={s}, a={a}] = {r[g, s, a]}")

    def __repr__(self) -> str:
        kind = f"sparse nnz={self.kernel.nnz}" if self.is_sparse else "dense"
        return f"ParametricMDP(S={self.S}, A={self.A}, G={self.G}, gamma={self.gamma}, kernel={kind})"


# A dense model's peak, in kernels: the kernel, the temporaries of its checks, and the solver's working copy.
DENSE_PEAK = 3


def require_dense_memory(G: int, S: int, A: int, what: str) -> None:
    """Refuse a dense model before its kernel is built when it would not fit in memory.

    The peak is about ``DENSE_PEAK * 8 * G * S * A * S`` bytes: the float64 kernel ``(G, S, A, S)``, its checks'
    temporaries and the solver's copy.

    Parameters
    ----------
    G, S, A
        Psi grid points, states and actions.
    what
        The model, for the message.

    Raises
    ------
    ValueError
        From :func:`tcmdp.memory.require_memory`, naming ``what``, its size and the memory available.
    """
    require_memory(DENSE_PEAK * 8.0 * G * S * A * S, f"{what} (a dense kernel G={G} x S={S} x A={A} x S)")


def _check_dense_kernel(kernel: object, G: int) -> tuple[np.ndarray, int, int]:
    if np.iscomplexobj(kernel):
        raise ValueError(f"kernel must be real, got dtype {np.asarray(kernel).dtype}")
    P = np.asarray(kernel, dtype=float)
    if P.ndim != 4 or P.shape[0] != G or P.shape[1] != P.shape[3]:
        raise ValueError(f"kernel must have shape (G={G}, S, A, S), got {P.shape}")
    _, S, A, _ = P.shape
    bad = np.flatnonzero(~np.isfinite(P))
    if bad.size:
        g, s, a, t = _index(bad[0], P.shape)
        raise ValueError(f"kernel[g={g}, s={s}, a={a}, s'={t}] is not finite: {P[g, s, a, t]}")
    bad = np.flatnonzero(P < 0)
    if bad.size:
        g, s, a, t = _index(bad[0], P.shape)
        raise ValueError(f"kernel[g={g}, s={s}, a={a}, s'={t}] is negative: {P[g, s, a, t]}")
    _check_row_sums(P.sum(axis=3).ravel(), (G, S, A))
    return P, S, A


def _check_sparse_kernel(kernel: sp.spmatrix, G: int) -> tuple[sp.csr_matrix, int, int]:
    if np.iscomplexobj(kernel.data if sp.issparse(kernel) else kernel):
        raise ValueError(f"kernel must be real, got dtype {kernel.dtype}")
    K = kernel if sp.isspmatrix_csr(kernel) and kernel.dtype == np.float64 else sp.csr_matrix(kernel, dtype=float)
    n_rows, n_cols = K.shape
    if n_cols % G or n_rows % n_cols:
        raise ValueError(f"sparse kernel must have shape (G*S*A, G*S) with G={G}, got {K.shape}")
    S = n_cols // G
    A = n_rows // n_cols
    if A < 1:
        raise ValueError(f"sparse kernel must have shape (G*S*A, G*S) with G={G}, got {K.shape}")
    K.sum_duplicates()
    # Row blocks of about _CHECK_CHUNK entries: the temporaries stay a small fraction of the kernel.
    step = max(1, _CHECK_CHUNK // max(1, K.nnz // max(n_rows, 1)))
    for lo in range(0, n_rows, step):
        _check_sparse_rows(K, lo, min(n_rows, lo + step), G, S, A)
    return K, S, A


_CHECK_CHUNK = 1 << 20


def _check_sparse_rows(K: sp.csr_matrix, lo: int, hi: int, G: int, S: int, A: int) -> None:
    """Validate rows ``lo:hi`` of a sparse kernel: finite, non-negative, block-diagonal, rows summing to 1."""
    start, stop = int(K.indptr[lo]), int(K.indptr[hi])
    data, cols = K.data[start:stop], K.indices[start:stop]
    rows = np.repeat(np.arange(lo, hi), np.diff(K.indptr[lo : hi + 1]))
    for what, mask in (("is not finite", ~np.isfinite(data)), ("is negative", data < 0)):
        bad = np.flatnonzero(mask)
        if bad.size:
            g, a, s = _index(rows[bad[0]], (G, A, S))
            raise ValueError(f"kernel[g={g}, s={s}, a={a}, s'={int(cols[bad[0]]) % S}] {what}: {data[bad[0]]}")
    # Block-diagonal: row (g, s, a) may only reach columns (g, s').
    bad = np.flatnonzero(cols // S != rows // (S * A))
    if bad.size:
        g, a, s = _index(rows[bad[0]], (G, A, S))
        g2, t = divmod(int(cols[bad[0]]), S)
        raise ValueError(f"kernel row (g={g}, s={s}, a={a}) reaches column (g={g2}, s'={t}): must stay in block g={g}")
    full = np.bincount(rows - lo, weights=data, minlength=hi - lo)
    bad = np.flatnonzero(np.abs(full - 1.0) > ROW_SUM_TOL)
    if bad.size:
        g, a, s = _index(lo + bad[0], (G, A, S))
        raise ValueError(f"kernel row (g={g}, s={s}, a={a}) sums to {full[bad[0]]!r}, not 1 (tolerance {ROW_SUM_TOL})")


def _check_row_sums(sums: np.ndarray, shape: tuple[int, int, int]) -> None:
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_SUM_TOL)
    if bad.size:
        g, s, a = _index(bad[0], shape)
        raise ValueError(f"kernel row (g={g}, s={s}, a={a}) sums to {sums[bad[0]]!r}, not 1 (tolerance {ROW_SUM_TOL})")


def _check_reward(reward: object, G: int, S: int, A: int) -> np.ndarray:
    r = np.asarray(reward, dtype=float)
    if r.shape not in ((G, S, A), (S, A)):
        raise ValueError(f"reward must have shape (G={G}, S={S}, A={A}) or (S={S}, A={A}), got {r.shape}")
    bad = np.flatnonzero(~np.isfinite(r))
    if bad.size:
        idx = _index(bad[0], r.shape)
        names = ("g", "s", "a")[-r.ndim :]
        where = ", ".join(f"{n}={i}" for n, i in zip(names, idx))
        raise ValueError(f"reward[{where}] is not finite: {r[idx]}")
    return r


def _check_distribution(p: object, n: int, name: str) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr) | (arr < 0))
    if bad.size:
        raise ValueError(f"{name}[{bad[0]}] must be finite and >= 0, got {arr[bad[0]]}")
    if abs(arr.sum() - 1.0) > ROW_SUM_TOL:
        raise ValueError(f"{name} must sum to 1, got {arr.sum()!r}")
    return arr
