"""The lattice mission's report: the decentralised flight against the centralised run.

:class:`MissionReport` carries every figure the ``mission --json`` output promises for a lattice
scenario (the plane world's is :class:`~coordinator.mission.plane_report.PlaneMissionReport`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coordinator.central.lattice import SimulationResult, lattice_world_json, sum_in_order
from planners import LatticeSpec

from .analysis import link_states, plan_differences, segments, violations
from .stage_clock import StageRecord

__all__ = ["MESSAGE_COUNTERS", "MissionReport"]

MESSAGE_COUNTERS = ("sent", "delivered", "dropped_range", "dropped_fault", "bytes")


@dataclass
class MissionReport:
    """Everything a mission reports (``to_json`` gives the ``mission --json`` object)."""

    algorithm: str
    transport: str
    mission: str
    trajectory: np.ndarray
    stage_returns: tuple[float, ...]
    centralised: SimulationResult
    records: list[StageRecord]
    netsim: dict[str, Any]
    processes: dict[str, Any]
    startup_s: float
    wall_s: float
    agents: list[dict] = field(default_factory=list)
    spec: LatticeSpec | None = None
    lattice_field: Any = None
    faults_file: str | None = None
    coordinator_rejected: dict[str, int] = field(default_factory=dict)
    interrupted: bool = False

    @property
    def stages(self) -> int:
        return len(self.stage_returns)

    @property
    def team_return(self) -> float:
        return sum_in_order(self.stage_returns)

    @property
    def first_divergence(self) -> int | None:
        """First stage ``k`` whose committed step differs from the centralised run's."""
        ref = self.centralised.trajectory
        for k in range(1, self.trajectory.shape[0]):
            if not np.array_equal(self.trajectory[k], ref[k]):
                return k - 1
        return None

    @property
    def matches_centralised(self) -> bool:
        return self.first_divergence is None

    @property
    def stage_latency_s(self) -> list[float | None]:
        """Per stage: from its start to the last agent's commit."""
        return [None if r.last_commit_at is None else r.last_commit_at - r.started_at for r in self.records]

    def messages(self) -> dict[str, Any]:
        totals = self.netsim.get("totals", {})
        per_stage = self.netsim.get("per_stage", {})
        per_stage_link = self.netsim.get("per_stage_link", {})
        return {
            "totals": {c: int(totals.get(c, 0)) for c in MESSAGE_COUNTERS},
            "per_stage": [
                {c: int(per_stage.get(str(k), {}).get(c, 0)) for c in MESSAGE_COUNTERS} for k in range(self.stages)
            ],
            # Per stage, per directed link that carried messages: its nonzero counters (as the netsim's).
            "per_stage_link": [
                {link: {c: int(n) for c, n in counts.items() if c in MESSAGE_COUNTERS}
                 for link, counts in per_stage_link.get(str(k), {}).items()}
                for k in range(self.stages)
            ],
        }

    def contingency_stages(self) -> dict[str, list[int]]:
        out: dict[str, list[int]] = {}
        for r in self.records:
            for n, flag in sorted(r.contingency.items()):
                if flag:
                    out.setdefault(str(n), []).append(r.stage)
        return out

    def violations(self) -> list[dict[str, Any]]:
        """Every stage and pair where the spacing left the band, with the cause."""
        return [] if self.spec is None else violations(self.trajectory, self.spec, self.records)

    def rejected(self) -> dict[str, Any]:
        """Messages refused by reason: by the netsim, the agents and the coordinator."""
        from agent.runner import HOUSEKEEPING_COUNTERS

        agents: dict[str, int] = {}
        for reason, count in self._agent_counts().items():
            if reason.removeprefix("protocol:") not in HOUSEKEEPING_COUNTERS:
                agents[reason] = count
        return {"netsim": dict(self.netsim.get("rejected", {})), "agents": agents,
                "coordinator": dict(self.coordinator_rejected)}

    def _agent_counts(self) -> dict[str, int]:
        """Every agent's refusal and housekeeping counts, summed over the team."""
        from agent.runner import REPORTED_PROTOCOL_COUNTERS

        out: dict[str, int] = {}
        for a in self.agents:
            for reason, count in a.get("rejected", {}).items():
                out[reason] = out.get(reason, 0) + int(count)
            for reason in REPORTED_PROTOCOL_COUNTERS:
                if a.get("counters", {}).get(reason):
                    out[f"protocol:{reason}"] = out.get(f"protocol:{reason}", 0) + int(a["counters"][reason])
        return dict(sorted(out.items()))

    def housekeeping(self) -> dict[str, int]:
        """Normal protocol bookkeeping over a lossy radio: duplicates, stale copies, retransmissions."""
        from agent.runner import HOUSEKEEPING_COUNTERS

        return {k.removeprefix("protocol:"): v for k, v in self._agent_counts().items()
                if k.removeprefix("protocol:") in HOUSEKEEPING_COUNTERS}

    def faults(self) -> dict[str, Any]:
        """Every fault applied (netsim log), with its effect counts, and the coordinator's crash events."""
        events = [{"stage": r.stage, "event": e} for r in self.records for e in r.events]
        return {
            "schedule": self.faults_file,
            "applied": self.netsim.get("applied", []),
            "effects": self.netsim.get("faults", []),
            "commands": self.netsim.get("commands", []),
            "coordinator": events,
        }

    def comparison(self) -> dict[str, Any]:
        """Against the fault-free centralised run: return ratio and the stages that differed, with why."""
        ref = self.centralised.team_return
        diffs = [] if self.spec is None else plan_differences(
            self.trajectory, self.records, self.spec, self.lattice_field, self.algorithm,
            reference=self.centralised.trajectory)
        return {
            "team_return_ratio": (self.team_return / ref) if ref != 0 else None,
            "plan_differences": diffs,
        }

    def to_json(self) -> dict[str, Any]:
        cen = self.centralised
        return {
            "algorithm": self.algorithm,
            "stages": self.stages,
            "interrupted": self.interrupted,
            "trajectory": self.trajectory.tolist(),
            "team_return": self.team_return,
            "stage_returns": list(self.stage_returns),
            "centralised": {
                "trajectory": cen.trajectory.tolist(),
                "team_return": cen.team_return,
                "stage_returns": list(cen.stage_returns),
                "plan_time_s": list(cen.plan_time_s),
            },
            "matches_centralised": self.matches_centralised,
            "first_divergence": self.first_divergence,
            "messages": self.messages(),
            "stage_latency_s": self.stage_latency_s,
            "contingency_stages": self.contingency_stages(),
            "missing_commits": {str(r.stage): r.missing for r in self.records if r.missing},
            "faults": self.faults(),
            "violations": self.violations(),
            "segments": segments(self.records, self.trajectory.shape[1]),
            "link_states": [[str(s) for s in row] for row in
                            link_states(self.records, self.trajectory.shape[1], self.netsim)],
            "comparison": self.comparison(),
            "messages_by_kind": self.netsim.get("kinds", {}),
            "rejected": self.rejected(),
            "protocol": self.housekeeping(),
            "processes": self.processes,
            "transport": self.transport,
            "mission": self.mission,
            "startup_s": self.startup_s,
            "wall_s": self.wall_s,
            "world": None if self.spec is None or self.lattice_field is None
            else lattice_world_json(self.spec, self.lattice_field),
        }
