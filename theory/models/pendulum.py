"""The discretised pendulum: gymnasium Pendulum-v1's dynamics with psi = (mass, length).

Dynamics (gymnasium ``PendulumEnv.step``, g = 10, dt = 0.05, max_speed = 8, max_torque = 2):

    thdot' = clip(thdot + (3 g / (2 l) sin th + 3 / (m l^2) u) dt, -8, 8),     th' = th + thdot' dt,

with Psi = ``tcmdp.param_space("Pendulum-v1")`` (mass and length in [0.5, 2.0]), so theory and deep share psi.

Discretisation (our choices, documented here and in docs/theory.md):

- states: ``n_theta`` angles ``th_j = -pi + 2 pi j / n_theta`` (periodic: th wraps) times ``n_thdot`` speeds
  ``linspace(-8, 8, n_thdot)``; state ``s = j * n_thdot + i``;
- actions: ``n_torque`` torques ``linspace(-2, 2, n_torque)``;
- next states: ``(th', thdot')`` is spread onto the 4 surrounding grid states with bilinear weights (periodic in
  th), so each (s, a) has 4 successors and the expected successor coordinates equal ``(th', thdot')`` exactly
  (up to the angle wrap);
- reward: gymnasium's cost ``c = angle_normalize(th)^2 + 0.1 thdot^2 + 0.001 u^2`` of the current state and
  torque, rescaled to ``r = 1 - c / c_max`` with ``c_max = pi^2 + 0.1 * 8^2 + 0.001 * 2^2``, so ``r in [0, 1]``
  (an affine map of gymnasium's reward ``-c = c_max (r - 1)``: the same optimal policies; a discounted value
  ``J`` maps back to gymnasium's discounted return ``c_max * (J - 1 / (1 - gamma)) <= 0``);
- start distribution: uniform over grid states with ``|thdot| <= 1`` (gymnasium resets to th ~ U(-pi, pi),
  thdot ~ U(-1, 1));
- nominal psi: Pendulum-v1's ``(mass, length) = (1, 1)``. The psi grid ``linspace(0.5, 2, n_psi)`` per dimension
  contains 1 only when ``n_psi - 1`` is a multiple of 3 (4, 7, 10, 13, ... points). Elsewhere
  :meth:`ParametricMDP.nominal_index` (the nominal kernel of :class:`SaRect` and :func:`covering_l1_budget`, and
  the nominal-psi policies of the notebooks) takes the grid point nearest to it: with the default 11 points
  (spacing 0.15) that is ``(0.95, 0.95)``, 0.05 below the nominal in each dimension (a third of a grid step,
  1/30 of the range), while deep's TD3 trains at ``(1, 1)`` itself. ``n_psi=10`` or ``13`` puts ``(1, 1)`` on
  the grid; the default stays 11 because the benchmarks, notebooks and sweep are measured on it;
- grid refinement: the model offers a coarser grid of itself (:class:`tcmdp.theory.mdp.Coarsening`), with
  ``(n - 1) // 2 + 1`` points per state axis (:func:`coarser_config`, down to ``MIN_POINTS``), whose values reach
  the finer grid by bilinear interpolation (:func:`upsample_value`), so that ``solve`` can start from its answer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import RegularGridInterpolator

from tcmdp import param_space
from tcmdp.memory import require_memory
from tcmdp.theory.mdp import Coarsening, ParametricMDP

GRAVITY, DT, MAX_SPEED, MAX_TORQUE = 10.0, 0.05, 8.0, 2.0
MAX_COST = np.pi**2 + 0.1 * MAX_SPEED**2 + 0.001 * MAX_TORQUE**2


@dataclass
class PendulumConfig:
    """Grid sizes of the discretised pendulum (the benchmark's setting by default).

    Each field's docstring is also its ``tcmdp theory solve`` option's help (:mod:`tcmdp.options`).
    """

    n_theta: int = 41
    """Angle grid points (a periodic grid)."""
    n_thdot: int = 41
    """Speed grid points, ``linspace(-8, 8, n_thdot)``."""
    n_torque: int = 9
    """Torque grid points (the actions), ``linspace(-2, 2, n_torque)``."""
    n_psi: int | tuple[int, int] = 11
    """Grid points per psi dimension (the pendulum's mass and length: ``linspace(0.5, 2, n_psi)``).

    The default 11 misses the nominal ``(1, 1)`` (its nearest grid point is ``(0.95, 0.95)``); 10 or 13 contain
    it."""
    gamma: float = 0.99
    """Discount factor."""


@dataclass(frozen=True)
class PendulumGrid:
    """The state and torque grids, and the maps between grid states and ``(th, thdot)`` / observations.

    State ``s = j * n_thdot + i`` is ``(theta[j], thdot[i])``.

    Attributes
    ----------
    theta : ndarray, shape ``(n_theta,)``
        Angles ``-pi + 2 pi j / n_theta``.
    thdot : ndarray, shape ``(n_thdot,)``
        Speeds.
    torque : ndarray, shape ``(n_torque,)``
        Torques, one per action.
    """

    theta: np.ndarray
    thdot: np.ndarray
    torque: np.ndarray

    @property
    def n_states(self) -> int:
        """``S = n_theta * n_thdot``."""
        return len(self.theta) * len(self.thdot)

    def coords(self, s: np.ndarray | int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(th, thdot)`` of grid states.

        Parameters
        ----------
        s : int or ndarray of int, optional
            States (default: all, in order).

        Returns
        -------
        tuple of ndarray
            ``(th, thdot)``, each of the shape of ``s``.
        """
        s = np.arange(self.n_states) if s is None else np.asarray(s)
        j, i = np.divmod(s, len(self.thdot))
        return self.theta[j], self.thdot[i]

    def state_index(self, th: np.ndarray | float, thdot: np.ndarray | float) -> np.ndarray:
        """The nearest grid state of ``(th, thdot)`` (th wraps, thdot is clipped to [-8, 8]).

        Parameters
        ----------
        th, thdot : float or ndarray
            Angle and speed (broadcast together).

        Returns
        -------
        ndarray of int
            States ``s``.
        """
        dth = 2 * np.pi / len(self.theta)
        j = np.rint((np.mod(np.asarray(th) + np.pi, 2 * np.pi)) / dth).astype(int) % len(self.theta)
        dw = (self.thdot[-1] - self.thdot[0]) / (len(self.thdot) - 1)
        i = np.clip(np.rint((np.asarray(thdot) - self.thdot[0]) / dw).astype(int), 0, len(self.thdot) - 1)
        return j * len(self.thdot) + i

    def spread(self, th: np.ndarray, thdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The 4 grid states around ``(th, thdot)`` and their bilinear weights (periodic in th, thdot clipped).

        The model's next-state rule (module docstring): a successor ``(th', thdot')`` of the dynamics is the
        distribution ``sum_k weights[..., k] delta(states[..., k])``, whose mean coordinates are ``(th', thdot')``.

        Parameters
        ----------
        th, thdot : ndarray
            Angles (any real number: they wrap) and speeds, broadcast together.

        Returns
        -------
        tuple of ndarray
            ``(states, weights)``, each of the broadcast shape with a last axis of 4.
        """
        n_theta, n_thdot = len(self.theta), len(self.thdot)
        x = np.mod(th + np.pi, 2 * np.pi) / (2 * np.pi / n_theta)
        j0 = np.floor(x).astype(np.int64)
        fx = x - j0
        j0 %= n_theta
        j1 = (j0 + 1) % n_theta
        y = (thdot + MAX_SPEED) / (2 * MAX_SPEED / (n_thdot - 1))
        i0 = np.clip(np.floor(y).astype(np.int64), 0, n_thdot - 2)
        fy = np.clip(y - i0, 0.0, 1.0)
        n = n_thdot
        states = np.stack([j0 * n + i0, j1 * n + i0, j0 * n + i0 + 1, j1 * n + i0 + 1], axis=-1)
        weights = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=-1)
        return states, weights

    def observations(self) -> np.ndarray:
        """Pendulum-v1 observations of every grid state.

        Returns
        -------
        ndarray, shape ``(S, 3)``
            ``[cos th, sin th, thdot]`` per state.
        """
        th, w = self.coords()
        return np.stack([np.cos(th), np.sin(th), w], axis=1)


def pendulum_step(th, thdot, u, mass, length):
    """One gymnasium Pendulum-v1 step (module docstring for the equations).

    Parameters
    ----------
    th, thdot : float or ndarray
        Angle and speed.
    u : float or ndarray
        Torque.
    mass, length : float or ndarray
        psi.

    Returns
    -------
    tuple
        ``(th', thdot')`` (arrays broadcast; th' is not wrapped).
    """
    new_thdot = thdot + (3 * GRAVITY / (2 * length) * np.sin(th) + 3.0 / (mass * length**2) * u) * DT
    new_thdot = np.clip(new_thdot, -MAX_SPEED, MAX_SPEED)
    return th + new_thdot * DT, new_thdot


def angle_normalize(x):
    """Gymnasium's angle wrap ``((x + pi) mod 2 pi) - pi``.

    Parameters
    ----------
    x : float or ndarray
        Angles.

    Returns
    -------
    float or ndarray
        The angles in ``[-pi, pi)``.
    """
    return ((x + np.pi) % (2 * np.pi)) - np.pi


def make_pendulum(config: PendulumConfig | None = None) -> ParametricMDP:
    """Build the discretised pendulum as a sparse :class:`ParametricMDP` (module docstring for the model).

    Parameters
    ----------
    config : PendulumConfig, optional
        Grid sizes and gamma (default: ``PendulumConfig()``, 41x41 states, 9 torques, 11x11 psi).

    Returns
    -------
    ParametricMDP
        The model on ``param_space("Pendulum-v1")``; ``info["grid"]`` is its :class:`PendulumGrid`,
        ``info["config"]`` the config, and ``coarsening`` the grid of :func:`coarser_config` (None if there is none).

    Raises
    ------
    ValueError
        If a grid size is below 2 or the model would not fit in the available memory.
    """
    cfg = config or PendulumConfig()
    for name in ("n_theta", "n_thdot", "n_torque"):
        if int(getattr(cfg, name)) < 2:
            raise ValueError(f"{name} must be >= 2, got {getattr(cfg, name)!r}")
    space = param_space("Pendulum-v1")
    grid = PendulumGrid(
        theta=-np.pi + 2 * np.pi * np.arange(cfg.n_theta) / cfg.n_theta,
        thdot=np.linspace(-MAX_SPEED, MAX_SPEED, cfg.n_thdot),
        torque=np.linspace(-MAX_TORQUE, MAX_TORQUE, cfg.n_torque),
    )
    n_psi = (cfg.n_psi,) * 2 if np.isscalar(cfg.n_psi) else tuple(cfg.n_psi)
    points = space.grid(n_psi)
    S, A, G = grid.n_states, cfg.n_torque, len(points)
    require_memory(pendulum_bytes(cfg), f"the pendulum {cfg.n_theta}x{cfg.n_thdot}x{A} with a {n_psi} psi grid")
    n_rows = G * S * A
    # Filled in place, a few psi points at a time, so that the temporaries stay a small fraction of the kernel.
    index = np.int32 if 4 * n_rows < 2**31 else np.int64  # one dtype for both, or scipy copies to match them
    probs = np.empty(4 * n_rows)
    cols = np.empty(4 * n_rows, dtype=index)
    chunk = max(1, _CHUNK_ROWS // (S * A))
    for lo in range(0, G, chunk):
        hi = min(G, lo + chunk)
        c, p = _bilinear(grid, points[lo:hi], lo * S)
        cols[4 * lo * S * A : 4 * hi * S * A] = c
        probs[4 * lo * S * A : 4 * hi * S * A] = p
    kernel = sp.csr_matrix((probs, cols, np.arange(0, 4 * n_rows + 1, 4, dtype=index)), shape=(n_rows, G * S))
    kernel.has_canonical_format = True
    th, w = grid.coords()
    cost = angle_normalize(th)[:, None] ** 2 + 0.1 * w[:, None] ** 2 + 0.001 * grid.torque[None, :] ** 2
    reward = 1.0 - cost / MAX_COST
    start = (np.abs(w) <= 1.0 + 1e-12).astype(float)
    if not start.any():  # Pendulum-v1 starts at |thdot| <= 1
        raise ValueError(f"n_thdot={cfg.n_thdot} puts no speed grid point in [-1, 1] for the start distribution")
    start /= start.sum()
    coarse = coarser_config(cfg)
    return ParametricMDP(
        space,
        points,
        kernel,
        reward,
        cfg.gamma,
        start=start,
        grid_shape=n_psi,
        info={"model": "pendulum", "grid": grid, "config": cfg},
        coarsening=None if coarse is None else Coarsening(partial(make_pendulum, coarse), upsample_value),
    )


_CHUNK_ROWS = 1 << 16  # kernel rows built per chunk (a few MB of temporaries)

MIN_POINTS = 11  # the coarsest state grid per axis that grid refinement solves (docs/theory.md: why 11)


def coarser_config(config: PendulumConfig) -> PendulumConfig | None:
    """The config of the pendulum's coarser grid for grid refinement, or None below ``MIN_POINTS`` points per axis.

    Parameters
    ----------
    config : PendulumConfig
        The fine grid's config.

    Returns
    -------
    PendulumConfig or None
        ``config`` with ``(n - 1) // 2 + 1`` points per state axis (same torques, psi grid and gamma).
    """
    a, b = ((int(n) - 1) // 2 + 1 for n in (config.n_theta, config.n_thdot))
    return replace(config, n_theta=a, n_thdot=b) if min(a, b) >= MIN_POINTS else None


def upsample_value(coarse: ParametricMDP, v: np.ndarray, fine: ParametricMDP) -> np.ndarray:
    """A pendulum value on ``coarse``'s state grid, interpolated bilinearly onto ``fine``'s (same psi grid).

    ``v_fine[g, (theta, thdot)] = bilinear(v[g])(theta, thdot)``, periodic in theta.

    Parameters
    ----------
    coarse, fine : ParametricMDP
        Pendulums from :func:`make_pendulum` with the same psi grid.
    v : ndarray, shape ``(G, S_coarse)``
        The value on ``coarse``.

    Returns
    -------
    ndarray, shape ``(G, S_fine)``
        The interpolated value.
    """
    if coarse.G != fine.G:
        raise ValueError(f"the two pendulums must share their psi grid, got G={coarse.G} and G={fine.G}")
    gc, gf = coarse.info["grid"], fine.info["grid"]
    v = np.asarray(v, dtype=float).reshape(coarse.G, len(gc.theta), len(gc.thdot))
    theta = np.append(gc.theta, gc.theta[0] + 2 * np.pi)  # wrap: the last column interpolates towards the first
    th, w = np.meshgrid(gf.theta, gf.thdot, indexing="ij")
    points = np.stack([th.ravel(), w.ravel()], axis=1)
    return np.stack([RegularGridInterpolator((theta, gc.thdot), np.concatenate([vg, vg[:1]]))(points) for vg in v])


def pendulum_bytes(config: PendulumConfig) -> int:
    """Estimated peak memory of building and solving the pendulum of ``config``, in bytes.

    The kernel holds 4 successors per (psi, s, a) row at 12 bytes each (float64 + int32) plus an int64 row
    pointer; the solvers add about six float64 arrays of one entry per row (the backup ``W`` and its erosion
    and transposes) and, for policy iteration, the chain's matrix ``I - gamma P_d`` (5 entries per G*S row, 12
    bytes each, and a row pointer) and BiCGSTAB's ten vectors on the G*S unknowns.

    Parameters
    ----------
    config : PendulumConfig
        Grid sizes.

    Returns
    -------
    int
        The estimate in bytes.
    """
    n_psi = (config.n_psi,) * 2 if np.isscalar(config.n_psi) else tuple(config.n_psi)
    G, S, A = int(np.prod(n_psi)), int(config.n_theta) * int(config.n_thdot), int(config.n_torque)
    rows = G * S * A
    return rows * (4 * 12 + 8) + 6 * 8 * rows + (5 * 12 + 8 + 10 * 8) * G * S


def _bilinear(grid: PendulumGrid, points: np.ndarray, offset: int):
    """Sorted successor columns and bilinear weights of the rows of the psi ``points`` (row order (g, a, s))."""
    th, w = grid.coords()
    S = grid.n_states
    mass, length = points[:, 0, None, None], points[:, 1, None, None]
    new_th, new_w = pendulum_step(th[None, None, :], w[None, None, :], grid.torque[None, :, None], mass, length)
    cols, probs = grid.spread(new_th, new_w)
    cols += (offset + np.arange(len(points)) * S)[:, None, None, None]
    order = np.argsort(cols, axis=-1)  # canonical CSR (sorted columns) avoids a re-sort in validation
    return np.take_along_axis(cols, order, axis=-1).ravel(), np.take_along_axis(probs, order, axis=-1).ravel()


def tabular_policy(
    mdp: ParametricMDP,
    policy: Callable[[np.ndarray], np.ndarray],
    oracle: bool = False,
    mode: str = "interpolate",
) -> np.ndarray:
    """Turn a Pendulum-v1 policy ``pi(obs) -> torque`` into a tabular policy on the model's grid.

    ``policy`` takes a batch of observations, shape ``(N, 3)`` = ``[cos th, sin th, thdot]`` (or ``(N, 5)`` with
    the normalised psi ``u = (mass, length)`` appended when ``oracle``, deep's Oracle observation), and returns
    ``N`` torques. ``mode="nearest"`` puts all mass on the nearest grid torque; ``"interpolate"`` splits it
    between the two neighbouring grid torques so that the mean torque is the policy's (clipped to [-2, 2]).

    Parameters
    ----------
    mdp : ParametricMDP
        A pendulum from :func:`make_pendulum`.
    policy : callable
        ``policy(obs) -> torques`` on a batch of observations.
    oracle : bool
        Append the normalised psi to the observations and return a psi-dependent policy.
    mode : str
        ``"interpolate"`` or ``"nearest"``.

    Returns
    -------
    ndarray
        ``pi[s, a]`` of shape ``(S, A)``, or ``pi[g, s, a]`` of shape ``(G, S, A)`` when ``oracle``.
    """
    if mode not in ("nearest", "interpolate"):
        raise ValueError(f"mode must be 'nearest' or 'interpolate', got {mode!r}")
    grid: PendulumGrid = mdp.info["grid"]
    obs = grid.observations()
    if oracle:
        u = mdp.space.normalize(mdp.points)
        obs = np.concatenate([np.repeat(obs[None], mdp.G, 0), np.repeat(u[:, None, :], len(obs), 1)], axis=2)
        obs = obs.reshape(-1, 5)
    torque = np.clip(np.asarray(policy(obs), dtype=float).reshape(-1), -MAX_TORQUE, MAX_TORQUE)
    if torque.shape[0] != obs.shape[0]:
        raise ValueError(f"policy must return one torque per observation ({obs.shape[0]}), got {torque.shape}")
    A = len(grid.torque)
    pos = (torque + MAX_TORQUE) / (2 * MAX_TORQUE) * (A - 1)
    out = np.zeros((len(torque), A))
    if mode == "nearest":
        out[np.arange(len(torque)), np.rint(pos).astype(int)] = 1.0
    else:
        k0 = np.clip(np.floor(pos).astype(int), 0, A - 2)
        frac = pos - k0
        np.add.at(out, (np.arange(len(torque)), k0), 1 - frac)
        np.add.at(out, (np.arange(len(torque)), k0 + 1), frac)
    return out.reshape(mdp.G, mdp.S, A) if oracle else out
