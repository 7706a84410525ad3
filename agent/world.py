"""What a protocol round needs from the world a UAV flies in.

The rounds of :mod:`agent.rounds` are written against :class:`AgentWorld`; the lattice
world (Example 1) implements it here. Candidate geometry travels in messages — for the
full lattice enumeration as the sender's origin (every vehicle shares ``U`` and ``L``,
mission parameters), otherwise as explicit samples — so no agent needs another
vehicle's dynamics or returns.

Conventions: a *path* is positions at steps 1..L, shape (L, D); explicit candidate
samples in messages are paths (the sender's start travels as ``origin``); a
:class:`~planners.CandidateSet` of this agent has samples at steps 0..L.
"""

from __future__ import annotations

from typing import Any, Literal, Protocol

import numpy as np

from planners import CandidateSet, LatticeSpec, PairSet
from planners.candidates import pairs_from_samples, separation_ok
from planners.lattice import lattice_candidates, path_offsets, spacing_pairs
from planners.myopic import BestPaths, best_constrained_paths, best_myopic_paths
from scenario.world import hold, lattice_roll

from .sensor import LatticeSensor

__all__ = ["AgentWorld", "LatticeWorld", "Side"]

Side = Literal["left", "right"]


class AgentWorld(Protocol):
    """The world interface of one agent (its own sensing and dynamics only)."""

    lookahead: int
    #: Shape of one path as the planners return it (lattice: (L,); plane: (S, 2)).
    path_shape: tuple[int, ...]

    def candidates(self, stage: int, position: np.ndarray) -> CandidateSet:
        """This vehicle's full candidate set for ``stage`` from ``position``."""

    def prepare(self, stage: int, position: np.ndarray, algorithm: str) -> None:
        """Compute ahead what a round of ``algorithm`` at ``stage`` starts from (may do nothing)."""

    def to_paths(self, batch: np.ndarray) -> np.ndarray:
        """Planner or message paths (B, ...) as float paths (B, L, D)."""

    def pack(self, paths: np.ndarray) -> np.ndarray:
        """Float paths (B, L, D) as message samples (lattice: integers (B, L))."""

    def fixed(self, stage: int, position: np.ndarray, path: np.ndarray) -> CandidateSet:
        """A one-candidate set: exactly ``path`` (a head of a segment flies its contingency)."""

    def is_full(self, own: CandidateSet) -> bool:
        """Whether ``own`` is the full enumeration (so the origin alone describes it)."""

    def describe(self, position: np.ndarray, own: CandidateSet) -> dict[str, Any]:
        """Message fields (``origin``, ``samples``) that let the successor rebuild ``own``."""

    def link_from(
        self, origin: np.ndarray, samples: np.ndarray | None, position: np.ndarray, own: CandidateSet
    ) -> PairSet:
        """Feasible pairs between the predecessor's described set and ``own``."""

    def plan_of(self, own: CandidateSet, choice: int) -> np.ndarray:
        """Path (L, D) of candidate ``choice``."""

    def feasible_with(self, own: CandidateSet, path: np.ndarray, side: Side) -> np.ndarray:
        """Which candidates stay in the band with a fixed neighbour ``path`` on ``side``."""

    def path_value(self, stage: int, position: np.ndarray, path: np.ndarray) -> float:
        """Sensed return of ``path`` (``-inf`` if it leaves the field)."""

    def myopic(self, stage: int, position: np.ndarray, extra: list | None = None) -> BestPaths:
        """Algorithm 4.1 (with optional fixed-path constraints)."""

    def constrained(
        self, stage: int, position: np.ndarray, neighbour_start: np.ndarray, neighbour_paths: np.ndarray,
        side: Side, extra: list | None = None,
    ) -> BestPaths:
        """Algorithm 4.3 for a batch of neighbour paths (B, L[, D])."""

    def straight(self, position: np.ndarray) -> np.ndarray:
        """Straight flight (u = 0) for L steps from ``position``, shape (L, D)."""

    def roll(self, path: np.ndarray, steps: int) -> np.ndarray:
        """``path`` advanced ``steps`` stages: its rest, then straight flight."""


class LatticeWorld:
    """:class:`AgentWorld` of the lattice (Example 1).

    Parameters
    ----------
    spec : LatticeSpec
        Mission parameters (U, L, A_lo, A_hi).
    sensor : LatticeSensor
        This vehicle's sensor: the only access to returns.
    """

    def __init__(self, spec: LatticeSpec, sensor: LatticeSensor) -> None:
        self.spec = spec
        self.sensor = sensor
        # (what, stage, x) -> candidates or myopic paths: pure functions of the stage and the
        # position (the field is static), computed ahead by prepare(); only the latest
        # stages asked for are kept (see _remember).
        self._memo: dict[tuple[str, int, int], Any] = {}
        self.lookahead = spec.lookahead
        self.path_shape: tuple[int, ...] = (spec.lookahead,)

    def to_paths(self, batch: np.ndarray) -> np.ndarray:
        b = np.asarray(batch, dtype=np.float64)
        return b if b.ndim == 3 else b.reshape(b.shape[0], self.spec.lookahead, 1)

    def pack(self, paths: np.ndarray) -> np.ndarray:
        p = np.asarray(paths, dtype=np.float64)
        return np.rint(p.reshape(p.shape[0], self.spec.lookahead)).astype(np.int64)

    @staticmethod
    def _x(position: np.ndarray) -> int:
        return int(round(float(np.asarray(position).reshape(-1)[0])))

    @staticmethod
    def _lateral(path: np.ndarray) -> np.ndarray:
        """Integer lateral positions: a single path (L, 1) or (L,) or a batch (B, L)."""
        return np.rint(np.asarray(path, dtype=np.float64)).astype(np.int64)

    def _batch(self, paths: np.ndarray) -> np.ndarray:
        """A batch of lattice paths as (B, L) integers (messages carry (B, L))."""
        p = self._lateral(paths)
        if p.ndim == 3:
            p = p[..., 0]
        if p.ndim == 1:
            p = p[None, :]
        if p.ndim != 2 or p.shape[1] != self.spec.lookahead:
            raise ValueError(f"paths of shape {np.shape(paths)} are not lattice paths of length L")
        return p

    def candidates(self, stage: int, position: np.ndarray) -> CandidateSet:
        x = self._x(position)
        return self._remember(("candidates", stage, x),
                              lambda: lattice_candidates(self.spec, self.sensor.window(stage, x), x))

    def _remember(self, key: tuple[str, int, int], compute: Any) -> Any:
        found = self._memo.get(key)
        if found is None:
            # Stages only move forward: what an earlier stage needed is never asked again.
            self._memo = {k: v for k, v in self._memo.items() if k[1] >= key[1]}
            found = self._memo[key] = compute()
        return found

    def prepare(self, stage: int, position: np.ndarray, algorithm: str) -> None:
        """Compute now what a round of ``algorithm`` at ``stage`` from ``position`` starts
        from (optimal: the candidate set; the others: the best myopic paths), so that the
        stage's start does not have to (what earlier stages needed is forgotten)."""
        if algorithm == "optimal":
            self.candidates(stage, position)
        else:
            self.myopic(stage, position)

    def fixed(self, stage: int, position: np.ndarray, path: np.ndarray) -> CandidateSet:
        x = self._x(position)
        p = self._lateral(path).reshape(-1)
        samples = np.concatenate([[x], p])[None, :]
        return CandidateSet(samples, np.array([self.path_value(stage, position, path)]), samples[:, -1].copy())

    def is_full(self, own: CandidateSet) -> bool:
        return own.size == self.spec.n_paths and own.samples.shape[1] == self.spec.lookahead + 1 and own.size > 1

    def describe(self, position: np.ndarray, own: CandidateSet) -> dict[str, Any]:
        origin = np.array([float(self._x(position))])
        if self.is_full(own):
            return {"origin": origin, "samples": None}
        return {"origin": origin, "samples": own.samples[:, 1:].astype(np.int64)}

    def link_from(
        self, origin: np.ndarray, samples: np.ndarray | None, position: np.ndarray, own: CandidateSet
    ) -> PairSet:
        x0 = self._x(origin)
        if samples is None and self.is_full(own):
            return spacing_pairs(self.spec, self._x(position) - x0)
        if samples is None:
            pred = x0 + np.concatenate([np.zeros((self.spec.n_paths, 1), dtype=np.int64), path_offsets(self.spec)], axis=1)
        else:
            p = self._batch(samples)
            pred = np.concatenate([np.full((p.shape[0], 1), x0), p], axis=1)
        pred_set = CandidateSet(pred, np.zeros(pred.shape[0]), pred[:, -1].copy())
        return pairs_from_samples(pred_set, own, self.spec.min_separation, self.spec.max_separation, "lateral")

    def plan_of(self, own: CandidateSet, choice: int) -> np.ndarray:
        return own.samples[int(choice), 1:].astype(np.float64)[:, None]

    def feasible_with(self, own: CandidateSet, path: np.ndarray, side: Side) -> np.ndarray:
        nb = self._lateral(path).reshape(1, -1)
        mine = own.samples[:, 1:]
        if side == "right":
            return separation_ok(mine, nb, self.spec.min_separation, self.spec.max_separation, "lateral")
        return separation_ok(nb, mine, self.spec.min_separation, self.spec.max_separation, "lateral")

    def path_value(self, stage: int, position: np.ndarray, path: np.ndarray) -> float:
        x = self._x(position)
        window = self.sensor.window(stage, x)
        total = 0.0
        for t, xi in enumerate(self._lateral(path).reshape(-1)):
            total = total + float(window.values_at(t + 1, np.array([xi]))[0])
        return total

    def _extra(self, extra: list | None) -> list | None:
        return None if not extra else [(self._lateral(p).reshape(-1), side) for p, side in extra]

    def myopic(self, stage: int, position: np.ndarray, extra: list | None = None) -> BestPaths:
        x = self._x(position)
        if extra:  # constrained by a neighbour's fixed path: not known ahead
            return best_myopic_paths(self.spec, self.sensor.window(stage, x), x, extra=self._extra(extra))
        return self._remember(("myopic", stage, x),
                              lambda: best_myopic_paths(self.spec, self.sensor.window(stage, x), x))

    def constrained(
        self, stage: int, position: np.ndarray, neighbour_start: np.ndarray, neighbour_paths: np.ndarray,
        side: Side, extra: list | None = None,
    ) -> BestPaths:
        x = self._x(position)
        paths = self._batch(neighbour_paths)
        return best_constrained_paths(
            self.spec, self.sensor.window(stage, x), x, self._x(neighbour_start), paths, side,
            extra=self._extra(extra),
        )

    def straight(self, position: np.ndarray) -> np.ndarray:
        return hold(np.array([float(self._x(position))]), self.spec.lookahead)

    def roll(self, path: np.ndarray, steps: int) -> np.ndarray:
        return lattice_roll(path, steps)
