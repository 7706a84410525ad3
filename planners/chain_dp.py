"""The exact team optimum: Algorithms 3.1 and 3.3 (chain DP) and a brute-force oracle.

Three implementations of problem (6) of the paper, which must agree exactly (value and,
under the tie rule of :mod:`planners.candidates`, the joint choice):

* :func:`chain_dp` — the fast chain DP over the sparse feasible pairs (never builds the
  ``|P| x |P|`` matrix): a gather and a segmented max per link.
* :func:`chain_dp_naive` — the reference, written as the paper writes it: the full matrix
  ``M^{(n)}`` of every pair, ``-inf`` where infeasible, column max and argmax.
* :func:`brute_force` — enumeration of every feasible joint plan; the test oracle.

The forward pass is split out (:func:`forward_step`, :func:`backtrack`) because the
decentralised protocol runs exactly these steps, one vehicle per process.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .candidates import ChainProblem, PairSet, feasible_matrix, separation_ok
from .errors import InfeasibleError, PlannerError

__all__ = [
    "ChainResult",
    "predecessor_rank",
    "forward_step",
    "first_argmax",
    "backtrack",
    "chain_dp",
    "chain_dp_naive",
    "brute_force",
    "BRUTE_FORCE_LIMIT",
]

#: Largest number of partial joint plans the brute force will hold at once.
BRUTE_FORCE_LIMIT = 20_000_000


@dataclass(frozen=True)
class ChainResult:
    """Result of an exact chain DP.

    Attributes
    ----------
    value : float
        The optimal team return (chain-order accumulation).
    choices : tuple of int, length N
        Candidate index of each vehicle.
    """

    value: float
    choices: tuple[int, ...]


def first_argmax(values: np.ndarray) -> int:
    """Index of the first maximum (the tie rule); raises if every value is ``-inf``."""
    if values.shape[0] == 0:
        raise InfeasibleError("no feasible joint plan (a vehicle has no candidates)")
    j = int(np.argmax(values))
    if values[j] == -np.inf:
        raise InfeasibleError("no feasible joint plan")
    return j


def predecessor_rank(mu_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Order predecessors by the tie rule: larger ``mu`` first, then smaller index.

    Returns ``(order, rank)`` with ``order[rank[i]] == i``; both int32, shape (K_a,).
    """
    k = mu_prev.shape[0]
    order = np.lexsort((np.arange(k), -mu_prev)).astype(np.int32)
    rank = np.empty(k, dtype=np.int32)
    rank[order] = np.arange(k, dtype=np.int32)
    return order, rank


#: Pairs gathered at once from a non-intp ``pred`` (numpy casts the indices to intp first).
_GATHER_CHUNK = 1 << 16


def _gather(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``values[index]``; an int32 ``index`` (pair files) is cast a chunk at a time, so no
    temporary intp copy of all of it is made (2.4 MB a step at L = 5, kept by the heap)."""
    if index.dtype == np.intp or index.shape[0] <= _GATHER_CHUNK:
        return np.take(values, index)
    out = np.empty(index.shape[0], dtype=values.dtype)
    for i in range(0, index.shape[0], _GATHER_CHUNK):
        np.take(values, index[i : i + _GATHER_CHUNK], out=out[i : i + _GATHER_CHUNK])
    return out


def forward_step(mu_prev: np.ndarray, returns: np.ndarray, link: PairSet) -> tuple[np.ndarray, np.ndarray]:
    """One step 2a–2b of Algorithm 3.3 over sparse pairs.

    Parameters
    ----------
    mu_prev : ndarray of float64, shape (K_a,)
        ``mu^{(n-1)}``: best return of vehicles 1..n-1 given each candidate of n-1.
    returns : ndarray of float64, shape (K_b,)
        ``R(p_j^{(n)})``.
    link : PairSet
        Feasible pairs between n-1 and n.

    Returns
    -------
    mu : ndarray of float64, shape (K_b,)
        ``mu_j^{(n)} = max_i (mu_i^{(n-1)} + R_j)`` over feasible ``i``; ``-inf`` if none.
    arg : ndarray of int64, shape (K_b,)
        ``I^{(n)}``: the maximising ``i``; ``-1`` where ``mu`` is ``-inf``. Among
        maximisers, the one with the larger ``mu_i`` (this differs from plain ``m_ij``
        order only when the addition rounds), then the smaller index.

    Notes
    -----
    Since ``x -> fl(x + R_j)`` is non-decreasing, ``max_i fl(mu_i + R_j) =
    fl(max_i mu_i + R_j)``: the max over a column of the paper's ``M`` is the feasible
    predecessor of best rank in the order above. So the step is one sort of ``K_a``
    values, one gather of ranks and one segmented min over the ``nnz`` feasible pairs
    (about 3% of ``|P|^2`` for Example 1 at L = 5): ``O(K_a log K_a + nnz)``.
    """
    kb = link.n_succ
    mu = np.full(kb, -np.inf)
    arg = np.full(kb, -1, dtype=np.int64)
    if link.nnz == 0:
        return mu, arg
    order, rank = predecessor_rank(mu_prev)
    starts = link.indptr[:-1]
    nonempty = np.flatnonzero(link.indptr[1:] > starts)
    best = np.minimum.reduceat(_gather(rank, link.pred), starts[nonempty])
    chosen = order[best].astype(np.int64)
    mu[nonempty] = mu_prev[chosen] + returns[nonempty]
    arg[nonempty] = chosen
    arg[mu == -np.inf] = -1  # a feasible predecessor that is itself infeasible
    return mu, arg


def backtrack(mu_last: np.ndarray, args: list[np.ndarray]) -> tuple[float, tuple[int, ...]]:
    """Steps 3–4 of Algorithm 3.3: pick the last vehicle's best candidate and walk back."""
    j = first_argmax(mu_last)
    value = float(mu_last[j])
    choices = [j]
    for arg in reversed(args):
        j = int(arg[j])
        choices.append(j)
    return value, tuple(reversed(choices))


def chain_dp(problem: ChainProblem) -> ChainResult:
    """Algorithm 3.3 (and 3.1 for N = 2): the exact team optimum over sparse pairs.

    Parameters
    ----------
    problem : ChainProblem

    Returns
    -------
    ChainResult

    Raises
    ------
    InfeasibleError
        When no joint plan satisfies every link.

    Notes
    -----
    ``O(sum_n nnz_n)`` time, linear in ``N`` (Section 3, Lemma 3.4 gives
    ``O(N L |U|^{2L})`` for the dense matrix form).
    """
    mu = problem.vehicles[0].returns.astype(np.float64, copy=True)
    args: list[np.ndarray] = []
    for n, link in enumerate(problem.links):
        mu, arg = forward_step(mu, problem.vehicles[n + 1].returns, link)
        args.append(arg)
    value, choices = backtrack(mu, args)
    return ChainResult(value, choices)


def chain_dp_naive(problem: ChainProblem) -> ChainResult:
    """Algorithm 3.3 exactly as written: the full matrix ``M^{(n)}`` per link.

    Feasibility is checked from the candidates' samples (not from ``problem.links``), so
    this is also an independent check of the pair enumeration.

    Notes
    -----
    ``O(N S |P|^2)`` time and ``O(|P|^2)`` memory (Lemma 3.4); about 80 MB per link for
    the paper's ``|P| = 3125``. The reference the fast DP is benchmarked against.
    """
    lo, hi, metric = problem.min_separation, problem.max_separation, problem.metric
    first = problem.vehicles[0]
    mu = first.returns.astype(np.float64, copy=True)
    args: list[np.ndarray] = []
    for n in range(1, problem.n_vehicles):
        a, b = problem.vehicles[n - 1], problem.vehicles[n]
        feasible = feasible_matrix(a, b, lo, hi, metric)  # from the samples, not problem.links
        m = mu[:, None] + b.returns[None, :]
        m[~feasible] = -np.inf
        if m.size == 0:
            raise InfeasibleError("no feasible joint plan (a vehicle has no candidates)")
        col_max = m.max(axis=0)
        # Tie rule among maximisers: larger mu_i, then smaller i (see forward_step).
        tied = np.where((m == col_max[None, :]) & feasible, mu[:, None], -np.inf)
        arg = np.argmax(tied, axis=0)
        mu = col_max
        arg = np.where(mu == -np.inf, -1, arg)
        args.append(arg)
    value, choices = backtrack(mu, args)
    return ChainResult(value, choices)


def brute_force(problem: ChainProblem, limit: int = BRUTE_FORCE_LIMIT) -> ChainResult:
    """Enumerate every feasible joint plan and take the best (the test oracle).

    Feasibility is checked from the samples, independently of ``problem.links``. Among
    equal team returns the lexicographically smallest ``(c_N, ..., c_1)`` wins.

    Notes
    -----
    ``O(prod_n K_n)`` in the worst case (Section 3: ``O(|U|^{LN})``); partial plans that
    break a link are pruned as they are built. Raises :class:`PlannerError` beyond
    ``limit`` partial plans.
    """
    lo, hi, metric = problem.min_separation, problem.max_separation, problem.metric
    first = problem.vehicles[0]
    alive = np.flatnonzero(np.isfinite(first.returns))
    plans = alive[:, None]
    sums = first.returns[alive].astype(np.float64)
    for n in range(1, problem.n_vehicles):
        a, b = problem.vehicles[n - 1], problem.vehicles[n]
        last = plans[:, -1]
        ok_b = np.flatnonzero(np.isfinite(b.returns))
        feas = separation_ok(a.samples[last][:, None], b.samples[ok_b][None, :], lo, hi, metric)
        p_idx, j_idx = np.nonzero(feas)
        if p_idx.shape[0] > limit:
            raise PlannerError(f"brute force would hold {p_idx.shape[0]} partial plans (limit {limit})")
        plans = np.concatenate([plans[p_idx], ok_b[j_idx][:, None]], axis=1)
        sums = sums[p_idx] + b.returns[ok_b[j_idx]]
    if sums.shape[0] == 0:
        raise InfeasibleError("no feasible joint plan")
    best = sums.max()
    top = plans[sums == best]
    # np.lexsort: the last key is the primary one, so pass c_1 .. c_N.
    order = np.lexsort(tuple(top[:, n] for n in range(top.shape[1])))
    return ChainResult(float(best), tuple(int(c) for c in top[order[0]]))
