"""Robust Bellman operators on a :class:`ParametricMDP`, as pure functions of arrays (docs/design.md#formulations).

Every operator starts from the one-step backup computed once for every psi (one sparse mat-vec):

    W[g, s, a] = r[g, s, a] + gamma * sum_s' P_g(s' | s, a) v[g, s'].

- nominal, at every psi at once:  ``(T v)[g, s] = max_a W[g, s, a]``;
- psi-rectangular (nature picks any grid psi per (s, a) and step):  ``(T v)[s] = max_a min_g W[g, s, a]`` with
  ``v`` independent of psi;
- time-constrained (the paper's TC operator on the augmented state (s, psi), Theorem 1):
  ``"sa"`` timing (nature sees the action, the paper's Algorithm 1):
  ``(T v)[g, s] = max_a min_{g' in N(g)} W[g', s, a]``;
  ``"s"`` timing (nature commits first; a matrix game per (g, s), solved by LP):
  ``(T v)[g, s] = max_{x in simplex(A)} min_{g' in N(g)} sum_a x_a W[g', s, a]``;
- classic sa-rectangular L1 / KL balls around a nominal kernel ``p0``:
  ``(T v)[s] = max_a r[s, a] + gamma * min_{p in ball(p0(s, a))} p . v``.

``W`` is never recomputed per neighbour: the TC adversary is a min-filter over the psi grid applied to ``W``.
"""

from __future__ import annotations

import numpy as np

from tcmdp.theory.inner import PaddedRows, kl_worst, l1_worst, matrix_game
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.neighbourhood import PsiNeighbourhood

TIMINGS = ("sa", "s")
BALL_KINDS = ("l1", "kl")


class Greedy:
    """The decisions behind a backup ``(T v)[g, s] = max_a E[g, s, a]``, computed only when asked for.

    ``actions[g, s] = argmax_a E[g, s, a]``; for a TC backup (``E = erode(W)``) ``nature[g, s]`` is a g' in
    ``N(g)`` with ``W[g', s, actions[g, s]] = (T v)[g, s]``. Value iteration never asks, so it pays for neither.

    Parameters
    ----------
    e : ndarray, shape ``(G, S, A)``, or None
        The array maximised over ``a``; None for a TC backup whose ``E = erode(w)`` was never stored.
    tv : ndarray, shape ``(G, S)``
        ``T v``.
    w : ndarray, shape ``(G, S, A)``, optional
        The one-step backup ``W`` (TC backups: nature's choice is read from it).
    nbhd : PsiNeighbourhood, optional
        The TC neighbourhood (TC backups).
    actions : ndarray of int, shape ``(G, S)``, optional
        The agent's actions when already computed.

    Attributes
    ----------
    hint : ndarray of int, shape ``(G, S)``, or None
        A guess of :attr:`nature` (an earlier backup's, same neighbourhood), set by a solver before it asks:
        kept wherever it attains the min, so only the other entries search ``N(g)``
        (:meth:`tcmdp.theory.neighbourhood.PsiNeighbourhood.argmin`).
    """

    def __init__(
        self,
        e: np.ndarray | None,
        tv: np.ndarray,
        w: np.ndarray | None = None,
        nbhd=None,
        actions: np.ndarray | None = None,
    ) -> None:
        self._e, self._tv, self._w, self._nbhd = e, tv, w, nbhd  # e=None: E = erode(w), recomputed if asked
        self._actions: np.ndarray | None = actions
        self._nature: np.ndarray | None = None
        self.hint: np.ndarray | None = None

    @property
    def adversarial(self) -> bool:
        """Whether nature moves in this backup (a TC backup), so that :attr:`nature` exists."""
        return self._nbhd is not None

    @property
    def actions(self) -> np.ndarray:
        """The agent's greedy actions ``a*[g, s] = argmax_a E[g, s, a]``, shape ``(G, S)`` (computed once)."""
        if self._actions is None:
            e = self._e
            self._actions = self._nbhd.erode_max(self._w, arg=True) if e is None else e.argmax(axis=-1)
        return self._actions

    @property
    def nature(self) -> np.ndarray:
        """Nature's choice ``g'*[g, s]`` in ``N(g)`` at the agent's action, shape ``(G, S)`` (TC backups only)."""
        if self._nature is None:
            self._nature = self._nbhd.argmin(self._w, self._tv, action=self.actions, hint=self.hint)
        return self._nature


def as_policy(policy: np.ndarray, G: int, S: int, A: int) -> np.ndarray:
    """Normalise an agent policy to probabilities ``pi[g, s, a]`` of shape ``(G, S, A)``.

    A policy without a g axis is a vanilla policy ``pi(s)`` and is broadcast over psi.

    Parameters
    ----------
    policy : ndarray
        Deterministic actions ``(S,)`` or ``(G, S)`` (integers) or probabilities ``(S, A)`` or ``(G, S, A)``.
    G, S, A : int
        Grid points, states and actions of the model.

    Returns
    -------
    ndarray, shape ``(G, S, A)``
        ``pi(a | g, s)`` (a read-only broadcast view where the input had no g axis).

    Raises
    ------
    ValueError
        On a shape mismatch, an action outside ``[0, A)`` or a row that is not a distribution.
    """
    pi = np.asarray(policy)
    if pi.shape in ((S,), (G, S)) and np.issubdtype(pi.dtype, np.integer):
        bad = np.flatnonzero((pi < 0) | (pi >= A))
        if bad.size:
            raise ValueError(f"policy action at flat index {bad[0]} is {pi.ravel()[bad[0]]}, outside [0, {A})")
        return np.broadcast_to(np.eye(A)[pi], (G, S, A))
    if pi.shape not in ((S, A), (G, S, A)):
        raise ValueError(f"policy must have shape ({S},), ({G}, {S}), ({S}, {A}) or ({G}, {S}, {A}), got {pi.shape}")
    pi = pi.astype(float)
    rows = pi.reshape(-1, A)
    bad = np.flatnonzero(~np.isfinite(rows).all(axis=1) | (rows < 0).any(axis=1) | (np.abs(rows.sum(1) - 1) > 1e-9))
    if bad.size:
        where = np.unravel_index(bad[0], pi.shape[:-1])
        raise ValueError(f"policy row {tuple(int(i) for i in where)} is not a distribution: {rows[bad[0]]}")
    return np.broadcast_to(pi, (G, S, A))


def bellman(mdp: ParametricMDP, v: np.ndarray) -> tuple[np.ndarray, Greedy]:
    """Nominal Bellman optimality operator at every psi: ``(T v)[g, s] = max_a W[g, s, a]``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    v : ndarray, shape ``(G, S)``
        The value.

    Returns
    -------
    tuple
        ``(T v, greedy)``: ``T v`` of shape ``(G, S)`` and its :class:`Greedy` decisions (``.actions``).
    """
    w = mdp.q_values(v)
    tv = w.max(axis=2)
    return tv, Greedy(w, tv)


def policy_bellman(mdp: ParametricMDP, v: np.ndarray, policy: np.ndarray) -> np.ndarray:
    """Nominal policy evaluation operator at every psi: ``(T^pi v)[g, s] = sum_a pi(a | g, s) W[g, s, a]``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    v : ndarray, shape ``(G, S)``
        The value.
    policy : ndarray
        Any policy :func:`as_policy` accepts.

    Returns
    -------
    ndarray, shape ``(G, S)``
        ``T^pi v``.
    """
    pi = as_policy(policy, mdp.G, mdp.S, mdp.A)
    return np.einsum("gsa,gsa->gs", pi, mdp.q_values(v))


def psi_rect(
    mdp: ParametricMDP, v: np.ndarray, actions: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """psi-rectangular robust operator ``(T v)[s] = max_a min_g W[g, s, a]`` for ``v`` of shape ``(S,)``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    v : ndarray, shape ``(S,)``
        A psi-independent value.
    actions : ndarray of int, shape ``(S,)``, optional
        A fixed agent action per state: the operator is then ``T^pi`` (``min_g W[g, s, actions[s]]``).

    Returns
    -------
    tuple of ndarray
        ``(T v, agent action a*(s), nature's grid point g*(s))``.
    """
    w = mdp.q_values(np.broadcast_to(v, (mdp.G, mdp.S)))
    worst = w.min(axis=0)
    a = worst.argmax(axis=1) if actions is None else actions
    g = w[:, np.arange(mdp.S), a].argmin(axis=0)
    return worst[np.arange(mdp.S), a], a, g


def tc(
    mdp: ParametricMDP, v: np.ndarray, nbhd: PsiNeighbourhood, timing: str = "sa", greedy_now: bool = False
) -> tuple[np.ndarray, object]:
    """Time-constrained optimality operator ``T*_B`` on the augmented state ``(g, s)`` (paper, Theorem 1).

    ``"sa"``: ``(T v)[g, s] = max_a min_{g' in N(g)} W[g', s, a]``; returns ``T v`` and its :class:`Greedy`
    decisions (``.actions`` a*[g, s], ``.nature`` g'*[g, s]).
    ``"s"``: ``(T v)[g, s] = max_{x} min_{g' in N(g)} sum_a x_a W[g', s, a]`` (one LP per (g, s); small models);
    returns ``T v`` and ``(x[g, s, a], y[g, s, j])``, ``y`` nature's mix over ``nbhd.shifted[:, g]``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    v : ndarray, shape ``(G, S)``
        The value, ``g`` the previous psi.
    nbhd : PsiNeighbourhood
        Nature's one-step reach ``N(g)``.
    timing : str
        ``"sa"`` (nature sees the action) or ``"s"`` (nature commits first).
    greedy_now : bool
        Compute the agent's actions in the same pass as ``T v`` (for callers that will use them).

    Returns
    -------
    tuple
        ``(T v, decisions)``: ``T v`` of shape ``(G, S)``, and a :class:`Greedy` (``"sa"``) or the mixed
        strategies ``(x, y)`` (``"s"``).
    """
    if timing not in TIMINGS:
        raise ValueError(f"timing must be one of {list(TIMINGS)}, got {timing!r}")
    w = mdp.q_values(v)
    if timing == "sa":
        if greedy_now:
            tv, actions = nbhd.erode_max(w, arg="both")
            return tv, Greedy(None, tv, w, nbhd, actions)
        tv = nbhd.erode_max(w)
        return tv, Greedy(None, tv, w, nbhd)
    tv = np.empty((mdp.G, mdp.S))
    x = np.empty((mdp.G, mdp.S, mdp.A))
    y = np.zeros((mdp.G, mdp.S, nbhd.size))
    for g in range(mdp.G):
        cols = nbhd.shifted[:, g]
        uniq, first = np.unique(cols, return_index=True)
        for s in range(mdp.S):
            tv[g, s], x[g, s], mix = matrix_game(w[uniq, s, :])
            y[g, s, first] = mix
    return tv, (x, y)


def tc_policy(
    mdp: ParametricMDP, v: np.ndarray, nbhd: PsiNeighbourhood, policy: np.ndarray, timing: str = "sa"
) -> tuple[np.ndarray, np.ndarray]:
    """``T^pi_B``: the TC operator for a fixed agent policy ``pi(a | g, s)`` (nature still minimises).

    ``"sa"``: ``(T v)[g, s] = sum_a pi(a|g,s) min_{g' in N(g)} W[g', s, a]``, nature's choice ``g'[g, s, a]``;
    ``"s"``: ``(T v)[g, s] = min_{g' in N(g)} sum_a pi(a|g,s) W[g', s, a]``, nature's choice ``g'[g, s]``.
    For a deterministic policy the two coincide.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    v : ndarray, shape ``(G, S)``
        The value, ``g`` the previous psi.
    nbhd : PsiNeighbourhood
        Nature's one-step reach ``N(g)``.
    policy : ndarray
        An oracle ``pi(a | g, s)`` or vanilla ``pi(a | s)`` policy (:func:`as_policy`).
    timing : str
        ``"sa"`` or ``"s"``.

    Returns
    -------
    tuple of ndarray
        ``(T^pi_B v, nature's choice)``: shapes ``(G, S)`` and ``(G, S, A)`` (``"sa"``) or ``(G, S)`` (``"s"``).
    """
    if timing not in TIMINGS:
        raise ValueError(f"timing must be one of {list(TIMINGS)}, got {timing!r}")
    pi = as_policy(policy, mdp.G, mdp.S, mdp.A)
    w = mdp.q_values(v)
    if timing == "sa":
        e = nbhd.erode(w)
        return np.einsum("gsa,gsa->gs", pi, e), nbhd.argmin(w, e)
    best = np.full((mdp.G, mdp.S), np.inf)
    choice = np.zeros((mdp.G, mdp.S), dtype=np.int64)
    for idx in nbhd.shifted:
        cand = np.einsum("gsa,gsa->gs", pi, w[idx])
        better = cand < best
        best[better] = cand[better]
        choice[better] = np.broadcast_to(idx[:, None], better.shape)[better]
    return best, choice


def sa_rect(
    rows: PaddedRows,
    reward: np.ndarray,
    gamma: float,
    v: np.ndarray,
    budget: float | np.ndarray,
    kind: str = "l1",
    actions: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, PaddedRows]:
    """sa-rectangular robust operator around nominal rows ``p0(s, a)``.

    ``(T v)[s] = max_a r[s, a] + gamma * min_{p : d(p, p0(s,a)) <= budget} p . v`` with ``d`` the L1 distance
    (exact, sort-based) or the KL divergence (1-D dual). With ``actions`` (one per state) the agent is fixed:
    ``(T^pi v)[s] = r[s, a(s)] + gamma min_p p . v``.

    Parameters
    ----------
    rows : PaddedRows
        The nominal rows, row ``a*S + s`` for ``(s, a)`` (the order of :meth:`ParametricMDP.block`).
    reward : ndarray, shape ``(S, A)``
        ``r[s, a]``.
    gamma : float
        Discount factor.
    v : ndarray, shape ``(S,)``
        The value.
    budget : float or ndarray, shape ``(A*S,)``
        The set's size (the largest ``d``), one scalar or one per row (in the rows' order).
    kind : str
        ``"l1"`` or ``"kl"``.
    actions : ndarray of int, shape ``(S,)``, optional
        A fixed agent action per state.

    Returns
    -------
    tuple
        ``(T v, a*(s), worst)``: shapes ``(S,)``, ``(S,)`` and the minimising rows as :class:`PaddedRows`.
    """
    if kind not in BALL_KINDS:
        raise ValueError(f"kind must be one of {list(BALL_KINDS)}, got {kind!r}")
    S, A = reward.shape
    inner, worst = (l1_worst if kind == "l1" else kl_worst)(rows, v, budget)
    q = reward + gamma * inner.reshape(A, S).T
    a = q.argmax(axis=1) if actions is None else actions
    return q[np.arange(S), a], a, worst
