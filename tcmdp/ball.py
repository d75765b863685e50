"""Nature's action set ``B(0, L)`` and the time-constrained step rule (docs/design.md#units).

A TC-RMDP constrains the parameter path by ``||psi_{t+1} - psi_t|| <= L``. Nature plays
``b in B(0, L)`` and the parameter moves by the step rule

    psi_{t+1} = proj_Psi(psi_t + b_t).

Projection onto a box is non-expansive, so the constraint survives the clipping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tcmdp.space import ParamSpace, as_points

NORMS = ("inf", "2")
UNITS = ("normalized", "raw")
# The one default L of every entry point (Ball, make_env and the gymnasium ids, the schedules, tcmdp train,
# tcmdp evaluate): docs/protocol.md#one-unit-for-l says why normalised units and why 0.1.
DEFAULT_RADIUS = 0.1
DEFAULT_UNITS = "normalized"
_TOL = 1e-9


@dataclass(frozen=True)
class Ball:
    """The ball ``B(0, radius)`` in the L-inf or L2 norm.

    ``units="normalized"`` measures displacements in ``u = normalize(psi)`` (Psi is the unit
    cube, so L is comparable across dimensions); ``units="raw"`` measures them in physical
    units, which is what the paper's released code does with an L-inf box.
    """

    radius: float
    norm: str = "inf"
    units: str = DEFAULT_UNITS

    def __post_init__(self) -> None:
        if isinstance(self.radius, (bool, np.bool_)):
            raise ValueError(f"radius must be a number, got the boolean {self.radius!r}")
        try:
            radius = float(self.radius)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"radius must be a number, got {self.radius!r}") from exc
        if math.isnan(radius) or radius < 0 or math.isinf(radius):
            raise ValueError(f"radius must be finite and >= 0, got {self.radius!r}")
        object.__setattr__(self, "radius", radius)
        norm = str(self.norm).lower().removeprefix("l")
        if norm not in NORMS:
            raise ValueError(f"norm must be one of {list(NORMS)}, got {self.norm!r}")
        object.__setattr__(self, "norm", norm)
        if self.units not in UNITS:
            raise ValueError(f"units must be one of {list(UNITS)}, got {self.units!r}")

    def scale(self, space: ParamSpace) -> np.ndarray:
        """Physical size of one ball unit per dimension (``high - low`` or 1)."""
        return space.width if self.units == "normalized" else np.ones(space.d)

    def length(self, space: ParamSpace, delta: object) -> np.ndarray | float:
        """``||delta / scale||`` of a physical displacement (or a batch of them), in ball units."""
        scaled = as_points(delta, space.d, "delta") / self.scale(space)
        order = np.inf if self.norm == "inf" else 2
        out = np.linalg.norm(scaled, ord=order, axis=-1)
        return float(out) if np.ndim(out) == 0 else out

    def diameter(self, space: ParamSpace) -> float:
        """``diam(Psi)`` in this ball's norm and units: the L at which nature reaches all of Psi in one step."""
        return float(self.length(space, space.width))

    def reach(self, space: ParamSpace, horizon: int) -> np.ndarray:
        """Fraction of each dimension's range nature can cross in ``horizon`` steps.

        One step moves dimension ``k`` by at most ``L s_k`` (``s = scale(space)``; in either norm the whole
        step may go into one dimension), so over ``T`` steps

            reach_k = min(1, T L s_k / (high_k - low_k)).

        Parameters
        ----------
        space
            Psi.
        horizon
            T, the episode's length in steps.

        Returns
        -------
        numpy.ndarray
            ``reach_k`` per dimension, in [0, 1].

        Examples
        --------
        >>> from tcmdp import Ball, param_space
        >>> Ball(0.001, units="raw").reach(param_space("Pendulum-v1"), 200).round(3).tolist()
        [0.133, 0.133]
        """
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        return np.minimum(1.0, horizon * self.radius * self.scale(space) / space.width)

    def action_to_b(self, x: object, d: int) -> np.ndarray:
        """Map an adversary action ``x in [-1, 1]^d`` to ``b in B(0, L)``.

        ``b = L x`` for L-inf and ``b = L x / max(1, ||x||_2)`` for L2. ``x`` is clipped into
        ``[-1, 1]^d`` first (exploration noise may push it out), so every ``x`` lands in the ball.

        Examples
        --------
        >>> from tcmdp import Ball
        >>> Ball(0.1).action_to_b([1.0, -2.0], 2).tolist()
        [0.1, -0.1]
        >>> Ball(0.1, norm="2").action_to_b([1.0, 1.0], 2).round(4).tolist()
        [0.0707, 0.0707]
        """
        xs = np.clip(as_points(x, d, "adversary action"), -1.0, 1.0)
        if self.norm == "inf":
            return self.radius * xs
        scale = np.maximum(1.0, np.linalg.norm(xs, axis=-1, keepdims=True))
        return self.radius * xs / scale

    def step(self, space: ParamSpace, psi: object, b: object) -> np.ndarray:
        """The step rule ``psi' = proj_Psi(psi + b)``, ``b`` in ball units.

        Raises ``ValueError`` when psi is outside Psi or ``||b|| > L``.

        Examples
        --------
        In normalised units a ball unit is the box's width, so L = 0.1 moves psi by a tenth of each range, and
        the projection keeps it in Psi:

        >>> from tcmdp import Ball, ParamSpace
        >>> space = ParamSpace(["mass", "length"], [0.5, 0.5], [2.0, 2.0], [1.0, 1.0])
        >>> Ball(0.1).step(space, [1.0, 1.95], [0.1, 0.1]).tolist()
        [1.15, 2.0]
        >>> Ball(0.1, units="raw").step(space, [1.0, 1.0], [0.1, -0.1]).tolist()
        [1.1, 0.9]
        """
        p = space.check(psi)
        if not space.contains(p, atol=_TOL * float(np.max(space.width))):
            raise ValueError(f"psi must lie in Psi {space!r}, got {p.tolist()}")
        bb = as_points(b, space.d, "b")
        lengths = np.atleast_1d(self.length(space, bb * self.scale(space)))
        if np.any(lengths > self.radius * (1 + _TOL) + _TOL):
            raise ValueError(
                f"b must lie in the ball of radius {self.radius} ({self.norm} norm), got ||b||={lengths.max()}"
            )
        return self.advance(space, p, bb)

    def check_constrains(self, space: ParamSpace, env: str, name: str = "radius", remedy: str = "") -> None:
        """``ValueError`` when one step of this ball crosses every dimension of Psi whole: nature then reaches
        any psi from any other, and the time constraint is void.

        Parameters
        ----------
        space
            Psi.
        env
            Its env's name, for the message.
        name
            What the radius is called where it was given (``"radius"``, ``"adversary_radius"``).
        remedy
            What else to do, appended to the message's advice (``" (or a RARL method ...)"``).
        """
        one_step = self.radius * self.scale(space) / space.width  # the fraction of each range one step moves
        if (one_step > 1).all():
            widest = float((space.width / self.scale(space)).max())
            raise ValueError(
                f"{name} {self.radius:g} {self.units} lets nature cross all of {env}'s Psi in one step: the time"
                f" constraint is void; give at most {widest:g} {self.units}{remedy}"
            )

    def advance(self, space: ParamSpace, psi: np.ndarray, b: np.ndarray) -> np.ndarray:
        """:meth:`step` without its checks, for a caller that has made them (a simulating nature moving many
        futures at once): ``clip(psi + b * scale, low, high)`` on arrays of shape ``(d,)`` or ``(n, d)``."""
        return np.clip(psi + b * self.scale(space), space.low, space.high)


def neighbours(points: np.ndarray, space: ParamSpace, ball: Ball) -> list[np.ndarray]:
    """For each grid point g, the indices g' with ``||psi_g' - psi_g|| <= L`` (itself included).

    These are the points nature reaches in one step from g on a grid; the TC adversary's
    min runs over them. Distances use the ball's norm and units with a relative tolerance of
    1e-9 so that grid points exactly L apart are neighbours despite rounding.

    Examples
    --------
    On a 5-point grid of a 1-d Psi the points are a quarter of the width apart, so L = 0.25 reaches the
    two adjacent points:

    >>> from tcmdp import Ball, ParamSpace, neighbours
    >>> space = ParamSpace(["mass"], [0.0], [1.0], [0.5])
    >>> [n.tolist() for n in neighbours(space.grid(5), space, Ball(0.25))]
    [[0, 1], [0, 1, 2], [1, 2, 3], [2, 3, 4], [3, 4]]
    """
    pts = space.check(points, "points")
    if pts.ndim != 2:
        raise ValueError(f"points must have shape (G, {space.d}), got {pts.shape}")
    scaled = pts / ball.scale(space)
    order = np.inf if ball.norm == "inf" else 2
    limit = ball.radius * (1 + _TOL) + _TOL
    out = []
    chunk = max(1, 2_000_000 // max(1, len(pts) * space.d))
    for start in range(0, len(pts), chunk):
        block = scaled[start : start + chunk, None, :] - scaled[None, :, :]
        dist = np.linalg.norm(block, ord=order, axis=-1)
        out.extend(np.flatnonzero(row <= limit) for row in dist)
    return out
