"""Lipschitz tools for Theorem 2 of the paper (docs/design.md#solvers).

For a sequence of MDPs ``M_t = (P_t, r_t)`` with ``||P_t(.|s,a) - P_{t+1}(.|s,a)||_1 <= L_P`` and
``|r_t(s,a) - r_{t+1}(s,a)| <= L_r`` (rewards in [0, 1]), Theorem 2 bounds the drift of a fixed policy's return

    |J(pi, M_t0) - J(pi, M_t0+t)| <= L' t,        L' = gamma / (1 - gamma)^2 * L_P + 1 / (1 - gamma) * L_r,

with ``J(pi, M) = sum_s mu(s) v^pi_M(s)`` (the paper's proof bounds this per-step difference; the robust
objective inherits it). A parametric model whose psi moves by at most L per step is such a sequence with
``L_P(L) = max_{g, g' in N_L(g)} max_{s,a} ||P_g(.|s,a) - P_g'(.|s,a)||_1`` and ``L_r(L)`` likewise, computed
exactly on the grid by :func:`lipschitz_constants`.

:func:`theorem2_check` tests one given sequence; :func:`robust_theorem2_check` tests the robust objective ``J^R``
the theorem is stated for, where nature picks the worst time-constrained sequence.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tcmdp import Ball, neighbours
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.neighbourhood import PsiNeighbourhood
from tcmdp.theory.operators import as_policy
from tcmdp.theory.solvers import policy_value


def lipschitz_prime(gamma: float, L_P: float, L_r: float) -> float:
    """Theorem 2's constant ``L' = gamma / (1 - gamma)^2 * L_P + L_r / (1 - gamma)``.

    Parameters
    ----------
    gamma : float
        Discount factor, ``0 <= gamma < 1``.
    L_P : float
        Bound on the one-step L1 change of every kernel row, ``||P_t(.|s,a) - P_{t+1}(.|s,a)||_1 <= L_P``.
    L_r : float
        Bound on the one-step change of every reward, ``|r_t(s,a) - r_{t+1}(s,a)| <= L_r``.

    Returns
    -------
    float
        ``L'``, the bound on the drift of the objective per step.

    Examples
    --------
    Kernels that do not move leave only the rewards' drift, amplified by the horizon ``1 / (1 - gamma)``:

    >>> from tcmdp.theory import lipschitz_prime
    >>> lipschitz_prime(0.9, L_P=0.0, L_r=0.01)
    0.1...
    >>> round(lipschitz_prime(0.9, L_P=0.01, L_r=0.0), 6)
    0.9
    """
    if not 0 <= gamma < 1:
        raise ValueError(f"gamma must satisfy 0 <= gamma < 1, got {gamma!r}")
    return gamma / (1 - gamma) ** 2 * L_P + L_r / (1 - gamma)


def lipschitz_constants(mdp: ParametricMDP, ball: Ball) -> tuple[float, float]:
    """Exact ``(L_P(L), L_r(L))`` of a parametric model on its grid.

    ``L_P(L) = max_{g, g' in N_L(g)} max_{s,a} ||P_g(.|s,a) - P_g'(.|s,a)||_1`` and
    ``L_r(L) = max_{g, g' in N_L(g)} max_{s,a} |r_g(s,a) - r_g'(s,a)|``: the largest one-step change of a kernel
    row and of a reward over all pairs of grid points within ``ball`` of each other.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    ball : Ball
        Nature's one-step reach ``B(0, L)``.

    Returns
    -------
    tuple of float
        ``(L_P, L_r)``.
    """
    nbrs = neighbours(mdp.points, mdp.space, ball)
    blocks = [mdp.block(g) for g in range(mdp.G)]
    r = mdp.reward_full
    L_P = L_r = 0.0
    for g, near in enumerate(nbrs):
        for h in near[near > g]:
            L_P = max(L_P, float(abs(blocks[g] - blocks[h]).sum(axis=1).max()))
            L_r = max(L_r, float(np.abs(r[g] - r[h]).max()))
    return L_P, L_r


@dataclass
class MDPSequence:
    """A sequence of MDPs ``M_t = (P_t, r_t)``, ``t = 0 .. T``, on one state-action space.

    ``L_P`` and ``L_r`` are the constants the sequence was generated to satisfy (the bound's inputs);
    :meth:`observed_constants` measures the realised ones.

    Attributes
    ----------
    kernels : ndarray, shape ``(T + 1, S, A, S)``
        ``P_t(s' | s, a)``.
    rewards : ndarray, shape ``(T + 1, S, A)``
        ``r_t(s, a)``.
    gamma : float
        Discount factor.
    start : ndarray, shape ``(S,)``
        Start distribution ``mu``.
    L_P, L_r : float
        The constants the sequence satisfies by construction.
    """

    kernels: np.ndarray
    rewards: np.ndarray
    gamma: float
    start: np.ndarray
    L_P: float
    L_r: float

    def observed_constants(self) -> tuple[float, float]:
        """The realised constants ``max_t max_{s,a} ||P_{t+1} - P_t||_1`` and ``max_t max_{s,a} |r_{t+1} - r_t|``.

        Returns
        -------
        tuple of float
            ``(L_P, L_r)`` of the sequence as it is (0 for a single MDP).
        """
        dP = np.abs(np.diff(self.kernels, axis=0)).sum(axis=3).max(initial=0.0)
        dr = np.abs(np.diff(self.rewards, axis=0)).max(initial=0.0)
        return float(dP), float(dr)


def random_lipschitz_sequence(
    rng: np.random.Generator, n_states: int, n_actions: int, gamma: float, L_P: float, L_r: float, horizon: int
) -> MDPSequence:
    """A random sequence ``M_0 .. M_T`` satisfying the constants ``L_P``, ``L_r``.

    ``P_{t+1} = (1 - L_P / 2) P_t + (L_P / 2) Q_t`` with a random kernel ``Q_t`` (so
    ``||P_{t+1} - P_t||_1 = (L_P/2) ||Q_t - P_t||_1 <= L_P``) and ``r_{t+1} = clip(r_t + U(-L_r, L_r), 0, 1)``;
    ``P_0`` rows are Dirichlet(1), ``r_0`` uniform on [0, 1], the start distribution uniform.

    Parameters
    ----------
    rng : numpy.random.Generator
        Randomness.
    n_states, n_actions : int
        ``S`` and ``A``.
    gamma : float
        Discount factor.
    L_P : float
        Kernel constant, in ``[0, 2]`` (an L1 distance of distributions).
    L_r : float
        Reward constant, ``>= 0``.
    horizon : int
        ``T``: the sequence has ``T + 1`` MDPs.

    Returns
    -------
    MDPSequence
        The sequence, with ``L_P`` and ``L_r`` recorded.
    """
    if not 0 <= L_P <= 2:
        raise ValueError(f"L_P must lie in [0, 2] (an L1 distance of distributions), got {L_P!r}")
    if L_r < 0:
        raise ValueError(f"L_r must be >= 0, got {L_r!r}")
    S, A = n_states, n_actions
    P = rng.dirichlet(np.ones(S), size=(S, A))
    r = rng.random((S, A))
    kernels, rewards = [P], [r]
    for _ in range(horizon):
        Q = rng.dirichlet(np.ones(S), size=(S, A))
        P = (1 - L_P / 2) * P + (L_P / 2) * Q
        r = np.clip(r + rng.uniform(-L_r, L_r, size=r.shape), 0, 1)
        kernels.append(P)
        rewards.append(r)
    return MDPSequence(np.array(kernels), np.array(rewards), gamma, np.full(S, 1.0 / S), L_P, L_r)


def _grid_index(g: object, G: int, name: str) -> int:
    """``g`` as a grid index in ``[0, G)``, else a ``ValueError`` naming ``name``."""
    if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or not 0 <= int(g) < G:
        raise ValueError(f"{name} must be a grid index in [0, {G}), got {g!r}")
    return int(g)


def model_sequence(
    mdp: ParametricMDP, ball: Ball, horizon: int, rng: np.random.Generator, g0: int | None = None
) -> tuple[MDPSequence, np.ndarray]:
    """The sequence ``M_t = (P_{g_t}, r_{g_t})`` along a random walk ``g_t`` on the psi grid.

    Each step moves to a uniformly random neighbour of ``g_t`` within ``ball`` (itself included), so the sequence
    satisfies the model's exact constants ``L_P(L)``, ``L_r(L)`` (:func:`lipschitz_constants`), which it records.

    Parameters
    ----------
    mdp : ParametricMDP
        The model; its rewards must lie in [0, 1] (Theorem 2's assumption).
    ball : Ball
        Nature's one-step reach ``B(0, L)``.
    horizon : int
        ``T``: the walk has ``T`` steps and ``T + 1`` MDPs.
    rng : numpy.random.Generator
        Randomness of the walk (and of ``g_0`` when not given).
    g0 : int, optional
        The first grid point (default: uniform on the grid).

    Returns
    -------
    tuple
        ``(sequence, path)``: the :class:`MDPSequence` (start distribution the model's) and the grid indices
        ``g_0 .. g_T``, shape ``(T + 1,)``.
    """
    mdp.require_unit_rewards("Theorem 2")
    nbrs = neighbours(mdp.points, mdp.space, ball)
    g = int(rng.integers(mdp.G)) if g0 is None else _grid_index(g0, mdp.G, "g0")
    path = [g]
    for _ in range(horizon):
        g = int(rng.choice(nbrs[g]))
        path.append(g)
    path = np.array(path)
    L_P, L_r = lipschitz_constants(mdp, ball)
    kernels = np.array([mdp.kernel_at(g) for g in path])
    rewards = np.array(mdp.reward_full)[path]
    return MDPSequence(kernels, rewards, mdp.gamma, np.array(mdp.start), L_P, L_r), path


@dataclass
class Theorem2Check:
    """A fixed policy's objective ``J(pi, M_t)`` along a sequence, its worst drift per gap and the bound ``L' t``.

    Attributes
    ----------
    J : ndarray, shape ``(T + 1,)``
        ``J(pi, M_t) = mu . v^pi_{M_t}``.
    gaps : ndarray of int, shape ``(T,)``
        The gaps ``t = 1, ..., T``.
    drift : ndarray, shape ``(T,)``
        ``max_{t0} |J[t0] - J[t0 + t]|`` for each gap ``t``.
    bound : ndarray, shape ``(T,)``
        ``L' t``.
    L_prime : float
        Theorem 2's ``L'`` from the sequence's ``L_P``, ``L_r``.
    """

    J: np.ndarray
    gaps: np.ndarray
    drift: np.ndarray  # max over t0 of |J[t0] - J[t0 + gap]|
    bound: np.ndarray  # L' * gap
    L_prime: float

    @property
    def holds(self) -> bool:
        """Whether ``drift <= L' t`` at every gap (within 1e-9)."""
        return bool(np.all(self.drift <= self.bound + 1e-9))

    @property
    def tightness(self) -> float:
        """Largest ``drift / bound`` over the gaps (1 would mean the bound is attained)."""
        positive = self.bound > 0
        return float(np.max(self.drift[positive] / self.bound[positive], initial=0.0))


def theorem2_check(sequence: MDPSequence, policy: np.ndarray) -> Theorem2Check:
    """Evaluate a fixed policy exactly on every ``M_t`` of a sequence and compare its drift with Theorem 2's bound.

    ``J(pi, M_t) = mu . (I - gamma P_t^pi)^{-1} r_t^pi`` for every ``t``, then the drift
    ``max_{t0} |J(pi, M_t0) - J(pi, M_t0+t)|`` beside ``L' t`` (Theorem 2 for one given sequence: the chain of the
    one-step bounds ``|J(pi, M_t) - J(pi, M_t+1)| <= L'``, appendix Eq. (28) of the paper).

    Parameters
    ----------
    sequence : MDPSequence
        The MDPs; their rewards must lie in [0, 1].
    policy : ndarray
        A vanilla policy: actions ``(S,)`` or probabilities ``(S, A)``.

    Returns
    -------
    Theorem2Check
        ``J[t]``, the drift per gap and the bound.
    """
    rewards = sequence.rewards
    bad = np.argwhere((rewards < 0) | (rewards > 1))
    if bad.size:
        t, s, a = bad[0]
        raise ValueError(f"Theorem 2 needs rewards in [0, 1]: rewards[t={t}, s={s}, a={a}] = {rewards[t, s, a]}")
    T1, S, A, _ = sequence.kernels.shape
    pi = as_policy(policy, 1, S, A)[0]
    P_pi = np.einsum("sa,tsan->tsn", pi, sequence.kernels)
    r_pi = np.einsum("sa,tsa->ts", pi, rewards)
    v = np.linalg.solve(np.eye(S)[None] - sequence.gamma * P_pi, r_pi[..., None])[..., 0]
    J = v @ sequence.start
    gaps = np.arange(1, T1)
    drift = np.array([np.abs(J[k:] - J[:-k]).max() for k in gaps])
    L_prime = lipschitz_prime(sequence.gamma, sequence.L_P, sequence.L_r)
    return Theorem2Check(J, gaps, drift, L_prime * gaps, L_prime)


@dataclass
class RobustTheorem2Check:
    """The robust objective ``J^R(pi, t0 + t)`` from every start psi and its drift beside Theorem 2's ``L' t``.

    ``J_R[t, g0]`` is the worst value ``J(pi, M_{t0 + t})`` over the time-constrained sequences
    ``psi_{t0} = psi_{g0}, psi_{t0+1}, ..., psi_{t0+t}`` whose steps stay in the ball (the paper's ``J^R``, see
    :func:`robust_theorem2_check`); ``first_step[t - 1, g]`` is nature's first move on a worst sequence of ``t``
    steps from ``g``, so :meth:`worst_sequence` rebuilds the minimising sequence itself.

    Attributes
    ----------
    J_R : ndarray, shape ``(T + 1, G)``
        ``J^R(pi, t0 + t)`` for the start ``psi_{t0}`` at grid point ``g0`` (column ``g0``).
    first_step : ndarray of int, shape ``(T, G)``
        Nature's first move on a worst ``t``-step sequence from each grid point (row ``t - 1``).
    gaps : ndarray of int, shape ``(T,)``
        The gaps ``t = 1, ..., T``.
    drift : ndarray, shape ``(T,)``
        ``max_{g0, t1} |J_R[t1, g0] - J_R[t1 + t, g0]|`` for each gap ``t``.
    bound : ndarray, shape ``(T,)``
        ``L' t``.
    L_prime : float
        The constant tested: Theorem 2's ``L'`` unless the caller gave another.
    tol : float
        Round-off allowance of :attr:`holds` (the exact evaluation's error is far below it).
    """

    J_R: np.ndarray
    first_step: np.ndarray
    gaps: np.ndarray
    drift: np.ndarray
    bound: np.ndarray
    L_prime: float
    tol: float

    @property
    def holds(self) -> bool:
        """Whether ``drift <= L' t`` at every gap (within :attr:`tol`)."""
        return bool(np.all(self.drift <= self.bound + self.tol))

    @property
    def ratio(self) -> np.ndarray:
        """``drift / (L' t)`` per gap (0 where the bound is 0), shape ``(T,)``."""
        return bound_ratio(self.drift, self.bound)

    @property
    def tightness(self) -> float:
        """Largest ``drift / (L' t)`` over the gaps (1 means the bound is attained)."""
        return float(self.ratio.max(initial=0.0))

    @property
    def tightest(self) -> tuple[int, int, int]:
        """Where :attr:`tightness` is attained: ``(gap t, first time t1, start g0)``.

        The first such triple if tied; ``(1, 0, 0)`` when nothing drifts (nature cannot move, or ``J`` is flat).
        """
        k = int(np.argmax(self.ratio))
        t = int(self.gaps[k])
        diff = np.abs(self.J_R[:-t] - self.J_R[t:])
        t1, g0 = np.unravel_index(int(np.argmax(diff)), diff.shape)
        return t, int(t1), int(g0)

    def worst_sequence(self, t: int, g0: int) -> np.ndarray:
        """A time-constrained sequence ``g0, g1, ..., gt`` of grid points attaining ``J_R[t, g0]``.

        Parameters
        ----------
        t : int
            Steps, ``0 <= t <= T``.
        g0 : int
            The start grid point ``psi_{t0}``.

        Returns
        -------
        ndarray of int, shape ``(t + 1,)``
            The grid indices; each is a neighbour (in the ball) of the one before, and
            ``J(pi, M_{gt}) = J_R[t, g0]``.
        """
        T, G = self.first_step.shape
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or not 0 <= t <= T:
            raise ValueError(f"t must be an integer in [0, {T}], got {t!r}")
        path = [_grid_index(g0, G, "g0")]
        for left in range(t, 0, -1):
            path.append(int(self.first_step[left - 1, path[-1]]))
        return np.array(path)


def bound_ratio(drift: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """``drift / bound`` elementwise, 0 where the bound is 0 (how much of Theorem 2's bound a drift uses).

    Parameters
    ----------
    drift, bound : ndarray
        Observed drifts and their bounds ``L' t``, of one shape.

    Returns
    -------
    ndarray
        The ratios.
    """
    out = np.zeros_like(drift)
    np.divide(drift, bound, out=out, where=bound > 0)
    return out


def robust_theorem2_check(
    mdp: ParametricMDP, ball: Ball, policy: np.ndarray, horizon: int, L_prime: float | None = None
) -> RobustTheorem2Check:
    """Theorem 2 for the robust objective: the exact ``J^R(pi, t0 + t)`` and its drift beside ``L' t``.

    The paper (Section 6; arXiv:2406.08395) lets nature choose the sequence of MDPs in the set of Eq. (1),

        M^L_t = { {M_t'}_{t'=t0..t} : ||P_t'(.|s,a) - P_t'+1(.|s,a)||_1 <= L_P, |r_t'(s,a) - r_t'+1(s,a)| <= L_r },

    and defines the robust objective of a policy at time ``t`` as the worst return of the stationary MDP
    reached at ``t``, ``J^R(pi, t) = min_{m in M^L_t} E[G(pi, M_t)]``. Theorem 2 then states, for rewards in
    [0, 1] and a vanilla (or stacked) policy,

        |J^R(pi, t0) - J^R(pi, t0 + t)| <= L' t,     L' = gamma / (1 - gamma)^2 L_P + L_r / (1 - gamma),

    proved by chaining the one-step bound ``|J(pi, M_t) - J(pi, M_t+1)| <= L'`` (appendix Eq. (28)) through
    ``|min a - min b| <= sup |a - b|`` (Eq. (33)). On a parametric model the sequences are time-constrained psi
    paths, ``psi_{t'+1}`` in the ball of ``psi_t'``, with ``L_P = L_P(L)``, ``L_r = L_r(L)`` the model's exact
    constants (:func:`lipschitz_constants`). The first MDP is fixed, ``psi_{t0} = psi_{g0}``: were nature free to
    pick it too, ``J^R`` would be the static worst case at every ``t`` and the statement empty. Then

        J^R(pi, t0 + t)[g0] = min_{g in N^t(g0)} J(pi, M_g),

    the minimum over the ``t``-step reach of nature, computed exactly: ``J(pi, M_g) = mu . v^pi_g`` at every grid
    point by a sparse solve (:func:`tcmdp.theory.solvers.policy_value`), then ``t`` min-filters of the TC
    adversary's neighbourhood (:class:`tcmdp.theory.neighbourhood.PsiNeighbourhood`), which also record a
    minimising sequence. The drift is checked between every pair of times ``t1 < t1 + t <= t0 + horizon`` and every
    start; ``J^R`` is non-increasing in ``t`` (nature may stay) and reaches the static worst case
    ``min_g J(pi, M_g)`` once ``N^t(g0)`` covers the grid.

    Parameters
    ----------
    mdp : ParametricMDP
        The model; its rewards must lie in [0, 1] (Theorem 2's assumption).
    ball : Ball
        Nature's one-step reach ``B(0, L)``.
    policy : ndarray
        A vanilla policy: actions ``(S,)`` or probabilities ``(S, A)``. An oracle ``pi(s, psi)`` is refused, since
        Theorem 2 compares one policy on two MDPs.
    horizon : int
        The largest gap ``T >= 1``.
    L_prime : float, optional
        The constant to test instead of Theorem 2's ``L'``: a smaller one shows how close the bound comes to
        being attained (the check then fails where the drift exceeds it).

    Returns
    -------
    RobustTheorem2Check
        ``J_R[t, g0]``, the worst sequences, the drift per gap and the bound ``L' t``.

    Examples
    --------
    Rewards that rise by ``L_r = 0.1`` per grid step, under a kernel that does not depend on psi, attain the bound:
    nature walks psi down one step at a time and ``J`` falls by ``L_r / (1 - gamma) = L'`` per step.

    >>> import numpy as np
    >>> from tcmdp import Ball, ParamSpace
    >>> from tcmdp.theory import ParametricMDP, robust_theorem2_check
    >>> space = ParamSpace(["psi"], [0.0], [1.0])
    >>> kernel = np.full((5, 2, 1, 2), 0.5)
    >>> reward = 0.5 + 0.1 * np.arange(5)[:, None, None] * np.ones((5, 2, 1))
    >>> mdp = ParametricMDP.on_grid(space, 5, kernel, reward, gamma=0.5)
    >>> check = robust_theorem2_check(mdp, Ball(0.25), np.zeros(2, dtype=int), horizon=4)
    >>> check.holds, round(check.L_prime, 6), round(check.tightness, 6)
    (True, 0.2, 1.0)
    >>> check.worst_sequence(4, g0=4).tolist()
    [4, 3, 2, 1, 0]
    """
    mdp.require_unit_rewards("Theorem 2")
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
    pi = np.asarray(policy)
    if pi.shape not in ((mdp.S,), (mdp.S, mdp.A)):
        raise ValueError(
            f"Theorem 2 compares one vanilla policy on two MDPs: policy must have shape ({mdp.S},) or "
            f"({mdp.S}, {mdp.A}), got {pi.shape}"
        )
    if L_prime is None:
        L_prime = lipschitz_prime(mdp.gamma, *lipschitz_constants(mdp, ball))
    elif not L_prime >= 0:
        raise ValueError(f"L_prime must be >= 0, got {L_prime!r}")
    J = policy_value(mdp, pi) @ mdp.start
    nbhd = PsiNeighbourhood(mdp, ball)
    J_R, first_step = [J], []
    for _ in range(horizon):
        worse = nbhd.erode(J_R[-1])
        first_step.append(nbhd.argmin(J_R[-1], worse))
        J_R.append(worse)
    J_R = np.array(J_R)
    gaps = np.arange(1, horizon + 1)
    drift = np.array([np.abs(J_R[:-t] - J_R[t:]).max() for t in gaps])
    # The sparse solve is exact to round-off: allow a few ulps of the values' size.
    tol = 1e-9 * max(1.0, float(np.abs(J).max()))
    return RobustTheorem2Check(J_R, np.array(first_step), gaps, drift, float(L_prime) * gaps, float(L_prime), tol)


def lipschitz_rows(models: dict[str, ParametricMDP], radii: list[float]) -> list[dict[str, Any]]:
    """``L_P(L)``, ``L_r(L)`` (exact on each model's grid) and Theorem 2's ``L'`` for each model and L.

    ``L' = gamma / (1 - gamma)^2 * L_P + L_r / (1 - gamma)`` (:func:`lipschitz_prime`) from the constants of
    :func:`lipschitz_constants`, beside the range ``1 / (1 - gamma)`` of ``J`` for rewards in [0, 1].

    Parameters
    ----------
    models : dict of str to ParametricMDP
        The models, by name.
    radii : list of float
        Nature's one-step reaches ``L`` (one ``Ball(L)`` each).

    Returns
    -------
    list of dict
        One row per model and radius: ``"model"``, ``"gamma"``, ``"L"``, ``"L_P"``, ``"L_r"``, ``"L'"`` and
        ``"J range"`` (``1 / (1 - gamma)``).
    """
    rows = []
    for name, mdp in models.items():
        for L in radii:
            L_P, L_r = lipschitz_constants(mdp, Ball(L))
            rows.append(
                {
                    "model": name,
                    "gamma": mdp.gamma,
                    "L": L,
                    "L_P": L_P,
                    "L_r": L_r,
                    "L'": lipschitz_prime(mdp.gamma, L_P, L_r),
                    "J range": 1 / (1 - mdp.gamma),
                }
            )
    return rows


def theorem2_summary(label: str, check: Any, horizon_value: float) -> dict[str, Any]:
    """One row: does the bound hold, its tightness, the ratio at the first and last gaps, and where it is vacuous.

    The tightness is ``max_t drift / bound`` with ``bound = L' t``; the bound is vacuous from the first gap where
    it reaches the range of J (``1/(1-gamma)``: beyond it the bound says nothing).

    Parameters
    ----------
    label : str
        The sequence's name, the row's ``"sequence"``.
    check : Theorem2Check or RobustTheorem2Check
        Theorem 2's check of one sequence (or of the robust objective).
    horizon_value : float
        The range of ``J``, ``1 / (1 - gamma)`` for rewards in [0, 1].

    Returns
    -------
    dict
        ``"sequence"``, ``"L'"``, ``"holds"``, ``"max ratio"`` (the tightness), ``"ratio t=1"``, ``"ratio last t"``
        (``drift / bound``, 0 where the bound is 0), ``"max drift"`` and ``"vacuous from t"`` (the first gap with
        ``L' t >= horizon_value``, ``None`` if there is none).
    """
    vacuous = np.nonzero(check.bound >= horizon_value)[0]
    ratio = np.divide(check.drift, check.bound, out=np.zeros_like(check.drift), where=check.bound > 0)
    return {
        "sequence": label,
        "L'": check.L_prime,
        "holds": check.holds,
        "max ratio": check.tightness,
        "ratio t=1": float(ratio[0]),
        "ratio last t": float(ratio[-1]),
        "max drift": float(check.drift.max()),
        "vacuous from t": int(check.gaps[vacuous[0]]) if vacuous.size else None,
    }


def extremal_sequence(gamma: float, L_P: float, L_r: float, horizon: int) -> MDPSequence:
    """A two-state sequence built to push Theorem 2's bound.

    From the start state (reward ``r_t = 1 - t L_r``) the chance of falling for ever into a zero-reward absorbing
    state grows by ``L_P / 2`` per step, ``P_t(1 | 0) = t L_P / 2``, so each step moves that kernel row by exactly
    ``L_P`` in L1 and the reward by exactly ``L_r`` (until the chance reaches 1 and the reward 0, where they are
    clipped). One action; the start distribution is the start state.

    Parameters
    ----------
    gamma : float
        Discount factor.
    L_P : float
        Kernel constant: the L1 change of the start state's kernel row per step.
    L_r : float
        Reward constant: the change of the start state's reward per step.
    horizon : int
        ``T``: the sequence has ``T + 1`` MDPs.

    Returns
    -------
    MDPSequence
        Kernels ``(T + 1, 2, 1, 2)`` and rewards ``(T + 1, 2, 1)``, with ``L_P`` and ``L_r`` recorded.
    """
    t = np.arange(horizon + 1)
    fall = np.minimum(1.0, t * L_P / 2)
    kernels = np.zeros((horizon + 1, 2, 1, 2))
    kernels[:, 0, 0, 0], kernels[:, 0, 0, 1], kernels[:, 1, 0, 1] = 1 - fall, fall, 1.0
    rewards = np.zeros((horizon + 1, 2, 1))
    rewards[:, 0, 0] = np.clip(1.0 - t * L_r, 0.0, 1.0)
    return MDPSequence(kernels, rewards, gamma, np.array([1.0, 0.0]), L_P, L_r)
