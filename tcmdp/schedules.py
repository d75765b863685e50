"""Parameter schedules: the paper's fixed adversaries and domain randomisation (docs/design.md#schedules).

A schedule is a seeded process over Psi: ``reset(rng)`` draws what the episode needs and
returns ``psi_0``; ``psi(t)`` is the parameter at step ``t`` (``psi(0) == psi_0``). Every
schedule states in ``max_step_change()`` the largest per-step change it makes, per dimension,
in normalised units ``u = normalize(psi)``.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from tcmdp.ball import DEFAULT_RADIUS, Ball
from tcmdp.space import ParamSpace


def make_rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    """A generator from a seed (or pass a generator through)."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


class Schedule:
    """Base class. Subclasses set ``name`` and implement ``_reset`` and ``_psi``."""

    name: ClassVar[str]

    def __init__(self, space: ParamSpace) -> None:
        self.space = space
        self._psi0: np.ndarray | None = None

    def reset(self, rng: int | np.random.Generator | None = None) -> np.ndarray:
        """Start a new episode; returns ``psi_0`` (inside Psi)."""
        self._psi0 = self._reset(make_rng(rng))
        return self._psi0.copy()

    def psi(self, t: int) -> np.ndarray:
        """psi at step ``t >= 0`` of the current episode."""
        if self._psi0 is None:
            raise RuntimeError(f"{type(self).__name__}.psi called before reset()")
        if int(t) != t or t < 0:
            raise ValueError(f"t must be a non-negative integer, got {t!r}")
        return self._psi(int(t))

    def trajectory(self, steps: int) -> np.ndarray:
        """``[psi(0), ..., psi(steps - 1)]``, shape ``(steps, d)``."""
        return np.stack([self.psi(t) for t in range(steps)])

    def max_step_change(self) -> np.ndarray:
        """Upper bound on ``|u(t+1) - u(t)|`` per dimension, normalised units."""
        raise NotImplementedError

    def _reset(self, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def _psi(self, t: int) -> np.ndarray:
        raise NotImplementedError


class Constant(Schedule):
    """psi(t) = psi_fixed for all t (the nominal unless given). Per-step change 0."""

    name = "constant"

    def __init__(self, space: ParamSpace, psi: object | None = None) -> None:
        super().__init__(space)
        self._fixed = space.nominal.copy() if psi is None else space.check(psi)
        if not space.contains(self._fixed):
            raise ValueError(f"psi must lie in Psi {space!r}, got {self._fixed.tolist()}")

    def max_step_change(self) -> np.ndarray:
        return np.zeros(self.space.d)

    def _reset(self, rng: np.random.Generator) -> np.ndarray:
        return self._fixed.copy()

    def _psi(self, t: int) -> np.ndarray:
        return self._fixed.copy()


class Uniform(Schedule):
    """Domain randomisation: psi_0 ~ U(Psi) once per episode, then held. Per-step change 0."""

    name = "uniform"

    def max_step_change(self) -> np.ndarray:
        return np.zeros(self.space.d)

    def _reset(self, rng: np.random.Generator) -> np.ndarray:
        return self.space.sample_uniform(rng)

    def _psi(self, t: int) -> np.ndarray:
        return self._psi0.copy()


class Random(Schedule):
    """psi_0 ~ U(Psi); each step ``psi_{t+1} = proj(psi_t + b_t)`` with ``b_t = ball.action_to_b(x)``,
    ``x ~ U(-1, 1)^d``. For the L-inf ball this adds U(-L, L) per dimension.

    The time constraint holds exactly: ``||psi_{t+1} - psi_t|| <= L`` in the ball's norm.
    """

    name = "random"

    def __init__(self, space: ParamSpace, ball: Ball) -> None:
        super().__init__(space)
        self.ball = ball
        self._path: list[np.ndarray] = []
        self._rng: np.random.Generator | None = None

    def max_step_change(self) -> np.ndarray:
        # A ball of radius L in units of scale moves u by at most L * scale / width per dimension.
        return self.ball.radius * self.ball.scale(self.space) / self.space.width

    def _reset(self, rng: np.random.Generator) -> np.ndarray:
        self._rng = rng
        self._path = [self.space.sample_uniform(rng)]
        return self._path[0]

    def _psi(self, t: int) -> np.ndarray:
        while len(self._path) <= t:
            b = self.ball.action_to_b(self._rng.uniform(-1.0, 1.0, self.space.d), self.space.d)
            self._path.append(self.ball.step(self.space, self._path[-1], b))
        return self._path[t].copy()


class Cosine(Schedule):
    """``psi_k(t) = low_k + (high_k - low_k) (cos(pi L t + phi_k) + 1) / 2``, ``phi_k ~ U(0, 2 pi)``.

    ``L`` here sets the angular speed (period ``2 / L`` steps). The derivative bound gives a
    per-step change of at most ``pi L / 2`` in normalised units: this schedule is *not*
    confined to a ball of radius L, as in the paper's definition.
    """

    name = "cosine"

    def __init__(self, space: ParamSpace, radius: float) -> None:
        super().__init__(space)
        self.radius = Ball(radius).radius
        self._phi = np.zeros(space.d)

    def max_step_change(self) -> np.ndarray:
        return np.full(self.space.d, math.pi * self.radius / 2)

    def _reset(self, rng: np.random.Generator) -> np.ndarray:
        self._phi = rng.uniform(0.0, 2 * math.pi, self.space.d)
        return self._psi(0)

    def _psi(self, t: int) -> np.ndarray:
        u = (np.cos(math.pi * self.radius * t + self._phi) + 1) / 2
        return self.space.project(self.space.denormalize(u))


class _ToVertex(Schedule):
    """From psi_0 ~ U(Psi) to a vertex v of Psi drawn uniformly, ``psi_k(t) = psi_0k + s_k(t) (v_k - psi_0k)``
    with ``s_k(0) = 0`` and ``s_k(T - 1) = 1``; psi stays at v for ``t >= T - 1``.

    ``s_k(t) = progress(x)`` with ``x = t / (T - 1)`` for a dimension moving up (``v_k > psi_0k``) and the
    curve run backwards in time, ``s_k(t) = 1 - progress(1 - x)``, for one moving down to its lower bound,
    as the paper's released code does: the value ``psi_k(t)`` then has the same shape in both directions
    (convex in t for the exponential schedule, concave for the logarithmic one). Linear is its own mirror.
    """

    def __init__(self, space: ParamSpace, horizon: int = 1000) -> None:
        super().__init__(space)
        if int(horizon) != horizon or horizon < 2:
            raise ValueError(f"horizon must be an integer >= 2, got {horizon!r}")
        self.horizon = int(horizon)
        self.vertex = np.zeros(space.d)

    def _reset(self, rng: np.random.Generator) -> np.ndarray:
        psi0 = self.space.sample_uniform(rng)
        vertices = self.space.vertices()
        self.vertex = vertices[rng.integers(len(vertices))]
        return psi0

    def _psi(self, t: int) -> np.ndarray:
        if t >= self.horizon - 1:
            return self.vertex.copy()
        if t == 0:  # exactly psi_0: the mirrored curve's 1 - progress(1) is only 0 up to rounding
            return self._psi0.copy()
        x = t / (self.horizon - 1)
        s = np.where(self.vertex > self._psi0, self.progress(x), 1.0 - self.progress(1.0 - x))
        return self.space.project(self._psi0 + s * (self.vertex - self._psi0))

    @staticmethod
    def progress(x: float) -> float:
        """``s`` as a function of ``x = t / (T - 1) in [0, 1]``."""
        raise NotImplementedError

    def max_step_change(self) -> np.ndarray:
        # |u(t+1) - u(t)| <= |u_v - u_0| * max_t (s(t+1) - s(t)) <= max_t (s(t+1) - s(t)); the mirrored
        # curve has the same steps in reverse order, so the same bound.
        xs = np.arange(self.horizon) / (self.horizon - 1)
        s = np.array([self.progress(x) for x in xs])
        return np.full(self.space.d, float(np.max(np.diff(s))))


class Linear(_ToVertex):
    """``s = t / (T - 1)``: a constant per-step change of at most ``1 / (T - 1)`` (normalised)."""

    name = "linear"

    @staticmethod
    def progress(x: float) -> float:
        return x


class Exponential(_ToVertex):
    """``progress(x) = (exp(ln(10) x) - 1) / 9``: psi changes slowly at first moving up, fast at first moving
    down; the largest step, at most ``10 ln(10) / (9 (T - 1))`` (normalised), is the last or the first."""

    name = "exponential"

    @staticmethod
    def progress(x: float) -> float:
        return (math.exp(math.log(10) * x) - 1) / 9


class Logarithmic(_ToVertex):
    """``progress(x) = log10(1 + 9 x)``: psi changes fast at first moving up, slowly at first moving down;
    the largest step, ``log10(1 + 9 / (T - 1))`` (normalised), is the first or the last."""

    name = "logarithmic"

    @staticmethod
    def progress(x: float) -> float:
        return math.log10(1 + 9 * x)


SCHEDULES: dict[str, type[Schedule]] = {
    cls.name: cls for cls in (Constant, Uniform, Random, Cosine, Linear, Exponential, Logarithmic)
}
FIXED_ADVERSARIES = ("random", "cosine", "linear", "exponential", "logarithmic")


def make_schedule(
    name: str,
    space: ParamSpace,
    radius: float = DEFAULT_RADIUS,
    horizon: int = 1000,
    ball: Ball | None = None,
    psi: object | None = None,
) -> Schedule:
    """Build a schedule by name. ``radius`` (normalised units) or ``ball`` drives ``random`` and ``cosine``;
    ``horizon`` (T) drives ``linear``, ``exponential`` and ``logarithmic``; ``psi`` fixes ``constant``."""
    if name not in SCHEDULES:
        raise ValueError(f"schedule must be one of {sorted(SCHEDULES)}, got {name!r}")
    if name == "cosine" and ball is not None and ball.units != "normalized":
        raise ValueError(f"ball units must be 'normalized' for the cosine schedule (its amplitude), got {ball.units!r}")
    if name == "constant":
        return Constant(space, psi)
    if name == "uniform":
        return Uniform(space)
    if name == "random":
        return Random(space, ball if ball is not None else Ball(radius))
    if name == "cosine":
        return Cosine(space, ball.radius if ball is not None else radius)
    return SCHEDULES[name](space, horizon)
