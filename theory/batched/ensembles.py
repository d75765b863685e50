"""Batches of equal-shape parametric MDPs, and seeded random ensembles of the theory's models.

A :class:`ModelBatch` holds ``B`` models on one regular psi grid shape: dense kernels ``P[b, g, s, a, s']``
(``B x G x S x A x S``), rewards ``r[b, g, s, a]``, one gamma and one start distribution per model. The models may
cover different boxes Psi (their ``low``, ``high``); the grid, in normalised units, is the same for all, so a ball
in normalised units has one neighbourhood on every model (:func:`tcmdp.theory.batched.neighbour_table`).

The generators draw every random parameter from one ``numpy.random.Generator`` with the batch as the leading axis:
the same seed gives the same batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tcmdp import ParamSpace
from tcmdp.theory.mdp import ROW_SUM_TOL, ParametricMDP
from tcmdp.theory.models.factor import factor_arrays, vertex_weights
from tcmdp.theory.models.machine import machine_kernel, machine_reward
from tcmdp.theory.models.river import river_kernel, river_reward, river_start

ALIGN = 64  # bytes: jax on CPU reads a C-contiguous array with this alignment in place instead of copying it


def aligned(x: np.ndarray) -> np.ndarray:
    """``x`` as a C-contiguous array whose data starts on an ``ALIGN``-byte boundary (``x`` itself if it is one).

    ``jax.device_put`` then aliases its memory instead of copying it (the kernels of a large batch are hundreds of
    megabytes).

    Parameters
    ----------
    x : ndarray
        Any array.

    Returns
    -------
    ndarray
        Equal to ``x``, same dtype and shape.
    """
    if x.flags.c_contiguous and x.ctypes.data % ALIGN == 0:
        return x
    buffer = np.empty(x.nbytes + ALIGN, dtype=np.uint8)
    start = -buffer.ctypes.data % ALIGN
    out = buffer[start : start + x.nbytes].view(x.dtype).reshape(x.shape)
    out[...] = x
    return out


@dataclass(frozen=True)
class ModelBatch:
    """``B`` parametric MDPs of one shape on one regular psi grid shape (module docstring).

    Parameters
    ----------
    kernel : ndarray, shape ``(B, G, S, A, S)``
        ``P[b, g, s, a, s']``, rows summing to 1 (kept C-contiguous and :func:`aligned`, so the solves read it in
        place).
    reward : ndarray, shape ``(B, G, S, A)``
        ``r[b, g, s, a]``.
    gamma : ndarray, shape ``(B,)``
        Discount factors, ``0 <= gamma < 1``.
    start : ndarray, shape ``(B, S)``
        Start distributions ``mu``.
    low, high, nominal : ndarray, shape ``(B, d)``
        Each model's box Psi and nominal psi.
    grid_shape : tuple of int
        Points per psi dimension (``G = prod(grid_shape)``), the grid ``space.grid(grid_shape)`` of each box.
    names : tuple of str
        The psi dimensions' names.
    """

    kernel: np.ndarray
    reward: np.ndarray
    gamma: np.ndarray
    start: np.ndarray
    low: np.ndarray
    high: np.ndarray
    nominal: np.ndarray
    grid_shape: tuple[int, ...]
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        P = np.asarray(self.kernel, dtype=float)
        if P.ndim != 5 or P.shape[2] != P.shape[4]:
            raise ValueError(f"kernel must have shape (B, G, S, A, S), got {P.shape}")
        B, G, S, A, _ = P.shape
        if int(np.prod(self.grid_shape)) != G or len(self.grid_shape) != len(self.names):
            raise ValueError(f"grid_shape {self.grid_shape} must have one entry per name {self.names} and G={G} points")
        bad = np.argwhere(~np.isfinite(P) | (P < 0) | (np.abs(P.sum(axis=4, keepdims=True) - 1) > ROW_SUM_TOL))
        if bad.size:
            b, g, s, a, t = bad[0]
            raise ValueError(
                f"kernel[b={b}, g={g}, s={s}, a={a}] is not a distribution (entry s'={t}: {P[b, g, s, a, t]})"
            )
        fields = {"reward": (B, G, S, A), "gamma": (B,), "start": (B, S)}
        fields |= {k: (B, len(self.names)) for k in ("low", "high", "nominal")}
        for name, shape in fields.items():
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be finite with shape {shape}, got {value.shape}")
            object.__setattr__(self, name, value)
        for b, k in np.argwhere(self.low > self.high)[:1]:
            raise ValueError(
                f"low[{b}] must not exceed high[{b}]: {self.names[k]} has [{self.low[b, k]}, {self.high[b, k]}]"
            )
        for b, k in np.argwhere((self.nominal < self.low) | (self.nominal > self.high))[:1]:
            raise ValueError(
                f"nominal[{b}] must lie in its box: {self.names[k]} = {self.nominal[b, k]} is outside "
                f"[{self.low[b, k]}, {self.high[b, k]}]"
            )
        gamma = self.gamma
        if np.any((gamma < 0) | (gamma >= 1)):
            b = int(np.flatnonzero((gamma < 0) | (gamma >= 1))[0])
            raise ValueError(f"gamma[{b}] must satisfy 0 <= gamma < 1, got {gamma[b]!r}")
        object.__setattr__(self, "kernel", aligned(P))
        object.__setattr__(self, "grid_shape", tuple(int(n) for n in self.grid_shape))

    def __len__(self) -> int:
        return self.kernel.shape[0]

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(B, G, S, A)``: models, grid points, states, actions."""
        return self.kernel.shape[:4]

    def space(self, b: int) -> ParamSpace:
        """Model ``b``'s box Psi.

        Parameters
        ----------
        b : int
            The model's index in the batch.

        Returns
        -------
        ParamSpace
            Its box, names and nominal psi.
        """
        return ParamSpace(list(self.names), self.low[b], self.high[b], self.nominal[b])

    def model(self, b: int) -> ParametricMDP:
        """Model ``b`` as a :class:`tcmdp.theory.ParametricMDP` (for the theory's solvers and checks).

        Parameters
        ----------
        b : int
            The model's index in the batch.

        Returns
        -------
        ParametricMDP
            Its dense kernel, rewards, gamma, start and regular grid.
        """
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or not 0 <= b < len(self):
            raise ValueError(f"b must be a model index in [0, {len(self)}), got {b!r}")
        return ParametricMDP.on_grid(
            self.space(b), self.grid_shape, self.kernel[b], self.reward[b], float(self.gamma[b]), start=self.start[b]
        )

    def take(self, index: np.ndarray | slice) -> ModelBatch:
        """The sub-batch of the models ``index`` selects.

        Parameters
        ----------
        index : ndarray or slice
            An index array, a boolean mask or a slice over the models.

        Returns
        -------
        ModelBatch
            Those models, in that order.
        """
        pick = np.arange(len(self))[index]
        arrays = {k: getattr(self, k)[pick] for k in ("kernel", "reward", "gamma", "start", "low", "high", "nominal")}
        return ModelBatch(**arrays, grid_shape=self.grid_shape, names=self.names)

    def points(self) -> np.ndarray:
        """Every model's psi grid in physical units, as ``space.grid(grid_shape)`` computes it.

        Returns
        -------
        ndarray, shape ``(B, G, d)``
            The grid points of each model's box.
        """
        return grid_points(self.low, self.high, self.grid_shape)

    def nominal_index(self) -> np.ndarray:
        """Each model's grid point nearest its nominal psi in normalised units (:meth:`ParametricMDP.nominal_index`).

        Returns
        -------
        ndarray of int, shape ``(B,)``
            ``g_nom`` per model (the first, if tied).
        """
        width = (self.high - self.low)[:, None]
        u = (self.points() - self.low[:, None]) / width
        nominal = (self.nominal[:, None] - self.low[:, None]) / width
        return np.argmin(np.linalg.norm(u - nominal, axis=2), axis=1)

    @classmethod
    def from_models(cls, models: list[ParametricMDP]) -> ModelBatch:
        """Stack models of one shape on one grid shape (their dense kernels) into a batch.

        Parameters
        ----------
        models : list of ParametricMDP
            At least one model; all with the same ``G, S, A``, ``grid_shape`` and psi names.

        Returns
        -------
        ModelBatch
            The batch, in the list's order.
        """
        if not models:
            raise ValueError("models must hold at least one model, got an empty list")
        first = models[0]
        for b, m in enumerate(models):
            if m.grid_shape is None or (m.grid_shape, m.S, m.A, m.space.names) != (
                first.grid_shape,
                first.S,
                first.A,
                first.space.names,
            ):
                raise ValueError(
                    f"models[{b}] must be on a regular grid of shape {first.grid_shape} with S={first.S}, "
                    f"A={first.A} and psi {first.space.names}, got {m.grid_shape}, S={m.S}, A={m.A}"
                )
        return cls(
            kernel=np.stack(
                [np.stack([m.kernel_at(g) for g in range(m.G)]) if m.is_sparse else m.kernel for m in models]
            ),
            reward=np.stack([m.reward_full for m in models]),
            gamma=np.array([m.gamma for m in models]),
            start=np.stack([m.start for m in models]),
            low=np.stack([m.space.low for m in models]),
            high=np.stack([m.space.high for m in models]),
            nominal=np.stack([m.space.nominal for m in models]),
            grid_shape=first.grid_shape,
            names=tuple(first.space.names),
        )


def grid_points(low: np.ndarray, high: np.ndarray, grid_shape: tuple[int, ...]) -> np.ndarray:
    """The regular grids ``ParamSpace(low[b], high[b]).grid(grid_shape)`` of many boxes at once.

    Parameters
    ----------
    low, high : ndarray, shape ``(B, d)``
        The boxes' corners.
    grid_shape : tuple of int
        Points per dimension.

    Returns
    -------
    ndarray, shape ``(B, prod(grid_shape), d)``
        The grids, last dimension fastest, the same numbers as ``ParamSpace.grid``.
    """
    axes = [np.linspace(low[:, k], high[:, k], n, axis=1) for k, n in enumerate(grid_shape)]
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in grid_shape], indexing="ij"), axis=-1).reshape(-1, len(axes))
    return np.stack([axes[k][:, idx[:, k]] for k in range(len(axes))], axis=-1)


def _draw(rng: np.random.Generator, value: float | tuple[float, float], n: int, name: str) -> np.ndarray:
    """``n`` values of a parameter: a number repeated, or uniform draws on a range ``(lo, hi)``."""
    if np.ndim(value) == 0:
        return np.full(n, float(value))
    lo, hi = (float(x) for x in value)
    if not lo <= hi:
        raise ValueError(f"{name} must be a number or a range (lo, hi) with lo <= hi, got {value!r}")
    return rng.uniform(lo, hi, size=n)


def _check_count(n_models: int) -> int:
    if isinstance(n_models, bool) or not isinstance(n_models, (int, np.integer)) or n_models < 1:
        raise ValueError(f"n_models must be an integer >= 1, got {n_models!r}")
    return int(n_models)


def random_factor_batch(
    rng: np.random.Generator,
    n_models: int,
    n_states: int = 4,
    n_actions: int = 2,
    d: int = 1,
    n_psi: int | tuple[int, ...] = 3,
    gamma: float | tuple[float, float] = 0.9,
    density: float = 1.0,
    psi_reward: bool = True,
) -> ModelBatch:
    """``n_models`` random factor models (:func:`tcmdp.theory.random_factor_mdp`) on ``[0, 1]^d``.

    ``P_psi(. | s, a) = sum_i w_i(psi) F_i(. | s, a)`` with random factors ``F_i`` per model.

    Parameters
    ----------
    rng : numpy.random.Generator
        Randomness.
    n_models : int
        ``B``.
    n_states, n_actions, d, n_psi, density, psi_reward :
        As for :func:`tcmdp.theory.random_factor_mdp`.
    gamma : float or tuple of float
        One discount factor, or a range ``(lo, hi)`` drawn uniformly per model.

    Returns
    -------
    ModelBatch
        The models, rewards in [0, 1], uniform starts.
    """
    B = _check_count(n_models)
    shape = (int(n_psi),) * d if np.isscalar(n_psi) else tuple(n_psi)
    space = ParamSpace([f"psi{k}" for k in range(d)], [0.0] * d, [1.0] * d)
    w = vertex_weights(space.normalize(space.grid(shape)))
    kernel, reward = factor_arrays(rng, (B,), n_states, n_actions, w, density)
    if not psi_reward:
        reward = np.broadcast_to(reward[:, :1], reward.shape)
    return ModelBatch(
        kernel,
        reward,
        _draw(rng, gamma, B, "gamma"),
        np.full((B, n_states), 1.0 / n_states),
        np.zeros((B, d)),
        np.ones((B, d)),
        np.full((B, d), 0.5),
        shape,
        tuple(space.names),
    )


def river_swim_batch(
    rng: np.random.Generator,
    n_models: int,
    n_states: int = 6,
    n_psi: int = 11,
    gamma: float | tuple[float, float] = 0.95,
    upstream: float | tuple[float, float] = (0.5, 0.9),
    swept: float | tuple[float, float] = (0.0, 0.1),
    current_low: float | tuple[float, float] = (0.0, 0.3),
    current_high: float | tuple[float, float] = (0.7, 1.0),
) -> ModelBatch:
    """``n_models`` river swims (:func:`tcmdp.theory.river_swim`) with random swimming and current parameters.

    Model ``b`` swims up with probability ``u_b (1 - c)`` and is swept down with ``w_b c`` for currents ``c`` on
    its own range ``[lo_b, hi_b]``; each parameter is a number or a range drawn uniformly per model.

    Parameters
    ----------
    rng : numpy.random.Generator
        Randomness.
    n_models : int
        ``B``.
    n_states, n_psi : int
        River sections and current grid points.
    gamma, upstream, swept, current_low, current_high : float or tuple of float
        Discount, ``u``, ``w`` and the current's range ends; ``u + w <= 1`` and ``lo <= hi`` for every draw.

    Returns
    -------
    ModelBatch
        The models (rewards independent of psi, starts on the two downstream sections).
    """
    B = _check_count(n_models)
    if n_states < 2:
        raise ValueError(f"n_states must be >= 2, got {n_states}")
    g = _draw(rng, gamma, B, "gamma")
    u, w = _draw(rng, upstream, B, "upstream"), _draw(rng, swept, B, "swept")
    lo, hi = _draw(rng, current_low, B, "current_low"), _draw(rng, current_high, B, "current_high")
    if np.any(u < 0) or np.any(w < 0) or np.any(u + w > 1) or np.any(lo > hi):
        raise ValueError("upstream, swept >= 0 with upstream + swept <= 1 and current_low <= current_high needed")
    current = grid_points(lo[:, None], hi[:, None], (n_psi,))[..., 0]
    kernel = river_kernel(current, n_states, u[:, None], w[:, None])
    reward = np.broadcast_to(river_reward(n_states), (B, n_psi, n_states, 2))
    nominal = np.clip(0.5, lo, hi)[:, None]
    start = np.broadcast_to(river_start(n_states), (B, n_states))
    return ModelBatch(kernel, reward, g, start, lo[:, None], hi[:, None], nominal, (n_psi,), ("current",))


def machine_replacement_batch(
    rng: np.random.Generator,
    n_models: int,
    n_states: int = 10,
    n_psi: int | tuple[int, int] = 6,
    gamma: float | tuple[float, float] = 0.95,
    wear_high: float | tuple[float, float] = (0.3, 0.8),
    fail_high: float | tuple[float, float] = (0.1, 0.6),
    replace_cost: float | tuple[float, float] = (0.3, 0.9),
) -> ModelBatch:
    """``n_models`` machine replacements (:func:`tcmdp.theory.machine_replacement`) with random parameters.

    Model ``b`` has wear rates on ``[0.1, wear_high_b]``, repair failures on ``[0, fail_high_b]`` and the cost
    ``replace_cost_b`` of a replacement; each is a number or a range drawn uniformly per model.

    Parameters
    ----------
    rng : numpy.random.Generator
        Randomness.
    n_models : int
        ``B``.
    n_states : int
        Wear levels ``n >= 3``.
    n_psi : int or tuple of int
        Grid points per psi dimension.
    gamma, wear_high, fail_high, replace_cost : float or tuple of float
        Discount, the ranges' upper ends (``wear_high >= 0.1``, ``0 <= fail_high <= 1``) and the cost.

    Returns
    -------
    ModelBatch
        The models (rewards independent of psi, start at a new machine).
    """
    B = _check_count(n_models)
    if n_states < 3:
        raise ValueError(f"n_states must be >= 3, got {n_states}")
    shape = (int(n_psi),) * 2 if np.isscalar(n_psi) else tuple(n_psi)
    g = _draw(rng, gamma, B, "gamma")
    wear, fail = _draw(rng, wear_high, B, "wear_high"), _draw(rng, fail_high, B, "fail_high")
    cost = _draw(rng, replace_cost, B, "replace_cost")
    if np.any(wear < 0.1) or np.any(wear > 1) or np.any(fail < 0) or np.any(fail > 1):
        raise ValueError("wear_high must lie in [0.1, 1] and fail_high in [0, 1]")
    low = np.stack([np.full(B, 0.1), np.zeros(B)], axis=1)
    high = np.stack([wear, fail], axis=1)
    points = grid_points(low, high, shape)
    kernel = machine_kernel(points[..., 0], points[..., 1], n_states)
    reward = np.stack([machine_reward(n_states, c) for c in cost])
    reward = np.broadcast_to(reward[:, None], (B, points.shape[1], n_states, 2))
    start = np.broadcast_to(np.eye(n_states)[0], (B, n_states))
    return ModelBatch(kernel, reward, g, start, low, high, (low + high) / 2, shape, ("wear_rate", "repair_failure"))
