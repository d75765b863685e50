"""Robust formulations as objects the solvers iterate: a backup plus its linearisation.

Each formulation wraps one operator of :mod:`tcmdp.theory.operators` and knows how to freeze the decisions of its
last backup (agent action and nature's choice) into a plain Markov chain ``T^d u = r_d + gamma P_d lift(u)``,
which is what the fast solver iterates between full backups. ``T^d v = T v`` at the point where the decisions
were taken, and ``T^d`` is a gamma-contraction; nothing else is assumed of it (the solver's safeguard makes
convergence independent of how good the frozen decisions are).

| class | value shape | operator |
|---|---|---|
| :class:`PerPsi` | ``(G, S)`` | nominal Bellman at every psi (``policy=None``) or ``T^pi`` |
| :class:`PsiRect` | ``(S,)`` | psi-rectangular |
| :class:`TC` | ``(G, S)`` | time-constrained ``T*_B`` (``policy=None``) or ``T^pi_B``, timings ``"sa"`` / ``"s"`` |
| :class:`SaRect` | ``(S,)`` | sa-rectangular L1 / KL ball around the kernel at one grid point |
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from tcmdp import Ball
from tcmdp.theory.inner import PaddedRows
from tcmdp.theory.mdp import ParametricMDP
from tcmdp.theory.neighbourhood import PsiNeighbourhood
from tcmdp.theory.operators import BALL_KINDS, as_policy, bellman, policy_bellman, psi_rect, sa_rect, tc, tc_policy


class Formulation:
    """Base class: ``backup(v) -> (T v, decision)``, ``linearise(decision) -> (r_d, P_d)``, ``lift(u)``.

    ``linearise`` returns a fresh ``P_d`` (the fast solver scales it in place). Subclasses override the methods
    below; the overrides inherit these docstrings (``inspect.getdoc``).

    Attributes
    ----------
    name : str
        Label for tables and messages.
    shape : tuple of int
        Shape of the value ``v``.
    gamma : float
        Discount factor.
    mdp : ParametricMDP
        The model (set by each subclass).
    """

    name = "formulation"
    shape: tuple[int, ...]
    gamma: float

    def backup(self, v: np.ndarray, decisions: bool = False) -> tuple[np.ndarray, Any]:
        """One robust backup.

        Parameters
        ----------
        v : ndarray
            The value, of shape ``self.shape``.
        decisions : bool
            Whether the caller will use the decisions (compute them now if that is cheaper than later).

        Returns
        -------
        tuple
            ``(T v, decision)``: the backup and the agent's and nature's choices behind it.
        """
        raise NotImplementedError

    def linearise(self, decision: Any) -> tuple[np.ndarray, sp.csr_matrix]:
        """The chain ``T^d u = r_d + gamma P_d lift(u)`` of frozen decisions (``T^d v = T v`` where they were taken).

        Parameters
        ----------
        decision : object
            The decisions of a :meth:`backup`.

        Returns
        -------
        tuple
            ``(r_d, P_d)``: rewards, one per value entry, and a fresh sparse ``P_d`` (the caller may scale it).
        """
        raise NotImplementedError

    def against(self, decision: Any) -> Formulation:
        """Nature's problem against the agent's part of ``decision`` frozen: a formulation with no agent choice.

        Its backup is ``T^pi`` (nature still minimises), the robust evaluation operator of :func:`policy_iteration`.
        A formulation whose agent is already fixed (a ``policy`` was given) returns itself.

        Parameters
        ----------
        decision : object
            The decisions of a :meth:`backup`.

        Returns
        -------
        Formulation
            Nature's problem.
        """
        raise NotImplementedError

    def lift(self, u: np.ndarray) -> np.ndarray:
        """The vector ``P_d`` multiplies: ``u`` flattened (overridden where ``P_d`` reads a psi-tiled value).

        Parameters
        ----------
        u : ndarray
            A value of shape ``self.shape``.

        Returns
        -------
        ndarray
            ``lift(u)``, one dimension.
        """
        return u.ravel()


def _frozen_rows(mdp: ParametricMDP, out: np.ndarray, krow: np.ndarray, weight: np.ndarray, n_out: int):
    """``r_d = D r`` and ``P_d = D K`` for the weight matrix ``D[out, krow] = weight`` over kernel rows."""
    r_flat = mdp.reward_rows
    if weight is None:  # one kernel row per output row: plain row selection
        K, width = mdp.csr, mdp.row_width
        if width:
            # Every row has the same number of entries (the pendulum's 4): gather them as a block.
            # np.take, not [krow]: much faster for these short rows (docs/theory.md, Performance).
            data = np.take(K.data.reshape(-1, width), krow, axis=0).ravel()
            cols = np.take(K.indices.reshape(-1, width), krow, axis=0).ravel()
            indptr = np.arange(0, data.size + 1, width)
            return r_flat.take(krow), sp.csr_matrix((data, cols, indptr), shape=(len(krow), K.shape[1]))
        return r_flat[krow], K[krow]
    keep = weight > 0
    D = sp.csr_matrix((weight[keep], (out[keep], krow[keep])), shape=(n_out, mdp.G * mdp.S * mdp.A))
    return D @ r_flat, (D @ mdp.csr).tocsr()


class PerPsi(Formulation):
    """The nominal operator at every grid psi (independent MDPs solved together); optionally for a fixed policy.

    ``(T v)[g, s] = max_a W[g, s, a]``, or ``sum_a pi(a | g, s) W[g, s, a]`` with a policy; value ``v[g, s]``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    policy : ndarray, optional
        A fixed agent policy (:func:`tcmdp.theory.operators.as_policy`).
    """

    name = "nominal"

    def __init__(self, mdp: ParametricMDP, policy: np.ndarray | None = None) -> None:
        self.mdp, self.gamma, self.shape = mdp, mdp.gamma, (mdp.G, mdp.S)
        self.policy = None if policy is None else as_policy(policy, mdp.G, mdp.S, mdp.A)

    def backup(self, v, decisions=False):
        if self.policy is None:
            return bellman(self.mdp, v)
        return policy_bellman(self.mdp, v, self.policy), None

    def linearise(self, decision):
        m = self.mdp
        g, s = np.divmod(np.arange(m.G * m.S), m.S)
        if self.policy is None:
            return _frozen_rows(m, g * m.S + s, m.row_index(g, s, decision.actions.ravel()), None, m.G * m.S)
        out = np.repeat(g * m.S + s, m.A)
        krow = m.row_index(g[:, None], s[:, None], np.arange(m.A)[None, :]).ravel()
        return _frozen_rows(m, out, krow, np.ascontiguousarray(self.policy).ravel(), m.G * m.S)

    def against(self, decision):
        return self if self.policy is not None else PerPsi(self.mdp, decision.actions)


class PsiRect(Formulation):
    """psi-rectangular robust MDP: nature picks any grid psi at every step (``v`` independent of psi).

    ``(T v)[s] = max_a min_g W[g, s, a]``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    actions : ndarray of int, shape ``(S,)``, optional
        A fixed agent action per state (``T^pi``).
    """

    name = "psi-rect"

    def __init__(self, mdp: ParametricMDP, actions: np.ndarray | None = None) -> None:
        self.mdp, self.gamma, self.shape = mdp, mdp.gamma, (mdp.S,)
        self.actions = None if actions is None else _check_actions(actions, (mdp.S,), mdp.A)

    def backup(self, v, decisions=False):
        tv, a, g = psi_rect(self.mdp, v, self.actions)
        return tv, (a, g)

    def against(self, decision):
        return self if self.actions is not None else PsiRect(self.mdp, decision[0])

    def linearise(self, decision):
        a, g = decision
        m = self.mdp
        s = np.arange(m.S)
        return _frozen_rows(m, s, m.row_index(g, s, a), None, m.S)

    def lift(self, u):
        return np.tile(u, self.mdp.G)


class TC(Formulation):
    """The time-constrained robust MDP on the augmented state ``(g, s)`` for one ball ``B(0, L)``.

    ``(T*_B v)[g, s] = max_a min_{g' in N(g)} W[g', s, a]`` (``"sa"`` timing; Theorem 1 of the paper), with
    ``g`` the previous psi. ``policy=None`` gives the optimal (oracle) operator ``T*_B``; a policy
    ``pi(a | g, s)`` (or a vanilla ``pi(a | s)``, broadcast over psi) gives ``T^pi_B``, the adversary's MDP
    against that fixed agent.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    ball : Ball or PsiNeighbourhood
        Nature's one-step reach ``B(0, L)`` (or its neighbourhood, already built).
    timing : str
        ``"sa"`` (nature sees the action) or ``"s"`` (nature commits first).
    policy : ndarray, optional
        A fixed agent policy.
    """

    name = "tc"

    def __init__(
        self, mdp: ParametricMDP, ball: Ball | PsiNeighbourhood, timing: str = "sa", policy: np.ndarray | None = None
    ) -> None:
        self.mdp, self.gamma, self.shape, self.timing = mdp, mdp.gamma, (mdp.G, mdp.S), timing
        self.nbhd = ball if isinstance(ball, PsiNeighbourhood) else PsiNeighbourhood(mdp, ball)
        self.policy = None if policy is None else as_policy(policy, mdp.G, mdp.S, mdp.A)
        # Deterministic actions a[g, s] (when given as integers): frozen rows are then a plain row selection.
        given = None if policy is None else np.asarray(policy)
        deterministic = given is not None and np.issubdtype(given.dtype, np.integer)
        self.actions = np.broadcast_to(given, (mdp.G, mdp.S)) if deterministic else None

    def backup(self, v, decisions=False):
        if self.policy is None:
            return tc(self.mdp, v, self.nbhd, self.timing, greedy_now=decisions)
        if self.actions is not None:  # deterministic agent: both timings agree; nature's min at a[g, s] only
            return self.nbhd.erode_at(self.mdp.q_values(v), self.actions)
        return tc_policy(self.mdp, v, self.nbhd, self.policy, self.timing)

    def against(self, decision):
        if self.policy is not None:
            return self
        agent = decision.actions if self.timing == "sa" else decision[0]
        return TC(self.mdp, self.nbhd, self.timing, policy=agent)

    def linearise(self, decision):
        m = self.mdp
        G, S, A = m.G, m.S, m.A
        gs = np.arange(G * S)
        s_of = np.arange(S)[None, :]
        if self.policy is None and self.timing == "sa":
            a, g2 = decision.actions, decision.nature
            return _frozen_rows(m, gs, m.row_index(g2, s_of, a).ravel(), None, G * S)
        if self.policy is None:  # "s": agent mix x[g, s, a] times nature's mix y[g, s, j]
            x, y = decision
            J = y.shape[2]
            g2 = np.broadcast_to(self.nbhd.shifted.T[:, None, :, None], (G, S, J, A))
            krow = m.row_index(g2, s_of[..., None, None], np.arange(A))
            weight = y[:, :, :, None] * x[:, :, None, :]
            out = np.broadcast_to(gs.reshape(G, S, 1, 1), krow.shape)
            return _frozen_rows(m, out.ravel(), krow.ravel(), weight.ravel(), G * S)
        if self.actions is not None:  # nature's choice at the agent's action only
            a = self.actions
            g2 = decision if decision.ndim == 2 else np.take_along_axis(decision, a[..., None], axis=2)[..., 0]
            return _frozen_rows(m, gs, m.row_index(g2, s_of, a).ravel(), None, G * S)
        g2 = decision if decision.ndim == 3 else np.broadcast_to(decision[..., None], (G, S, A))
        krow = m.row_index(g2, s_of[..., None], np.arange(A))
        out = np.repeat(gs, A)
        return _frozen_rows(m, out, krow.ravel(), np.ascontiguousarray(self.policy).ravel(), G * S)


class SaRect(Formulation):
    """Classic sa-rectangular robust MDP: an L1 or KL set of a given budget around the kernel at grid point ``g``.

    ``(T v)[s] = max_a r_g[s, a] + gamma min_{p : d(p, P_g(.|s,a)) <= budget} p . v``, ``d`` the L1 distance or
    ``KL(p || P_g(.|s,a))``. Rewards are those of grid point ``g``.

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    kind : str
        ``"l1"`` or ``"kl"``.
    budget : float or ndarray, shape ``(S, A)``
        The set's size ``budget`` (the largest ``d``), one scalar or one per ``(s, a)``.
    g : int, optional
        The grid point of the nominal kernel (default: :meth:`ParametricMDP.nominal_index`).
    actions : ndarray of int, shape ``(S,)``, optional
        A fixed agent action per state (``T^pi``).
    """

    def __init__(
        self,
        mdp: ParametricMDP,
        kind: str,
        budget: float | np.ndarray,
        g: int | None = None,
        actions: np.ndarray | None = None,
    ) -> None:
        if kind not in BALL_KINDS:
            raise ValueError(f"kind must be one of {list(BALL_KINDS)}, got {kind!r}")
        self.mdp, self.gamma, self.shape, self.kind = mdp, mdp.gamma, (mdp.S,), kind
        budget = np.asarray(budget, dtype=float)
        if budget.shape not in ((), (mdp.S, mdp.A)):
            raise ValueError(f"budget must be a scalar or have shape ({mdp.S}, {mdp.A}), got {budget.shape}")
        self.budget = budget if budget.ndim == 0 else np.ascontiguousarray(budget.T).ravel()  # block row order
        self.name = f"sa-rect {kind}"
        self.g = mdp.nominal_index() if g is None else _grid_index(g, mdp.G)
        self.rows = PaddedRows.from_csr(mdp.block(self.g))
        self.reward = np.array(mdp.reward_full[self.g])
        self.actions = None if actions is None else _check_actions(actions, (mdp.S,), mdp.A)

    def backup(self, v, decisions=False):
        tv, a, worst = sa_rect(self.rows, self.reward, self.gamma, v, self.budget, self.kind, self.actions)
        return tv, (a, worst)

    def against(self, decision):
        if self.actions is not None:
            return self
        other = SaRect.__new__(SaRect)
        other.__dict__.update(self.__dict__)
        other.actions = decision[0]
        return other

    def linearise(self, decision):
        a, worst = decision
        s = np.arange(self.mdp.S)
        r = a * self.mdp.S + s
        return self.reward[s, a], PaddedRows(worst.idx[r], worst.prob[r], worst.n_cols).to_csr()


def _grid_index(g: object, G: int) -> int:
    if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or not 0 <= int(g) < G:
        raise ValueError(f"g must be a grid index in [0, {G}), got {g!r}")
    return int(g)


def _check_actions(actions: np.ndarray, shape: tuple[int, ...], A: int) -> np.ndarray:
    a = np.asarray(actions)
    if a.shape != shape or not np.issubdtype(a.dtype, np.integer) or np.any((a < 0) | (a >= A)):
        raise ValueError(f"actions must be integers in [0, {A}) of shape {shape}, got {a.dtype} {a.shape}")
    return a


def covering_l1_budget(mdp: ParametricMDP, g: int | None = None) -> np.ndarray:
    """Per-(s, a) L1 budget of the smallest sa-rectangular set around ``P_g`` containing every ``P_g'``.

    ``budget[s, a] = max_{g'} ||P_g'(. | s, a) - P_g(. | s, a)||_1``. With it, the sa-rect L1 set contains
    the parametric set of *kernels*. Its robust value lower-bounds the psi-rectangular one only when the rewards do
    not depend on psi: :class:`SaRect` uses the rewards of grid point ``g``, while psi-rect nature also picks the
    worst reward (``random_factor_mdp(default_rng(0), 3, 2, d=1, n_psi=3, gamma=0.9)`` with psi-dependent rewards:
    sa-rect L1 7.20 above psi-rect 5.68).

    Parameters
    ----------
    mdp : ParametricMDP
        The model.
    g : int, optional
        The grid point of the centre ``P_g`` (default: :meth:`ParametricMDP.nominal_index`).

    Returns
    -------
    ndarray, shape ``(S, A)``
        ``budget[s, a]``.
    """
    g = mdp.nominal_index() if g is None else _grid_index(g, mdp.G)
    ref = mdp.block(g)
    out = np.zeros(mdp.S * mdp.A)
    for h in range(mdp.G):
        out = np.maximum(out, np.asarray(abs(mdp.block(h) - ref).sum(axis=1)).ravel())
    return out.reshape(mdp.A, mdp.S).T
