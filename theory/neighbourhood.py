"""Nature's one-step reach on the psi grid and the min over it (docs/design.md#formulations).

The TC adversary at grid point g may move to any g' with ``||psi_g' - psi_g|| <= L`` (``tcmdp.neighbours``).
Its inner problem ``min_{g' in N(g)} W[g', s, a]`` is a grey-scale *erosion* of ``W`` over the psi axes:

- L-inf ball on a regular grid: the neighbourhood is a box of half-width ``k_i`` grid steps per axis, so the
  erosion is separable, one 1-D running-min filter per psi axis (``scipy.ndimage.minimum_filter1d``, van Herk /
  Gil-Werman, cost independent of ``k``);
- any other ball on a regular grid: a min over a fixed footprint of integer offsets;
- an irregular set of points: a min over each point's neighbour list.

Projection onto Psi clips, so near the boundary the neighbourhood is the window truncated to the grid; the
filters use ``mode="nearest"`` (edge replication), which is exact because clamping an offset coordinate-wise
only shortens it, so the replicated point is itself in the ball.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy import ndimage

from tcmdp import Ball, neighbours
from tcmdp.theory.mdp import ParametricMDP

_TOL = 1e-9  # the same relative tolerance as tcmdp.neighbours: points exactly L apart are neighbours


class PsiNeighbourhood:
    """The sets ``N(g) = {g' : ||psi_g' - psi_g|| <= L}`` of one ball on one MDP's psi grid, with a fast ``erode``.

    ``erode(w)[g] = min_{g' in N(g)} w[g']`` is the TC adversary's inner problem (module docstring for the three
    modes). ``shifted[j, g]`` is the j-th member of ``N(g)`` (rows padded by repetition), so ``w[shifted[j]]`` is
    one candidate for every g at once.

    Parameters
    ----------
    mdp : ParametricMDP
        The model (its psi grid and, when regular, ``grid_shape``).
    ball : Ball
        Nature's one-step reach ``B(0, L)``.
    """

    def __init__(self, mdp: ParametricMDP, ball: Ball) -> None:
        self.ball = ball
        self.G = mdp.G
        self.lists = neighbours(mdp.points, mdp.space, ball)
        self.grid_shape = mdp.grid_shape
        self.mode = "list"
        if self.grid_shape is not None:
            shape = np.array(self.grid_shape)
            step = mdp.space.width / (shape - 1)
            ranges = [range(-(n - 1), n) for n in self.grid_shape]
            offsets = np.array(list(itertools.product(*ranges)), dtype=int).reshape(-1, mdp.space.d)
            length = np.atleast_1d(ball.length(mdp.space, offsets * step))
            self.offsets = offsets[length <= ball.radius * (1 + _TOL) + _TOL]
            self.half_width = np.abs(self.offsets).max(axis=0)
            box = np.array(list(itertools.product(*[range(-k, k + 1) for k in self.half_width]))).reshape(
                -1, mdp.space.d
            )
            self.mode = "separable" if len(box) == len(self.offsets) else "footprint"
            # For each offset, the flat index of clamp(g + o) for every g: used to recover nature's argmin.
            idx = np.stack(np.unravel_index(np.arange(self.G), self.grid_shape), axis=1)
            clamped = np.clip(idx[None, :, :] + self.offsets[:, None, :], 0, shape - 1)
            self.shifted = np.ravel_multi_index(tuple(np.moveaxis(clamped, -1, 0)), self.grid_shape)
        else:
            width = max(len(n) for n in self.lists)
            # Pad each list with its own first entry so a fixed-width gather computes the same min.
            self.shifted = np.array([np.resize(n, width) for n in self.lists]).T

    def erode_max(self, w: np.ndarray, arg: bool | str = False):
        """``max_a min_{g' in N(g)} w[g', s, a]`` without writing the erosion to memory.

        Regular L-inf grids with windows of up to 3 steps erode slab by slab and reduce at once; other cases reduce
        :meth:`erode`.

        Parameters
        ----------
        w : ndarray, shape ``(G, S, A)``
            One-step backups ``W[g', s, a]``.
        arg : bool or str
            ``False``: the max; ``True``: its ``argmax`` over ``a``; ``"both"``: both.

        Returns
        -------
        ndarray or tuple of ndarray
            Shape ``(G, S)``: the max, the argmax, or ``(max, argmax)``.
        """
        k = tuple(int(i) for i in getattr(self, "half_width", ()))
        if self.mode != "separable" or not any(k) or max(k) > 3:
            e = self.erode(w)
            best, where = e.max(axis=-1), e.argmax(axis=-1)
        else:
            x = w.reshape(*self.grid_shape, *w.shape[1:])
            want_max, want_arg = arg is not True, bool(arg)
            best = np.empty(x.shape[:-1]) if want_max else None
            where = np.empty(x.shape[:-1], dtype=np.int64) if want_arg else None
            top = np.empty(x.shape[1:-1])
            hit = np.empty(x.shape[1:-1], dtype=bool)
            for i, slab in _eroded_slabs(x, k):
                slab.max(axis=-1, out=top)
                if best is not None:
                    best[i] = top
                if where is not None:
                    _first_argmax(slab, top, where[i], hit)
            best = None if best is None else best.reshape(w.shape[:-1])
            where = None if where is None else where.reshape(w.shape[:-1])
        if arg == "both":
            return best, where
        return where if arg else best

    @property
    def size(self) -> int:
        """Largest neighbourhood size: the number of rows of ``shifted`` (g' per g, padding included)."""
        return self.shifted.shape[0]

    def erode(self, w: np.ndarray) -> np.ndarray:
        """The erosion ``E[g, ...] = min_{g' in N(g)} w[g', ...]`` over the first axis.

        Parameters
        ----------
        w : ndarray, shape ``(G, ...)``
            Any array whose first axis is g.

        Returns
        -------
        ndarray, shape of ``w``
            ``E``.
        """
        if w.shape[0] != self.G:
            raise ValueError(f"array to erode must have first axis G={self.G}, got shape {w.shape}")
        if self.mode == "separable":
            if not np.any(self.half_width):
                return w.copy()
            x = w.reshape(*self.grid_shape, *w.shape[1:])
            k = tuple(int(i) for i in self.half_width)
            if max(k) > 3:  # wide windows: scipy's running min costs O(1) per element whatever the width
                for axis, ki in enumerate(k):
                    x = ndimage.minimum_filter1d(x, size=2 * ki + 1, axis=axis, mode="nearest") if ki else x
                return x.reshape(w.shape)
            out = np.empty_like(x)
            _erode_box(x, k, out)
            return out.reshape(w.shape)
        out = w[self.shifted[0]].copy()
        for idx in self.shifted[1:]:
            np.minimum(out, w[idx], out=out)
        return out

    def erode_at(self, w: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``min_{g' in N(g)} W[g', s, action[g, s]]`` and a g' attaining it, both of shape ``(G, S)``.

        Parameters
        ----------
        w : ndarray, shape ``(G, S, A)``
            One-step backups ``W[g', s, a]``.
        action : ndarray of int, shape ``(G, S)``
            The agent's action at each augmented state.

        Returns
        -------
        tuple of ndarray
            ``(value, nature)``: the min and the first offset's g' attaining it.
        """
        G, S, A = w.shape
        flat = np.ascontiguousarray(w.transpose(0, 2, 1)).ravel()
        base = action * S + np.arange(S)[None, :]
        best = np.full((G, S), np.inf)
        where = np.zeros((G, S), dtype=np.int64)
        for idx in self.shifted:
            cand = flat.take(idx[:, None] * (A * S) + base)
            better = cand < best
            best[better] = cand[better]
            where[better] = np.broadcast_to(idx[:, None], (G, S))[better]
        return best, where

    def argmin(
        self, w: np.ndarray, target: np.ndarray, action: np.ndarray | None = None, hint: np.ndarray | None = None
    ) -> np.ndarray:
        """Nature's choice: for each entry of ``target`` (shape ``(G, ...)``), a g' in ``N(g)`` attaining it.

        Without ``action``, ``target = erode(w)`` and the result has ``w``'s shape. With ``action`` (shape
        ``(G, S)``, one action per augmented state) ``w`` is ``W[g', s, a]`` and the result is, for each
        ``(g, s)``, a g' with ``W[g', s, action[g, s]] == target[g, s]``. Ties go to the first offset, except that
        a ``hint`` attaining the min is kept.

        Parameters
        ----------
        w : ndarray, shape ``(G, ...)``
            The eroded array (``W[g', s, a]`` with ``action``).
        target : ndarray, shape ``(G, ...)``
            The minima to attain: ``erode(w)``, or the min at ``action``.
        action : ndarray of int, shape ``(G, S)``, optional
            The agent's action at each augmented state.
        hint : ndarray of int, shape ``(G, S)``, optional
            With ``action``: a guess of the answer (the last backup's nature, in a solver whose decisions settle),
            kept wherever it attains the min; the offsets are searched only where it does not. Each g' of the
            hint must lie in ``N(g)`` (nature's earlier choices do).

        Returns
        -------
        ndarray of int, shape of ``target``
            A minimising g' per entry (-1 where none attains it).
        """
        if action is None:
            best = np.full(target.shape, -1, dtype=np.int64)
            for idx in self.shifted[::-1]:  # last offset first, each hit overwriting: the first offset wins
                np.copyto(best, idx.reshape((-1,) + (1,) * (target.ndim - 1)), where=w[idx] <= target)
            return best
        # Gather W[g', s, action[g, s]] from W's (g, a, s) memory with one flat index.
        G, S, A = w.shape
        flat = np.ascontiguousarray(w.transpose(0, 2, 1)).ravel()
        base = (action * S + np.arange(S)[None, :]).ravel()
        goal = np.ascontiguousarray(target).ravel()
        best = np.full(G * S, -1, dtype=np.int64)
        rows = np.arange(G * S)  # the entries still to search
        if hint is not None:
            hint = np.asarray(hint, dtype=np.int64).ravel()
            kept = flat.take(base + hint * (A * S), mode="clip") <= goal
            best[kept] = hint[kept]
            rows = np.flatnonzero(~kept)
        if rows.size == G * S:  # every entry: each offset's g' broadcast over s
            search, base, goal = best.reshape(G, S), base.reshape(G, S), goal.reshape(G, S)
            choices = [idx[:, None] for idx in self.shifted[::-1]]
        else:
            search, base, goal = best[rows], base[rows], goal[rows]
            choices = [idx[rows // S] for idx in self.shifted[::-1]]
        where, cand, hit = np.empty_like(base), np.empty(base.shape), np.empty(base.shape, dtype=bool)
        # Last offset first, each hit overwriting: the first offset attaining the min wins, with no mask of the found.
        for choice in choices:
            np.add(base, choice * (A * S), out=where)
            # mode="clip" (the indices are in range): "raise" with out= buffers the gather, at twice the time
            np.less_equal(flat.take(where, out=cand, mode="clip"), goal, out=hit)
            np.copyto(search, choice, where=hit)
        if rows.size < G * S:
            best[rows] = search
        return best.reshape(target.shape)


def _first_argmax(x: np.ndarray, top: np.ndarray, out: np.ndarray, hit: np.ndarray) -> None:
    """``out = x.argmax(axis=-1)`` (the first index among ties), given ``top = x.max(axis=-1)``.

    The last axis is walked backwards, each index where ``x`` equals ``top`` overwriting the later ones. A TC
    backup's ``W`` lies in (g, a, s) memory, so its action axis is strided, and numpy's ``argmax`` over a strided
    axis copies the array first, which is slower (docs/theory.md, Performance).
    """
    for a in range(x.shape[-1] - 1, -1, -1):
        np.equal(x[..., a], top, out=hit)
        np.putmask(out, hit, a)


def _erode_box(x: np.ndarray, k: tuple[int, ...], out: np.ndarray) -> None:
    """``out[i, j, ...] = min`` of ``x`` over the box ``|i' - i| <= k[0], |j' - j| <= k[1], ...`` (clipped)."""
    for i, slab in _eroded_slabs(x, k):
        out[i] = slab


def _eroded_slabs(x: np.ndarray, k: tuple[int, ...]):
    """Yield ``(i, E[i])`` for the box erosion ``E`` of ``x`` (``E[i]`` is a buffer reused by the next step).

    Works slab by slab along the first axis: each slab ``x[j]`` is eroded over the remaining axes once, while it
    is in cache, and kept only while a window still needs it; ``E[i]`` is the min of the window's eroded slabs.
    Every element of ``x`` is read from memory once (faster than whole-array passes on backups larger than
    the cache, docs/theory.md), and a caller that reduces ``E[i]`` at once never writes ``E`` to memory.
    """
    n0, k0, rest = x.shape[0], k[0], k[1:]
    eroded: dict[int, np.ndarray] = {}
    buf = np.empty_like(x[0])

    def slab(j: int) -> np.ndarray:
        if j not in eroded:
            if len(rest) == 1 and rest[0]:
                eroded[j] = np.empty_like(x[j])
                _running_min(x[j], rest[0], eroded[j])
            elif any(rest):
                eroded[j] = np.empty_like(x[j])
                _erode_box(x[j], rest, eroded[j])
            else:
                eroded[j] = x[j]
        return eroded[j]

    for i in range(n0):
        lo, hi = max(0, i - k0), min(n0, i + k0 + 1)
        if hi - lo == 1:
            yield i, slab(lo)
        else:
            np.minimum(slab(lo), slab(lo + 1), out=buf)
            for j in range(lo + 2, hi):
                np.minimum(buf, slab(j), out=buf)
            yield i, buf
        eroded.pop(i - k0, None)  # the next windows start after it


def _running_min(x: np.ndarray, k: int, out: np.ndarray) -> None:
    """``out[i] = min(x[max(0, i-k) : i+k+1])`` along the first axis, by ``2k`` whole-slab minimum passes."""
    k = min(k, x.shape[0] - 1)
    np.minimum(x[:-1], x[1:], out=out[:-1])
    out[-1] = x[-1]
    for o in range(2, k + 1):
        np.minimum(out[:-o], x[o:], out=out[:-o])
    for o in range(1, k + 1):
        np.minimum(out[o:], x[:-o], out=out[o:])
