"""The parameter box Psi: physical and normalised units, projection, sampling, grids.

Every psi in the project is a point of a :class:`ParamSpace`; theory and deep both build
on this one definition (docs/design.md#units).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from tcmdp.memory import require_memory

# Relative slack (of the width) for points of Psi computed in floating point, e.g. denormalize(1.0).
_ROUNDING = 1e-9


def as_vector(value: object, d: int, field: str) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``d`` or raise ``ValueError`` naming ``field``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field} must be a numeric vector of length {d}, got {value!r}") from exc
    if arr.shape != (d,):
        raise ValueError(f"{field} must have shape ({d},), got shape {arr.shape}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} must be finite, got {arr.tolist()}")
    return arr


def as_points(value: object, d: int, field: str) -> np.ndarray:
    """Like :func:`as_vector` but also accepts a batch of shape ``(n, d)``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 2:
        if arr.shape[1] != d:
            raise ValueError(f"{field} must have last dimension {d}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{field} must be finite, got NaN or inf in a batch of shape {arr.shape}")
        return arr
    return as_vector(value, d, field)


@dataclass(frozen=True, eq=False)
class ParamSpace:
    """An axis-aligned box ``Psi = prod_k [low_k, high_k]`` with a nominal point.

    ``normalize`` maps Psi onto ``[0, 1]^d``: ``u = (psi - low) / (high - low)``.
    """

    names: tuple[str, ...]
    low: np.ndarray
    high: np.ndarray
    nominal: np.ndarray

    def __init__(
        self,
        names: Sequence[str],
        low: Sequence[float],
        high: Sequence[float],
        nominal: Sequence[float] | None = None,
    ) -> None:
        if isinstance(names, str):
            raise ValueError(f"names must be a list of parameter names, got the string {names!r}")
        names = tuple(str(n) for n in names)
        d = len(names)
        if d == 0:
            raise ValueError("names must name at least one parameter, got an empty list")
        if len(set(names)) != d:
            raise ValueError(f"names must be unique, got {list(names)}")
        low_arr = as_vector(low, d, "low")
        high_arr = as_vector(high, d, "high")
        for k, name in enumerate(names):
            if not low_arr[k] < high_arr[k]:
                raise ValueError(
                    f"low must be < high in every dimension: dimension {k} ({name!r}) has "
                    f"low={low_arr[k]} >= high={high_arr[k]}"
                )
        if nominal is None:
            nominal_arr = (low_arr + high_arr) / 2
        else:
            nominal_arr = as_vector(nominal, d, "nominal")
            for k, name in enumerate(names):
                if not low_arr[k] <= nominal_arr[k] <= high_arr[k]:
                    raise ValueError(
                        f"nominal must lie inside the box: dimension {k} ({name!r}) has "
                        f"nominal={nominal_arr[k]} outside [{low_arr[k]}, {high_arr[k]}]"
                    )
        for arr in (low_arr, high_arr, nominal_arr):
            arr.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "low", low_arr)
        object.__setattr__(self, "high", high_arr)
        object.__setattr__(self, "nominal", nominal_arr)

    def __repr__(self) -> str:
        return (
            f"ParamSpace(names={list(self.names)}, low={self.low.tolist()}, "
            f"high={self.high.tolist()}, nominal={self.nominal.tolist()})"
        )

    @property
    def d(self) -> int:
        """Number of parameters."""
        return len(self.names)

    @property
    def width(self) -> np.ndarray:
        """``high - low`` per dimension."""
        return self.high - self.low

    def check(self, psi: object, field: str = "psi") -> np.ndarray:
        """Validate shape and finiteness of a point (or batch) and return it as floats."""
        return as_points(psi, self.d, field)

    def normalize(self, psi: object, clip: bool = False) -> np.ndarray:
        """``u = (psi - low) / (high - low)``; Psi maps onto ``[0, 1]^d``.

        Parameters
        ----------
        psi
            A point of Psi, shape ``(d,)``, or a batch ``(n, d)``, physical units.
        clip
            False (default): a point outside Psi (beyond rounding, ``1e-9`` of the width) is a ``ValueError``.
            True: points are projected onto Psi first, so ``u`` is always in ``[0, 1]^d``.

        Returns
        -------
        numpy.ndarray
            ``u``, the same shape as ``psi``.

        Examples
        --------
        >>> from tcmdp import param_space
        >>> param_space("Pendulum-v1").normalize([1.25, 2.0]).tolist()
        [0.5, 1.0]
        """
        p = self.check(psi)
        if clip:
            p = np.clip(p, self.low, self.high)
        else:
            slack = _ROUNDING * self.width
            outside = np.argwhere(((p < self.low - slack) | (p > self.high + slack)).reshape(-1, self.d))
            if len(outside):
                i, k = outside[0]
                bad = p.reshape(-1, self.d)[i, k]
                raise ValueError(
                    f"psi[{k}] ({self.names[k]}) = {bad} is outside its bounds [{self.low[k]}, {self.high[k]}]; "
                    "pass clip=True to project onto Psi first"
                )
        return (p - self.low) / self.width

    def denormalize(self, u: object) -> np.ndarray:
        """Inverse of :meth:`normalize`: ``psi = low + u (high - low)``."""
        return self.low + as_points(u, self.d, "u") * self.width

    def contains(self, psi: object, atol: float = 0.0) -> bool:
        """Whether every point lies in the box (within ``atol`` in physical units)."""
        p = self.check(psi)
        return bool(np.all(p >= self.low - atol) and np.all(p <= self.high + atol))

    def project(self, psi: object) -> np.ndarray:
        """Euclidean (and L-inf) projection onto the box: coordinate-wise clipping.

        Clipping is non-expansive in every p-norm, so a step ``project(psi + b)`` from a
        point of Psi moves by at most ``||b||``.
        """
        return np.clip(self.check(psi), self.low, self.high)

    def sample_uniform(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Draw psi ~ U(Psi): one point of shape ``(d,)``, or ``(n, d)`` when ``n`` is given."""
        size = (self.d,) if n is None else (n, self.d)
        return self.low + rng.random(size) * self.width

    def grid_axes(self, n_per_dim: int | Sequence[int]) -> list[np.ndarray]:
        """``linspace(low_k, high_k, n_k)`` for each dimension, endpoints included."""
        counts = self._counts(n_per_dim)
        return [np.linspace(self.low[k], self.high[k], counts[k]) for k in range(self.d)]

    def grid(self, n_per_dim: int | Sequence[int]) -> np.ndarray:
        """The product grid of :meth:`grid_axes`, shape ``(prod n_k, d)``, last dimension fastest.

        Examples
        --------
        >>> from tcmdp import param_space
        >>> param_space("Pendulum-v1").grid(2).tolist()
        [[0.5, 0.5], [0.5, 2.0], [2.0, 0.5], [2.0, 2.0]]
        """
        counts = self._counts(n_per_dim)
        # The meshgrid's d arrays and the stacked result: two copies of the points.
        require_memory(16.0 * self.d * math.prod(counts), f"a {'x'.join(map(str, counts))} grid of {self.d}-D psi")
        axes = self.grid_axes(counts)
        mesh = np.meshgrid(*axes, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)

    def vertices(self) -> np.ndarray:
        """The ``2^d`` corners of the box, shape ``(2^d, d)``."""
        corners = itertools.product(*[(lo, hi) for lo, hi in zip(self.low, self.high)])
        return np.array(list(corners), dtype=float)

    def _counts(self, n_per_dim: int | Sequence[int]) -> list[int]:
        counts = [n_per_dim] * self.d if np.isscalar(n_per_dim) else list(n_per_dim)
        if len(counts) != self.d:
            raise ValueError(f"n_per_dim must give {self.d} counts, got {n_per_dim!r}")
        for k, n in enumerate(counts):
            if int(n) != n or n < 2:
                raise ValueError(f"n_per_dim must be an integer >= 2 in every dimension, got {n!r} in dimension {k}")
        return [int(n) for n in counts]
