"""A random factor model (Goyal & Grand-Clement 2018 style) for property tests.

``P_psi(. | s, a) = sum_i w_i(u) F_i(. | s, a)`` with one random factor kernel ``F_i`` per vertex of Psi and
``w(u)`` the multilinear (barycentric) weights of ``u = normalize(psi)`` on the unit cube's vertices, so
``P_psi`` is a convex combination of the factors, equals ``F_i`` at vertex i, and is Lipschitz in psi.
Rewards are random in [0, 1], optionally mixed over psi the same way.
"""

from __future__ import annotations

import itertools

import numpy as np

from tcmdp import ParamSpace
from tcmdp.theory.mdp import ParametricMDP


def vertex_weights(u: np.ndarray) -> np.ndarray:
    """Multilinear weights ``w_i(u) = prod_k (u_k if bit_k(i) else 1 - u_k)`` of the unit cube's vertices.

    Parameters
    ----------
    u : ndarray, shape ``(n, d)`` or ``(d,)``
        Points of ``[0, 1]^d``.

    Returns
    -------
    ndarray, shape ``(n, 2^d)``
        The weights; each row sums to 1 and vertex i's row is ``e_i``.
    """
    u = np.atleast_2d(u)
    bits = np.array(list(itertools.product((0, 1), repeat=u.shape[1])))
    return np.prod(np.where(bits[None, :, :] == 1, u[:, None, :], 1 - u[:, None, :]), axis=2)


def random_factor_mdp(
    rng: np.random.Generator,
    n_states: int = 4,
    n_actions: int = 2,
    d: int = 1,
    n_psi: int | tuple[int, ...] = 3,
    gamma: float = 0.9,
    density: float = 1.0,
    psi_reward: bool = True,
) -> ParametricMDP:
    """A random dense parametric MDP on ``[0, 1]^d`` with factor kernels (see the module docstring).

    ``P_psi(. | s, a) = sum_i w_i(psi) F_i(. | s, a)`` with :func:`vertex_weights` ``w``.

    Parameters
    ----------
    rng : numpy.random.Generator
        Randomness.
    n_states, n_actions : int
        ``S`` and ``A``.
    d : int
        Dimension of psi.
    n_psi : int or tuple of int
        Grid points per psi dimension.
    gamma : float
        Discount factor.
    density : float
        Probability that a successor is in a factor row's support (at least one always is).
    psi_reward : bool
        Mix per-vertex random rewards over psi like the kernels (else one reward ``r[s, a]`` for every psi).

    Returns
    -------
    ParametricMDP
        The model, dense kernel, rewards in [0, 1], uniform start.
    """
    space = ParamSpace([f"psi{k}" for k in range(d)], [0.0] * d, [1.0] * d)
    shape = (int(n_psi),) * d if np.isscalar(n_psi) else tuple(n_psi)
    points = space.grid(shape)
    kernel, reward = factor_arrays(rng, (), n_states, n_actions, vertex_weights(space.normalize(points)), density)
    return ParametricMDP(
        space,
        points,
        kernel,
        reward if psi_reward else reward[0],
        gamma,
        grid_shape=shape,
        info={"model": "factor"},
    )


def factor_arrays(
    rng: np.random.Generator, size: tuple[int, ...], n_states: int, n_actions: int, w: np.ndarray, density: float
) -> tuple[np.ndarray, np.ndarray]:
    """Random factor kernels and rewards mixed by the vertex weights ``w`` (module docstring), for ``size`` models.

    Parameters
    ----------
    rng : numpy.random.Generator
        Randomness.
    size : tuple of int
        Leading model axes (``()``: one model).
    n_states, n_actions : int
        ``S`` and ``A``.
    w : ndarray, shape ``(G, 2^d)``
        :func:`vertex_weights` of the grid points.
    density : float
        Probability that a successor is in a factor row's support (at least one always is).

    Returns
    -------
    tuple of ndarray
        ``(kernel, reward)`` of shapes ``size + (G, S, A, S)`` and ``size + (G, S, A)``; ``reward[..., 0, :, :]``
        is the first vertex's reward, the psi-independent choice.
    """
    S, A, n_f = n_states, n_actions, w.shape[1]
    raw = rng.random((*size, n_f, S, A, S)) * (rng.random((*size, n_f, S, A, S)) < density)
    raw[..., 0] += (raw.sum(axis=-1) == 0) * 1.0  # keep every row non-empty
    factors = raw / raw.sum(axis=-1, keepdims=True)
    kernel = np.einsum("gi,...isat->...gsat", w, factors)
    kernel /= kernel.sum(axis=-1, keepdims=True)  # exact row sums after the mixing's rounding
    rewards = rng.random((*size, n_f, S, A))
    # Grid point 0 is vertex 0 (weights e_0), so reward[..., 0, :, :] is that vertex's reward exactly.
    return kernel, np.clip(np.einsum("gi,...isa->...gsa", w, rewards), 0, 1)
