"""The plane mission's report (Example 2): one decision a UAV, against the centralised plan.

Each agent computes its own k best Voronoi paths and what its own sensor would see along
them; the protocol chooses one path per UAV by message passing (candidate geometry
travels as explicit samples). :class:`PlaneMissionReport` compares the choices with the
centralised plan over the same candidate sets (:func:`coordinator.central.plane.simulate_plane`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .report import MESSAGE_COUNTERS
from .stage_clock import StageRecord

if TYPE_CHECKING:
    from coordinator.central.plane import PlaneResult
    from planners.plane.candidates import VehicleCandidates
    from planners.plane.world import PlaneWorld

__all__ = ["PlaneMissionReport", "choice_of"]


@dataclass
class PlaneMissionReport:
    """A decentralised plane mission and its centralised reference."""

    algorithm: str
    transport: str
    mission: str
    choices: list[int | None]
    centralised: PlaneResult | None
    record: StageRecord
    netsim: dict[str, Any]
    processes: dict[str, Any]
    startup_s: float
    wall_s: float
    plane: PlaneWorld | None = None
    candidates: Sequence[VehicleCandidates] = ()
    interrupted: bool = False

    @property
    def matches_centralised(self) -> bool:
        ref = None if self.centralised is None else list(self.centralised.choices)
        return ref is not None and self.choices == ref

    def to_json(self) -> dict[str, Any]:
        totals = self.netsim.get("totals", {})
        cen = self.centralised
        rec = self.record
        return {
            "world": self._world(),
            "algorithm": self.algorithm,
            "choices": self.choices,
            "centralised": None if cen is None else {
                "choices": list(cen.choices), "team_targets": cen.team_targets,
                "total_length_km": cen.total_length_km, "plan_time_s": cen.plan_time_s,
                "fallback": cen.plan.fallback,
            },
            "matches_centralised": self.matches_centralised,
            "interrupted": self.interrupted,
            "messages": {"totals": {c: int(totals.get(c, 0)) for c in MESSAGE_COUNTERS}},
            "messages_by_kind": self.netsim.get("kinds", {}),
            "stage_latency_s": None if rec.last_commit_at is None else rec.last_commit_at - rec.started_at,
            "contingency": sorted(n for n, f in rec.contingency.items() if f),
            "rejected": self.netsim.get("rejected", {}),
            "processes": self.processes,
            "transport": self.transport,
            "mission": self.mission,
            "startup_s": self.startup_s,
            "wall_s": self.wall_s,
        }


    def _world(self) -> dict[str, Any]:
        """The ``"world"`` object (:func:`coordinator.central.plane.plane_world_json`); just its kind
        when the world is not known."""
        if self.plane is None:
            return {"kind": "plane"}
        from coordinator.central.plane import plane_world_json

        return plane_world_json(self.plane, self.candidates)


def choice_of(samples: np.ndarray, plan: np.ndarray) -> int | None:
    """Which of a UAV's candidate paths ``(K, S, 2)`` a committed plan is (``None``: none)."""
    hits = np.flatnonzero(np.all(np.isclose(samples, np.asarray(plan)[None], atol=1e-9), axis=(1, 2)))
    return int(hits[0]) if hits.size else None
