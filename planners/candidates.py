"""Candidate sets: the one interface every planner works on.

A team planning problem on a chain of ``N`` ordered vehicles is, for each vehicle ``n``,
a finite set of candidate paths (the paper's :math:`\\mathcal{P}^{(n)}`, or the k best
Voronoi paths of Example 2) with a return each, plus, for each adjacent pair
``(n, n+1)``, the set of feasible pairs of candidates (the paper's :math:`\\mathcal{F}`).
The lattice world (:mod:`planners.lattice`) and the plane world (:mod:`planners.plane`)
both build a :class:`ChainProblem`; the algorithms of :mod:`planners.chain_dp`,
:mod:`planners.best_leader` and :mod:`planners.best_paths` only see this.

Arithmetic convention (shared by every implementation, centralised or decentralised,
so that their tie-breaking agrees bit for bit): a path's return is accumulated step by
step in time order; a team's return is accumulated vehicle by vehicle in chain order,
``((R_1 + R_2) + R_3) + ...``; a pair's value is ``mu_i + R_j`` computed *before* the max.

Tie rule (the same everywhere): candidates are totally ordered by their index; among
joint plans of equal team return the chain DP returns the one whose index tuple
``(c_N, c_{N-1}, ..., c_1)`` is lexicographically smallest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .errors import ProblemError

__all__ = [
    "Metric",
    "CandidateSet",
    "PairSet",
    "ChainProblem",
    "separation_ok",
    "feasible_matrix",
    "pairs_from_samples",
    "explicit_problem",
    "team_return",
    "is_feasible",
]

Metric = Literal["lateral", "euclidean"]


@dataclass(frozen=True, eq=False)
class CandidateSet:
    """The decision set of one vehicle.

    Attributes
    ----------
    samples : ndarray, shape (K, S) or (K, S, D)
        Position of each candidate at ``S`` common time instants (lateral position for
        ``metric="lateral"``, a point in the plane for ``"euclidean"``). For the lattice
        sample 0 is the current position, samples 1..L the planned positions.
    returns : ndarray of float64, shape (K,)
        Return of each candidate; ``-inf`` marks a candidate that is not allowed
        (it leaves the state space, or a contingency rules it out).
    endpoints : ndarray of int64, shape (K,)
        Endpoint label of each candidate: candidates with the same label end in the
        same state (Algorithm 4.1 keeps one best path per endpoint).
    """

    samples: np.ndarray
    returns: np.ndarray
    endpoints: np.ndarray

    def __post_init__(self) -> None:
        k = self.returns.shape[0] if self.returns.ndim == 1 else -1
        if k < 0 or self.samples.ndim not in (2, 3) or self.samples.shape[0] != k:
            raise ProblemError(
                f"candidate set: samples {self.samples.shape} and returns {self.returns.shape} disagree"
            )
        if self.endpoints.shape != (k,):
            raise ProblemError("candidate set: endpoints must have one label per candidate")
        if np.isnan(self.returns).any() or np.isposinf(self.returns).any():
            raise ProblemError("candidate set: returns must be finite or -inf")

    @property
    def size(self) -> int:
        """Number of candidates ``K``."""
        return int(self.returns.shape[0])


@dataclass(frozen=True, eq=False)
class PairSet:
    """Feasible pairs between a predecessor set (``K_a``) and a successor set (``K_b``).

    Stored by successor (CSR): the feasible predecessors of successor ``j`` are
    ``pred[indptr[j]:indptr[j+1]]``, sorted ascending. The transpose (by predecessor) is
    built on first use.

    Attributes
    ----------
    n_pred, n_succ : int
        ``K_a`` and ``K_b``.
    indptr : ndarray of int64, shape (K_b + 1,)
    pred : ndarray of intp or int32, shape (nnz,)  (int32 when mapped from a pair file)
    """

    n_pred: int
    n_succ: int
    indptr: np.ndarray
    pred: np.ndarray
    _succ: np.ndarray | None = field(default=None, repr=False)
    _t_cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_pairs(cls, pred: np.ndarray, succ: np.ndarray, n_pred: int, n_succ: int) -> PairSet:
        """Build from unsorted pair lists ``(pred[q], succ[q])``."""
        pred = np.asarray(pred, dtype=np.int64)
        succ = np.asarray(succ, dtype=np.int64)
        order = np.lexsort((pred, succ))
        pred, succ = pred[order], succ[order]
        counts = np.bincount(succ, minlength=n_succ)
        indptr = np.zeros(n_succ + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        return cls(n_pred, n_succ, indptr, pred.astype(np.intp), succ.astype(np.intp))

    @classmethod
    def from_matrix(cls, feasible: np.ndarray) -> PairSet:
        """Build from a dense boolean matrix ``feasible[i, j]`` (shape (K_a, K_b))."""
        # Column-major scan gives pairs sorted by successor, then predecessor.
        succ, pred = np.nonzero(feasible.T)
        counts = np.bincount(succ, minlength=feasible.shape[1])
        indptr = np.zeros(feasible.shape[1] + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        return cls(feasible.shape[0], feasible.shape[1], indptr, pred.astype(np.intp), succ.astype(np.intp))

    @property
    def nnz(self) -> int:
        """Number of feasible pairs."""
        return int(self.pred.shape[0])

    @property
    def succ(self) -> np.ndarray:
        """Successor of every stored pair, shape (nnz,), aligned with :attr:`pred`."""
        if self._succ is None:
            counts = np.diff(self.indptr)
            object.__setattr__(self, "_succ", np.repeat(np.arange(self.n_succ, dtype=np.intp), counts))
        return self._succ  # type: ignore[return-value]

    def successors(self, i: int) -> np.ndarray:
        """Feasible successors of predecessor ``i``, sorted ascending."""
        indptr_t, succ_t = self._transpose()
        return succ_t[indptr_t[i] : indptr_t[i + 1]]

    def predecessors(self, j: int) -> np.ndarray:
        """Feasible predecessors of successor ``j``, sorted ascending."""
        return self.pred[self.indptr[j] : self.indptr[j + 1]]

    def _transpose(self) -> tuple[np.ndarray, np.ndarray]:
        if "t" not in self._t_cache:
            order = np.lexsort((self.succ, self.pred))
            counts = np.bincount(self.pred, minlength=self.n_pred)
            indptr_t = np.zeros(self.n_pred + 1, dtype=np.int64)
            np.cumsum(counts, out=indptr_t[1:])
            self._t_cache["t"] = (indptr_t, self.succ[order])
        return self._t_cache["t"]

    def dense(self) -> np.ndarray:
        """The boolean matrix, shape (K_a, K_b); for tests and small sets only."""
        out = np.zeros((self.n_pred, self.n_succ), dtype=bool)
        out[self.pred, self.succ] = True
        return out


@dataclass(frozen=True, eq=False)
class ChainProblem:
    """A team problem on a chain: candidate sets and the feasible pairs of each link.

    Attributes
    ----------
    vehicles : tuple of CandidateSet, length N
    links : tuple of PairSet, length N - 1
        ``links[n]`` holds the feasible pairs of vehicles ``n`` (predecessor) and ``n+1``.
    min_separation, max_separation : float
        The band ``A_lo < separation < A_hi`` the pairs were built from.
    metric : {"lateral", "euclidean"}
    """

    vehicles: tuple[CandidateSet, ...]
    links: tuple[PairSet, ...]
    min_separation: float
    max_separation: float
    metric: Metric = "lateral"

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise ProblemError("a team needs at least one vehicle")
        if len(self.links) != len(self.vehicles) - 1:
            raise ProblemError("a chain of N vehicles has N - 1 links")
        for n, link in enumerate(self.links):
            if link.n_pred != self.vehicles[n].size or link.n_succ != self.vehicles[n + 1].size:
                raise ProblemError(f"link {n}-{n + 1} does not match the candidate set sizes")

    @property
    def n_vehicles(self) -> int:
        """Team size ``N``."""
        return len(self.vehicles)

    def with_returns(self, returns: list[np.ndarray]) -> ChainProblem:
        """The same geometry with other returns (e.g. masked by contingencies)."""
        sets = tuple(
            CandidateSet(v.samples, np.asarray(r, dtype=np.float64), v.endpoints)
            for v, r in zip(self.vehicles, returns, strict=True)
        )
        return ChainProblem(sets, self.links, self.min_separation, self.max_separation, self.metric)


def separation_ok(
    a: np.ndarray, b: np.ndarray, lo: float, hi: float, metric: Metric
) -> np.ndarray:
    """Whether ``lo < sep(a, b) < hi`` holds at every sample.

    Parameters
    ----------
    a, b : ndarray, shape (..., S) for ``"lateral"`` or (..., S, D) for ``"euclidean"``
        Broadcastable sample arrays of the predecessor and the successor.
    lo, hi : float
        The strict band ``(A_lo, A_hi)``.
    metric : {"lateral", "euclidean"}
        ``"lateral"``: signed ``b - a`` (order matters, as in the paper's
        :math:`\\mathcal{F}`); ``"euclidean"``: ``||b - a||``.

    Returns
    -------
    ndarray of bool, the broadcast shape without the sample axes.
    """
    if metric == "lateral":
        d = b - a
        return np.all((d > lo) & (d < hi), axis=-1)
    if metric == "euclidean":
        diff = b - a
        d = np.sqrt(np.sum(diff * diff, axis=-1))
        return np.all((d > lo) & (d < hi), axis=-1)
    raise ProblemError(f"unknown metric {metric!r} (expected 'lateral' or 'euclidean')")


def pairs_from_samples(
    a: CandidateSet, b: CandidateSet, lo: float, hi: float, metric: Metric
) -> PairSet:
    """Feasible pairs of two explicit candidate sets, checked sample by sample.

    Notes
    -----
    ``O(K_a K_b S)`` time, ``O(K_a K_b)`` memory (one sample at a time). Used for the
    plane world (K = 50) and the reduced sets of Algorithm 6.1; the full lattice
    enumeration uses the spacing cache of :mod:`planners.lattice` instead.
    """
    return PairSet.from_matrix(feasible_matrix(a, b, lo, hi, metric))


def feasible_matrix(a: CandidateSet, b: CandidateSet, lo: float, hi: float, metric: Metric) -> np.ndarray:
    """Boolean ``(K_a, K_b)``: which pairs keep ``lo < sep < hi`` at every sample.

    Checked one sample at a time (``O(K_a K_b)`` memory), from the samples alone.

    Raises
    ------
    ProblemError
        If the two sets' samples differ in shape.
    """
    if a.samples.shape[1:] != b.samples.shape[1:]:
        raise ProblemError("adjacent candidate sets must have samples of the same shape")
    ok = np.ones((a.size, b.size), dtype=bool)
    for t in range(a.samples.shape[1]):
        # t:t+1 keeps a sample axis of one, for either metric's sample layout.
        ok &= separation_ok(a.samples[:, None, t : t + 1], b.samples[None, :, t : t + 1], lo, hi, metric)
    return ok


def explicit_problem(
    sets: list[CandidateSet], lo: float, hi: float, metric: Metric = "lateral"
) -> ChainProblem:
    """A :class:`ChainProblem` whose links are checked from the samples directly."""
    if not lo < hi:
        raise ProblemError(f"min_separation {lo} must be below max_separation {hi}")
    links = tuple(pairs_from_samples(sets[n], sets[n + 1], lo, hi, metric) for n in range(len(sets) - 1))
    return ChainProblem(tuple(sets), links, float(lo), float(hi), metric)


def team_return(problem: ChainProblem, choices: np.ndarray | Sequence[int]) -> float:
    """Team return of a joint choice, accumulated in chain order (the shared convention)."""
    total = 0.0
    for v, c in zip(problem.vehicles, choices, strict=True):
        total = total + float(v.returns[int(c)])
    return total


def is_feasible(problem: ChainProblem, choices: np.ndarray | list[int]) -> bool:
    """Whether a joint choice is allowed: finite returns and every link pair feasible."""
    cs = [int(c) for c in choices]
    if any(not np.isfinite(v.returns[c]) for v, c in zip(problem.vehicles, cs, strict=True)):
        return False
    for n, link in enumerate(problem.links):
        preds = link.predecessors(cs[n + 1])
        k = np.searchsorted(preds, cs[n])
        if k >= preds.shape[0] or preds[k] != cs[n]:
            return False
    return True
