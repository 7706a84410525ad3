""":class:`~agent.world.AgentWorld` of the plane (the paper's Example 2).

A UAV's decision set is its own k best Voronoi paths (L = 1: one decision, the whole
path), sampled at the team's common instants; its returns are what its own sensor
footprint would see along each of them. Everything another UAV needs travels in
messages as explicit samples (K, S, 2) with the Euclidean metric — the same rounds as
the lattice, no other vehicle's geometry or dynamics needed.

The plane world has no receding horizon (one stage); a path's "contingency" is its
cheapest candidate, and the fault-safety argument of ``docs/faults.md`` (which rests on
straight flight keeping spacings) does not apply here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planners import CandidateSet, PairSet
from planners.candidates import pairs_from_samples, separation_ok
from planners.myopic import BestPaths
from planners.plane.candidates import VehicleCandidates
from scenario.world import plane_contingency

from .world import Side

__all__ = ["PlaneWorld"]


class PlaneWorld:
    """One UAV's view of the plane world.

    Parameters
    ----------
    candidates : VehicleCandidates
        This UAV's own candidate paths and returns (from its own planning and sensing).
    min_separation, max_separation : float
        The band ``A_lo < ||s_n[t] - s_{n+1}[t]|| < A_hi`` (km).
    """

    def __init__(self, candidates: VehicleCandidates, min_separation: float, max_separation: float) -> None:
        self.lo, self.hi = float(min_separation), float(max_separation)
        self.samples = np.asarray(candidates.samples, dtype=np.float64)  # (K, S, 2)
        self.returns = np.asarray(candidates.returns, dtype=np.float64)
        self.lookahead = int(self.samples.shape[1])
        self.path_shape = tuple(self.samples.shape[1:])
        self._own = CandidateSet(self.samples, self.returns, np.zeros(self.samples.shape[0], dtype=np.int64))

    # -- geometry --------------------------------------------------------------------

    def to_paths(self, batch: np.ndarray) -> np.ndarray:
        return np.asarray(batch, dtype=np.float64).reshape((-1,) + self.path_shape)

    def pack(self, paths: np.ndarray) -> np.ndarray:
        return np.asarray(paths, dtype=np.float64).reshape((-1,) + self.path_shape)

    def candidates(self, stage: int, position: np.ndarray) -> CandidateSet:
        return self._own

    def prepare(self, stage: int, position: np.ndarray, algorithm: str) -> None:
        """Nothing to compute ahead: the candidate set is built once, at start-up."""

    def fixed(self, stage: int, position: np.ndarray, path: np.ndarray) -> CandidateSet:
        p = self.to_paths(np.asarray(path)[None])
        return CandidateSet(p, np.array([self.path_value(stage, position, path)]), np.zeros(1, dtype=np.int64))

    def is_full(self, own: CandidateSet) -> bool:
        return own is self._own

    def describe(self, position: np.ndarray, own: CandidateSet) -> dict[str, Any]:
        return {"origin": np.asarray(position, dtype=np.float64).reshape(-1), "samples": own.samples}

    def link_from(
        self, origin: np.ndarray, samples: np.ndarray | None, position: np.ndarray, own: CandidateSet
    ) -> PairSet:
        if samples is None:
            raise ValueError("plane forward message without samples")
        pred = self.to_paths(samples)
        if pred.shape[1:] != own.samples.shape[1:]:
            raise ValueError(f"samples of shape {np.shape(samples)} do not match this team's instants")
        pred_set = CandidateSet(pred, np.zeros(pred.shape[0]), np.zeros(pred.shape[0], dtype=np.int64))
        return pairs_from_samples(pred_set, own, self.lo, self.hi, "euclidean")

    def plan_of(self, own: CandidateSet, choice: int) -> np.ndarray:
        return own.samples[int(choice)].astype(np.float64)

    def feasible_with(self, own: CandidateSet, path: np.ndarray, side: Side) -> np.ndarray:
        nb = self.to_paths(np.asarray(path)[None])
        return separation_ok(own.samples, nb, self.lo, self.hi, "euclidean")

    def path_value(self, stage: int, position: np.ndarray, path: np.ndarray) -> float:
        p = self.to_paths(np.asarray(path)[None])[0]
        hits = np.flatnonzero(np.all(np.isclose(self.samples, p[None], atol=1e-12), axis=(1, 2)))
        return float(self.returns[hits[0]]) if hits.size else -np.inf

    # -- Algorithms 4.1 / 4.3 over the candidate set ---------------------------------

    def _best(self, ok: np.ndarray) -> BestPaths:
        """Per batch row of ``ok`` (B, K): the best allowed candidate (one endpoint label)."""
        vals = np.where(ok, self.returns[None, :], -np.inf)
        k = np.argmax(vals, axis=1) if vals.shape[1] else np.zeros(vals.shape[0], dtype=np.int64)
        best = vals[np.arange(vals.shape[0]), k] if vals.shape[1] else np.full(vals.shape[0], -np.inf)
        index = np.where(best > -np.inf, k, -1)
        paths = self.samples[np.maximum(k, 0)] if self.samples.shape[0] else np.zeros((vals.shape[0],) + self.path_shape)
        return BestPaths(np.zeros(1, dtype=np.int64), best[:, None], paths[:, None], index[:, None])

    def _extra_ok(self, extra: list | None) -> np.ndarray:
        ok = np.ones(self.samples.shape[0], dtype=bool)
        for path, side in extra or []:
            ok &= self.feasible_with(self._own, path, side)
        return ok

    def myopic(self, stage: int, position: np.ndarray, extra: list | None = None) -> BestPaths:
        return self._best(self._extra_ok(extra)[None, :])

    def constrained(
        self, stage: int, position: np.ndarray, neighbour_start: np.ndarray, neighbour_paths: np.ndarray,
        side: Side, extra: list | None = None,
    ) -> BestPaths:
        nb = self.to_paths(neighbour_paths)
        if nb.shape[1:] != self.path_shape:
            raise ValueError("neighbour paths do not match this team's instants")
        own = self.samples[None, :]  # (1, K, S, 2)
        if side == "left":
            ok = separation_ok(nb[:, None], own, self.lo, self.hi, "euclidean")
        else:
            ok = separation_ok(own, nb[:, None], self.lo, self.hi, "euclidean")
        return self._best(ok & self._extra_ok(extra)[None, :])

    def straight(self, position: np.ndarray) -> np.ndarray:
        return plane_contingency(self.samples, position, self.lookahead)

    def roll(self, path: np.ndarray, steps: int) -> np.ndarray:
        return np.asarray(path, dtype=np.float64).copy()
