"""How many feasible pairs and joint plans a lattice team has, counted without enumerating any.

Whether two UAVs' paths keep their spacing inside the band depends only on the spacing at
every step, so the feasible prefix pairs of two UAVs are a walk over the spacings, step by
step, weighted by how many control pairs make each change (:func:`pair_counts`); the feasible
joint plans of a team, a walk over its ``N - 1`` spacings (:func:`joint_plan_count`). Deep
inside a wide band nothing binds, so every spacing more than ``L (max U - min U)`` from both
edges counts alike (:func:`spacing_groups`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from .lattice import LatticeSpec

__all__ = ["MAX_WALK_STATES", "band_range", "pair_counts", "spacing_groups", "joint_plan_count"]

#: Largest spacing-state space :func:`joint_plan_count` walks (beyond it, it gives up).
MAX_WALK_STATES = 1 << 20


def band_range(spec: LatticeSpec) -> tuple[int, int]:
    """Smallest and largest integer spacing strictly inside the band."""
    return int(np.floor(spec.min_separation)) + 1, int(np.ceil(spec.max_separation)) - 1


def _span(controls: Sequence[int]) -> int:
    return max(controls) - min(controls)


def _differences(controls: tuple[int, ...]) -> tuple[int, np.ndarray]:
    """``(offset, c)``: ``c[k]`` control pairs ``(a, b)`` change a spacing by ``k - offset``."""
    u = np.asarray(controls, dtype=np.int64)
    span = int(u.max() - u.min())
    used = np.zeros(span + 1)
    used[u - u.min()] = 1.0
    return span, np.convolve(used, used[::-1])


@lru_cache(maxsize=4096)
def _edge_counts(controls: tuple[int, ...], lookahead: int, below: int, above: int) -> tuple[int, ...]:
    """Prefix pair counts of a spacing ``below`` steps above the band's bottom and ``above`` below its top."""
    offset, diff = _differences(controls)
    # float64: exact while counts stay below 2^53, that is for any |P| up to 9e7 paths.
    state = np.zeros(below + above + 1)
    state[below] = 1.0
    out = [1]
    for _ in range(lookahead):
        state = np.convolve(state, diff)[offset : offset + state.shape[0]]
        out.append(int(round(float(state.sum()))))
    return tuple(out)


def pair_counts(spec: LatticeSpec, spacing: int) -> tuple[int, ...]:
    """Feasible prefix pairs of two UAVs ``spacing`` apart after steps ``0 .. L`` (the last: the pair set's size).

    Exact, from a walk over the spacings (a pair's feasibility depends only on the spacing at
    every step); ``O(L span^2)``, remembered by the distance to the band's edges, beyond which
    the band does not bind.
    """
    lo, hi = band_range(spec)
    if not lo <= spacing <= hi or not spec.min_separation < spacing < spec.max_separation:
        return (0,) * (spec.lookahead + 1)
    reach = spec.lookahead * _span(spec.controls) + 1
    controls = tuple(int(u) for u in spec.controls)
    return _edge_counts(controls, int(spec.lookahead), min(spacing - lo, reach), min(hi - spacing, reach))


def spacing_groups(spec: LatticeSpec, field_width: int | None) -> list[tuple[int, int]]:
    """Spacings a team can have (in the band, and on a field less than its width), as
    ``(spacing, how many alike)``: deep inside a wide band every spacing has the same pairs."""
    lo, hi = band_range(spec)
    if field_width is not None:
        hi = min(hi, int(field_width) - 1)
    if hi < lo:
        return []
    reach = spec.lookahead * _span(spec.controls) + 1
    if hi - lo + 1 <= 2 * reach + 1:
        return [(d, 1) for d in range(lo, hi + 1)]
    edges = [(d, 1) for d in (*range(lo, lo + reach), *range(hi - reach + 1, hi + 1))]
    return [*edges, (lo + reach, hi - lo + 1 - 2 * reach)]


def joint_plan_count(spec: LatticeSpec, n: int, gaps: Sequence[int] | None) -> float | None:
    """Feasible joint plans of ``n`` UAVs at spacings ``gaps`` (``None``: the most over every start).

    A walk over the team's ``n - 1`` spacings, one step at a time, summing over every control
    vector one UAV at a time; ``None`` when the state space is too large to walk.
    """
    P = float(spec.n_paths)
    if n == 1:
        return P
    controls = np.asarray(spec.controls, dtype=np.int64)
    reach = spec.lookahead * _span(spec.controls)
    lo, hi = band_range(spec)
    if gaps is None:
        if hi - lo > 2 * reach:  # deep inside a wide band nothing binds: every joint plan
            return P**n
        axes = [(lo, hi)] * (n - 1)
    else:
        axes = [(max(lo, g - reach), min(hi, g + reach)) for g in gaps]
    sizes = [b - a + 1 for a, b in axes]
    u = len(controls)
    if math.prod(sizes) * u > MAX_WALK_STATES or max(sizes) ** 2 * u * u > MAX_WALK_STATES:
        return None
    # moves[i][g', v, g, w] = 1 when spacing i goes from g to g' as UAV i flies control w and UAV i+1 control v.
    moves = []
    for (a, b) in axes:
        g = np.arange(a, b + 1)
        change = controls[None, :, None, None] - controls[None, None, None, :]  # v - w
        moves.append((g[:, None, None, None] == g[None, None, :, None] + change).astype(np.float64))
    count = np.ones(sizes)
    for _ in range(spec.lookahead):
        # From the right: the last UAV's control, then each spacing's old value in turn.
        last = moves[-1].sum(axis=1)  # (g', g, w): the last UAV's control summed out
        x = np.tensordot(count, last, axes=([n - 2], [0]))  # (..., g_{n-2}, w)
        for i in range(n - 3, -1, -1):
            # Axis i holds spacing i's new value; the last axis is UAV i+1's control.
            x = np.moveaxis(x, i, -2)  # (..., g'_i, v)
            x = np.tensordot(x, moves[i], axes=([x.ndim - 2, x.ndim - 1], [0, 1]))  # (..., g_i, w)
            x = np.moveaxis(x, -2, i)
        count = x.sum(axis=-1)  # UAV 0's control
    if gaps is None:
        return float(count.max())
    return float(count[tuple(g - a for g, (a, _) in zip(gaps, axes))])
