"""Best myopic and best constrained paths on the lattice: Algorithms 4.1 and 4.3.

Both are one forward dynamic programme over the lateral positions a vehicle can reach
(assumption A1 of the paper: integer states and controls, nested reachable sets), run
in a batch of ``B`` independent problems that share the start (e.g. one per neighbour
path, as Algorithms 5.1 and 6.1 need).

``V_l(xi)`` is the best return of a path from the start that is at ``xi`` after ``l``
steps; ``V_l(xi) = max_u (V_{l-1}(xi - u) + R_l(xi))`` over the allowed states. The
best path to each endpoint (the paper's :math:`\\mathcal{C}(x)`) is read back from the
stored decisions. Ties take the smallest control index, walking back from the
endpoint, which is the smallest canonical path index (see :mod:`planners.lattice`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

from .lattice import FieldWindow, LatticeSpec

__all__ = ["BestPaths", "best_myopic_paths", "best_myopic_paths_of_team", "best_constrained_paths", "best_choice"]


@dataclass(frozen=True, eq=False)
class BestPaths:
    """Best paths to every endpoint, for a batch of ``B`` problems.

    Attributes
    ----------
    endpoints : ndarray of int64, shape (E,)
        Candidate endpoints (absolute lateral positions), ascending.
    values : ndarray of float64, shape (B, E)
        Return of the best path to each endpoint, ``-inf`` where none is allowed.
    paths : ndarray of int64, shape (B, E, L)
        Positions at steps 1..L of those paths (undefined where ``values`` is ``-inf``).
    index : ndarray of int64, shape (B, E)
        Canonical index of those paths, ``-1`` where ``values`` is ``-inf``.
    """

    endpoints: np.ndarray
    values: np.ndarray
    paths: np.ndarray
    index: np.ndarray


def _grid(spec: LatticeSpec, start: int) -> tuple[np.ndarray, int]:
    """Absolute positions of the DP cells and the cell of the start."""
    L = spec.lookahead
    lo_off = min(0, L * min(spec.controls))
    hi_off = max(0, L * max(spec.controls))
    return start + lo_off + np.arange(hi_off - lo_off + 1, dtype=np.int64), -lo_off


@lru_cache(maxsize=64)
def _shift_index(controls: tuple[int, ...], lookahead: int) -> tuple[np.ndarray, int]:
    """``idx[k, p]``: where cell ``p`` comes from under control ``k``, in the padded grid."""
    u = np.asarray(controls, dtype=np.int64)
    lo_off = min(0, lookahead * int(u.min()))
    hi_off = max(0, lookahead * int(u.max()))
    width = hi_off - lo_off + 1
    pad = int(np.abs(u).max())
    idx = np.arange(width)[None, :] - u[:, None] + pad
    idx.setflags(write=False)
    return idx, pad


def _rewards(spec: LatticeSpec, window: FieldWindow, grids: np.ndarray) -> np.ndarray:
    """Returns of every cell at every step, shape (B, L, width); ``-inf`` outside the field."""
    col = grids - window.x_min
    inside = (col >= 0) & (col < window.width)
    out = np.full((grids.shape[0], spec.lookahead, grids.shape[1]), -np.inf)
    b, c = np.nonzero(inside)
    out[b, :, c] = window.rows[:, col[b, c]].T
    return out


def _dp(spec: LatticeSpec, window: FieldWindow, start: int | np.ndarray, allowed: np.ndarray | None,
        batch: int) -> BestPaths:
    """The batched forward DP; ``start`` may differ per batch entry (then ``endpoints`` is (B, E))."""
    u = np.asarray(spec.controls, dtype=np.int64)
    L = spec.lookahead
    starts = np.broadcast_to(np.asarray(start, dtype=np.int64).reshape(-1), (batch,))
    grid0, origin = _grid(spec, 0)
    width = grid0.shape[0]
    grids = starts[:, None] + grid0[None, :]
    reward = _rewards(spec, window, grids)
    idx, pad = _shift_index(tuple(int(x) for x in spec.controls), L)
    vp = np.full((batch, width + 2 * pad), -np.inf)
    vp[:, pad + origin] = 0.0
    # Control indices: int16 holds any control set a lattice can sensibly have.
    back = np.empty((L, batch, width), dtype=np.int16)
    v = vp[:, pad : pad + width]
    for step in range(L):
        cand = vp[:, idx]  # (B, |U|, width): cand[b, k, p] = v[b, p - u_k]
        cand += reward[:, None, step, :]  # m = V + R before the max (the shared convention)
        a = cand.argmax(axis=1)  # first maximum: the smallest control index
        back[step] = a
        v = cand.max(axis=1)
        if allowed is not None:
            v[~allowed[:, step, :]] = -np.inf
        vp[:, pad : pad + width] = v
    # Read back the best path to every cell from the stored decisions.
    base = len(u)
    paths = np.empty((batch, width, L), dtype=np.int64)
    index = np.zeros((batch, width), dtype=np.int64)
    cell = np.broadcast_to(np.arange(width), (batch, width)).copy()
    rows = np.arange(batch)[:, None]
    for step in range(L, 0, -1):
        paths[:, :, step - 1] = grids[rows, cell]
        k = back[step - 1][rows, cell].astype(np.int64)
        index += k * base ** (step - 1)
        cell -= u[k]
        np.maximum(cell, 0, out=cell)  # unreachable cells walk off the grid: keep them on it
        np.minimum(cell, width - 1, out=cell)
    index[v == -np.inf] = -1
    endpoints = grids[0] if np.all(starts == starts[0]) else grids
    return BestPaths(endpoints, v.copy(), paths, index)


Extra = Sequence[tuple[np.ndarray, Literal["left", "right"]]]


def _extra_mask(spec: LatticeSpec, grid: np.ndarray, extra: Extra | None) -> np.ndarray | None:
    """Allowed cells (L, width) under fixed neighbour paths; None if there are none."""
    if not extra:
        return None
    allowed = np.ones((spec.lookahead, grid.shape[0]), dtype=bool)
    for path, side in extra:
        p = np.asarray(path, dtype=np.int64).reshape(-1)[:, None]
        gap = grid[None, :] - p if side == "left" else p - grid[None, :]
        allowed &= (gap > spec.min_separation) & (gap < spec.max_separation)
    return allowed


def best_myopic_paths(spec: LatticeSpec, window: FieldWindow, start: int, extra: Extra | None = None) -> BestPaths:
    """Algorithm 4.1: the best path from ``start`` to every endpoint (batch of 1).

    Parameters
    ----------
    spec : LatticeSpec
    window : FieldWindow
        ``L`` rows of returns; positions outside the field are not allowed.
    start : int
        Current lateral position.

    Returns
    -------
    BestPaths
        With ``B = 1``.

    Notes
    -----
    Under assumption A1 step ``l`` has ``|U| + (|U| - 1)(l - 1)`` reachable states, so
    there are ``O(L^2 |U|)`` states in all (Lemma 4.2); each takes the max over ``|U|``
    predecessors, done as ``|U|`` vectorised shifts of the ``O(L |U|)``-wide grid.

    ``extra`` lists fixed neighbour paths ``(path (L,), side)`` every returned path must
    also respect (a segment's boundary vehicle against an unreachable neighbour's
    contingency, Algorithm 4.3 with a fixed path); their current spacing is not checked.
    """
    grid, _ = _grid(spec, int(start))
    mask = _extra_mask(spec, grid, extra)
    return _dp(spec, window, int(start), None if mask is None else mask[None], 1)


def best_myopic_paths_of_team(spec: LatticeSpec, window: FieldWindow, starts: np.ndarray) -> BestPaths:
    """Algorithm 4.1 for several vehicles at once: batch entry ``b`` starts at ``starts[b]``.

    Returns
    -------
    BestPaths
        ``endpoints`` has shape (B, E) when the starts differ (row ``b`` for entry ``b``).

    Notes
    -----
    One vectorised DP instead of ``B``: the relative grid and the shifts are the same for
    every start, only the returns differ.
    """
    starts = np.asarray(starts, dtype=np.int64).reshape(-1)
    return _dp(spec, window, starts, None, starts.shape[0])


def best_constrained_paths(
    spec: LatticeSpec,
    window: FieldWindow,
    start: int,
    neighbour_start: int,
    neighbour_paths: np.ndarray,
    side: Literal["left", "right"],
    extra: Extra | None = None,
) -> BestPaths:
    """Algorithm 4.3: best paths from ``start`` constrained by neighbour paths.

    Parameters
    ----------
    spec, window, start
        As for :func:`best_myopic_paths`.
    neighbour_start : int
        The neighbour's current position.
    neighbour_paths : ndarray of int, shape (B, L)
        One neighbour path per batch entry (positions at steps 1..L).
    side : {"left", "right"}
        Where the neighbour is: ``"left"`` (vehicle n-1, so ``A_lo < xi - xi_y < A_hi``)
        or ``"right"`` (vehicle n+1, so ``A_lo < xi_y - xi < A_hi``).
    extra : sequence of (path, side), optional
        Fixed paths every batch entry must also respect (see :func:`best_myopic_paths`).

    Returns
    -------
    BestPaths
        Entry ``b`` is :math:`\\mathcal{C}(x | p_b)`; all ``-inf`` when the current
        spacing is already outside the band.

    Notes
    -----
    The same DP as Algorithm 4.1 over the path-constrained reachable sets
    :math:`\\mathcal{R}(x, l | p_y)`, at most ``A_hi - A_lo - 1`` states per step
    (Lemma 4.4): ``O(B L^2 |U|)`` work here, vectorised over the batch.
    """
    nb = np.asarray(neighbour_paths, dtype=np.int64)
    if nb.ndim == 1:
        nb = nb[None, :]
    grid, _ = _grid(spec, int(start))
    gap = grid[None, None, :] - nb[:, :, None] if side == "left" else nb[:, :, None] - grid[None, None, :]
    allowed = (gap > spec.min_separation) & (gap < spec.max_separation)
    g0 = start - neighbour_start if side == "left" else neighbour_start - start
    if not spec.min_separation < g0 < spec.max_separation:
        allowed[:] = False
    more = _extra_mask(spec, grid, extra)
    if more is not None:
        allowed &= more[None]
    return _dp(spec, window, int(start), allowed, nb.shape[0])


def best_choice(best: BestPaths) -> np.ndarray:
    """Per batch entry, the endpoint column of the best path; ``-1`` if none.

    The best value wins; among equal values the smallest canonical path index (so this
    agrees with a plain first-argmax over the full enumeration).
    """
    vmax = best.values.max(axis=1, keepdims=True)
    tied = (best.values == vmax) & (best.values > -np.inf)
    key = np.where(tied, best.index, np.iinfo(np.int64).max)
    col = np.argmin(key, axis=1)
    col[~tied.any(axis=1)] = -1
    return col
