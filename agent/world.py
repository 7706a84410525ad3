"""What a protocol round needs from the world a UAV flies in.

The rounds of :mod:`agent.rounds` are written against :class:`AgentWorld`; the lattice
world (Example 1) implements it here. Candidate geometry travels in messages — for the
lattice as the sender's origin over the enumeration every vehicle shares (``U`` and
``L`` are mission parameters), for explicit sets as samples — so no agent needs another
vehicle's dynamics or returns.
"""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np

from planners import CandidateSet, LatticeSpec, PairSet
from planners.lattice import lattice_candidates, path_offsets, spacing_pairs
from planners.myopic import BestPaths, best_constrained_paths, best_myopic_paths

from .sensor import LatticeSensor

__all__ = ["AgentWorld", "LatticeWorld"]


class AgentWorld(Protocol):
    """The world interface of one agent (its own sensing and dynamics only)."""

    lookahead: int

    def candidates(self, stage: int, position: np.ndarray) -> CandidateSet:
        """This vehicle's full candidate set for ``stage`` from ``position``."""

    def describe(self, position: np.ndarray, own: CandidateSet) -> dict[str, np.ndarray | None]:
        """Message fields (``origin``, ``samples``) that let the successor rebuild ``own``'s geometry."""

    def link_from(
        self, origin: np.ndarray | None, samples: np.ndarray | None, position: np.ndarray, own: CandidateSet
    ) -> PairSet:
        """Feasible pairs between the predecessor's described set and ``own``."""

    def plan_of(self, position: np.ndarray, own: CandidateSet, choice: int) -> np.ndarray:
        """Positions at steps 1..L of candidate ``choice``, shape (L, D)."""

    def myopic(self, stage: int, position: np.ndarray) -> BestPaths:
        """Algorithm 4.1."""

    def constrained(
        self,
        stage: int,
        position: np.ndarray,
        neighbour_start: np.ndarray,
        neighbour_paths: np.ndarray,
        side: Literal["left", "right"],
    ) -> BestPaths:
        """Algorithm 4.3 for a batch of neighbour paths (B, L)."""

    def straight(self, position: np.ndarray) -> np.ndarray:
        """Straight flight (u = 0) for L steps from ``position``, shape (L, D)."""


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
        self.lookahead = spec.lookahead

    @staticmethod
    def _x(position: np.ndarray) -> int:
        return int(round(float(np.asarray(position).reshape(-1)[0])))

    def candidates(self, stage: int, position: np.ndarray) -> CandidateSet:
        x = self._x(position)
        return lattice_candidates(self.spec, self.sensor.window(stage, x), x)

    def describe(self, position: np.ndarray, own: CandidateSet) -> dict[str, np.ndarray | None]:
        return {"origin": np.array([float(self._x(position))]), "samples": None}

    def link_from(
        self, origin: np.ndarray | None, samples: np.ndarray | None, position: np.ndarray, own: CandidateSet
    ) -> PairSet:
        if origin is None:
            raise ValueError("lattice forward message without origin")
        return spacing_pairs(self.spec, self._x(position) - self._x(origin))

    def plan_of(self, position: np.ndarray, own: CandidateSet, choice: int) -> np.ndarray:
        x = self._x(position)
        return (x + path_offsets(self.spec)[int(choice)]).astype(np.float64)[:, None]

    def myopic(self, stage: int, position: np.ndarray) -> BestPaths:
        x = self._x(position)
        return best_myopic_paths(self.spec, self.sensor.window(stage, x), x)

    def constrained(
        self,
        stage: int,
        position: np.ndarray,
        neighbour_start: np.ndarray,
        neighbour_paths: np.ndarray,
        side: Literal["left", "right"],
    ) -> BestPaths:
        x = self._x(position)
        paths = np.rint(np.asarray(neighbour_paths, dtype=np.float64)).astype(np.int64)
        if paths.ndim == 3:
            paths = paths[..., 0]
        return best_constrained_paths(
            self.spec, self.sensor.window(stage, x), x, self._x(neighbour_start), paths, side
        )

    def straight(self, position: np.ndarray) -> np.ndarray:
        return np.full((self.spec.lookahead, 1), float(self._x(position)))
