"""The plane mission's report (Example 2): one decision a UAV, against the centralised plan.

Each agent computes its own k best Voronoi paths and what its own sensor would see along
them; the protocol chooses one path per UAV by message passing (candidate geometry
travels as explicit samples). :class:`PlaneMissionReport` compares the choices with the
centralised plan over the same candidate sets (:func:`coordinator.central.plane.simulate_plane`).

Radio faults (a schedule, or ``coopsearch fault``) apply as on the lattice, and the report lists
them as the lattice's does; but the no-violation argument of ``docs/faults.md`` is the
lattice's alone (a plane UAV has no contingency that keeps its spacings), so the report says
so (:data:`FAULTS_NOTE`) instead of claiming any safety under them.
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

__all__ = ["FAULTS_NOTE", "PlaneMissionReport", "choice_of"]

#: What the report's ``faults`` says of the faults' consequences.
FAULTS_NOTE = ("the no-violation argument of docs/faults.md covers lattice missions only: "
               "under faults, a plane mission is measured, not guaranteed safe")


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
    faults_file: str | None = None
    interrupted: bool = False

    @property
    def matches_centralised(self) -> bool:
        ref = None if self.centralised is None else list(self.centralised.choices)
        return ref is not None and self.choices == ref

    def faults(self) -> dict[str, Any]:
        """The faults as the lattice report has them (netsim log, effects, live commands, the
        coordinator's crash events), and that the safety argument does not cover them."""
        return {
            "schedule": self.faults_file,
            "applied": self.netsim.get("applied", []),
            "effects": self.netsim.get("faults", []),
            "commands": self.netsim.get("commands", []),
            "coordinator": [{"stage": self.record.stage, "event": e} for e in self.record.events],
            "covered_by_safety_argument": False,
            "note": FAULTS_NOTE,
        }

    @property
    def faulty(self) -> bool:
        """Whether any fault was scheduled, applied or commanded."""
        f = self.faults()
        return bool(f["schedule"] or f["applied"] or f["commands"] or f["coordinator"])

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
            "faults": self.faults(),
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
