"""Optimal best path cooperative search: Algorithm 6.1.

Algorithm 3.3 restricted to best paths. Vehicle 1's set is its best myopic path to each
endpoint, :math:`\\mathcal{C}^{(1)} = \\mathcal{C}(x_1)`. For each later vehicle ``n`` and
each path ``i`` kept for ``n-1``, the best paths constrained by ``i`` to each endpoint
``e`` are :math:`\\mathcal{C}_i^{(n)}`, worth ``m_ie = mu_i + R(p_{e|i})``; steps 2b–2c
keep, for each endpoint ``e``, the constrained path of the best predecessor
``I_e = argmax_i m_ie``, so :math:`\\mathcal{C}^{(n)}` again holds one path per endpoint.
Step 3 takes the best endpoint of vehicle ``N`` and step 4 walks back through ``I``.

Ties: the first maximising predecessor (sets are ordered by endpoint, ascending), and
the smallest endpoint at the end. Pairs are feasible by construction.

:func:`reduced_step` is one step 2 over explicit inputs; the decentralised protocol
runs it in each agent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .candidates import ChainProblem
from .chain_dp import backtrack
from .errors import InfeasibleError
from .lattice import FieldWindow, LatticeSpec, check_positions
from .myopic import best_constrained_paths, best_myopic_paths

__all__ = ["BestPathsResult", "reduced_step", "optimal_best_path_lattice", "optimal_best_path"]


@dataclass(frozen=True)
class BestPathsResult:
    """Result of Algorithm 6.1.

    Attributes
    ----------
    value : float
        ``max mu^{(N)}``.
    choices : tuple of int
        Candidate (canonical path) index of each vehicle.
    set_sizes : tuple of int
        ``|C^{(n)}|`` for each vehicle.
    """

    value: float
    choices: tuple[int, ...]
    set_sizes: tuple[int, ...]


def reduced_step(mu_prev: np.ndarray, constrained: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 2a-ii to 2c for one vehicle.

    Parameters
    ----------
    mu_prev : ndarray of float64, shape (B,)
        ``mu^{(n-1)}`` over the kept paths of vehicle ``n-1``.
    constrained : ndarray of float64, shape (B, E)
        ``R(p_{e|i})``: return of the best path to endpoint ``e`` constrained by kept
        path ``i``, ``-inf`` where there is none.

    Returns
    -------
    keep : ndarray of int64, shape (E',)
        The endpoints (columns) that have a feasible path, ascending.
    mu : ndarray of float64, shape (E',)
        ``mu^{(n)}`` over them.
    arg : ndarray of int64, shape (E',)
        ``I^{(n)}``: the first maximising predecessor row.
    """
    m = mu_prev[:, None] + constrained
    arg = np.argmax(m, axis=0) if m.shape[0] else np.zeros(m.shape[1], dtype=np.int64)
    mu = m[arg, np.arange(m.shape[1])] if m.shape[0] else np.full(m.shape[1], -np.inf)
    keep = np.flatnonzero(mu > -np.inf)
    return keep, mu[keep], arg[keep].astype(np.int64)


def _finish(mus: np.ndarray, args: list[np.ndarray], index: list[np.ndarray], sizes: list[int]) -> BestPathsResult:
    if mus.shape[0] == 0:
        raise InfeasibleError("optimal best path: no feasible path for some vehicle")
    value, rows = backtrack(mus, args)  # every kept mu is finite
    return BestPathsResult(value, tuple(int(index[n][r]) for n, r in enumerate(rows)), tuple(sizes))


def optimal_best_path_lattice(spec: LatticeSpec, window: FieldWindow, positions: np.ndarray) -> BestPathsResult:
    """Algorithm 6.1 on the lattice, with the DPs of Algorithms 4.1 and 4.3.

    Parameters
    ----------
    spec : LatticeSpec
    window : FieldWindow
    positions : ndarray of int, shape (N,)

    Returns
    -------
    BestPathsResult
        ``choices`` are canonical path indices.

    Notes
    -----
    ``|C^{(n)}| <= L (|U| - 1) + 1`` endpoints, each needing one constrained DP of
    ``O(L^2 |U|)``: ``O(N L^3 |U|^2)`` work in ``N`` batched DP calls (Lemma 6.2 states
    ``O(N L^2 |U|^2)``).
    """
    pos = check_positions(spec, window, positions)
    first = best_myopic_paths(spec, window, int(pos[0]))
    keep = np.flatnonzero(first.values[0] > -np.inf)
    mu = first.values[0, keep]
    kept_paths = first.paths[0, keep]
    index = [first.index[0, keep]]
    args: list[np.ndarray] = []
    sizes = [int(keep.shape[0])]
    for n in range(1, pos.shape[0]):
        if mu.shape[0] == 0:
            break
        bp = best_constrained_paths(spec, window, int(pos[n]), int(pos[n - 1]), kept_paths, "left")
        cols, mu, arg = reduced_step(mu, bp.values)
        kept_paths = bp.paths[arg, cols]
        index.append(bp.index[arg, cols])
        args.append(arg)
        sizes.append(int(cols.shape[0]))
    return _finish(mu, args, index, sizes)


def _best_per_endpoint(returns: np.ndarray, endpoints: np.ndarray, idx: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Candidate index of the best of ``idx`` for each label (``-1`` if none); ties: smallest index."""
    out = np.full(labels.shape[0], -1, dtype=np.int64)
    if idx.shape[0] == 0:
        return out
    r = returns[idx]
    ok = r > -np.inf
    idx, r = idx[ok], r[ok]
    col = np.searchsorted(labels, endpoints[idx])
    # Sort by (label, -return, index) and keep the first of each label.
    order = np.lexsort((idx, -r, col))
    col_s = col[order]
    first = np.ones(order.shape[0], dtype=bool)
    first[1:] = col_s[1:] != col_s[:-1]
    out[col_s[first]] = idx[order][first]
    return out


def optimal_best_path(problem: ChainProblem) -> BestPathsResult:
    """Algorithm 6.1 over explicit candidate sets (Example 2, and the enumeration reference).

    :math:`\\mathcal{C}(x)` is the best candidate of each endpoint label and
    :math:`\\mathcal{C}(x | p_i)` the best candidate of each label among those feasible
    with ``p_i``. With a single endpoint label per vehicle (every Voronoi path ends at
    the goal) this degenerates to the leader-1 wave of Algorithm 5.1.

    Notes
    -----
    ``O(N E K)`` with ``E`` labels and ``K`` candidates per vehicle.
    """
    v0 = problem.vehicles[0]
    labels = np.unique(v0.endpoints)
    best0 = _best_per_endpoint(v0.returns, v0.endpoints, np.arange(v0.size), labels)
    kept = best0[best0 >= 0]
    mu = v0.returns[kept].astype(np.float64)
    index = [kept]
    args: list[np.ndarray] = []
    sizes = [int(kept.shape[0])]
    for n in range(1, problem.n_vehicles):
        v = problem.vehicles[n]
        labels = np.unique(v.endpoints)
        table = np.full((kept.shape[0], labels.shape[0]), -1, dtype=np.int64)
        for b, c in enumerate(kept):
            table[b] = _best_per_endpoint(v.returns, v.endpoints, problem.links[n - 1].successors(int(c)), labels)
        constrained = np.where(table >= 0, v.returns[np.maximum(table, 0)], -np.inf)
        cols, mu, arg = reduced_step(mu, constrained)
        kept = table[arg, cols]
        index.append(kept)
        args.append(arg)
        sizes.append(int(cols.shape[0]))
    return _finish(mu, args, index, sizes)
