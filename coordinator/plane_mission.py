"""The plane world (Example 2) flown decentralised: one process per UAV, one decision each.

Each agent computes its own k best Voronoi paths and what its own sensor would see along
them; the protocol chooses one path per UAV by message passing (candidate geometry
travels as explicit samples). The coordinator compares the choices with the centralised
plan over the same candidate sets (:func:`coordinator.plane_sim.simulate_plane`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners import InfeasibleError

from .errors import CoordinatorError
from .plane_sim import PlaneResult, load_plane_world, simulate_plane
from .scenario import Scenario
from .stage_clock import StageRecord

__all__ = ["PlaneMissionReport", "run_plane_mission", "format_plane_mission"]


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

    @property
    def matches_centralised(self) -> bool:
        ref = None if self.centralised is None else list(self.centralised.choices)
        return ref is not None and self.choices == ref

    def to_json(self) -> dict[str, Any]:
        from .mission import MESSAGE_COUNTERS

        totals = self.netsim.get("totals", {})
        cen = self.centralised
        rec = self.record
        return {
            "world": "plane",
            "algorithm": self.algorithm,
            "choices": self.choices,
            "centralised": None if cen is None else {
                "choices": list(cen.choices), "team_targets": cen.team_targets,
                "total_length_km": cen.total_length_km, "plan_time_s": cen.plan_time_s,
                "fallback": cen.plan.fallback,
            },
            "matches_centralised": self.matches_centralised,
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


def _choice_of(samples: np.ndarray, plan: np.ndarray) -> int | None:
    hits = np.flatnonzero(np.all(np.isclose(samples, np.asarray(plan)[None], atol=1e-9), axis=(1, 2)))
    return int(hits[0]) if hits.size else None


def run_plane_mission(scenario: Scenario, algorithm: str, *, transport: str = "zenoh", **kwargs: Any) -> PlaneMissionReport:
    """Fly a plane scenario decentralised (one stage) and compare with the centralised plan.

    ``kwargs`` are those of :func:`coordinator.mission.run_mission` for the Zenoh transport.
    """
    from agent.plane_world import PlaneWorld
    from planners.plane.candidates import team_candidates

    from .memory_mission import run_memory_team
    from .mission import _run_zenoh

    pw = load_plane_world(scenario)
    cands = team_candidates(pw)
    t0 = time.monotonic()
    if transport == "memory":
        worlds = [PlaneWorld(c, pw.min_separation, pw.max_separation) for c in cands]
        result = run_memory_team(
            worlds=worlds, make_world=lambda i: worlds[i], positions=np.asarray(pw.starts, dtype=np.float64),
            algorithm=algorithm, stages=1, comm_range=pw.max_separation, metric="euclidean",
            lookahead=int(pw.samples), mission=kwargs.get("mission") or "memory",
            budget_s=kwargs.get("budget_s", 5.0),
        )
        records, netsim, processes, startup, name = result.records, result.netsim, {"netsim": None, "agents": []}, 0.0, "memory"
    elif transport == "zenoh":
        run = _run_zenoh(scenario, algorithm, 1, **kwargs)
        records, netsim, processes, startup, name = run.records, run.netsim, run.processes, run.startup_s, run.mission
    else:
        raise CoordinatorError(f"transport: expected 'zenoh' or 'memory', got {transport!r}")
    wall = time.monotonic() - t0
    rec = records[0]
    choices = [None if n in rec.missing else _choice_of(cands[n].samples, rec.plans[n]) for n in range(pw.n_vehicles)]
    try:
        centralised = simulate_plane(pw, algorithm, candidates=cands)
    except InfeasibleError:
        centralised = None
    return PlaneMissionReport(algorithm, transport, name, choices, centralised, rec, netsim, processes, startup, wall)


def format_plane_mission(report: PlaneMissionReport) -> str:
    """A readable summary of a plane mission."""
    j = report.to_json()
    cen = j["centralised"]
    lines = [
        f"plane mission {j['mission']}: {j['algorithm']} over {j['transport']}, {len(j['choices'])} UAVs, one decision each",
        f"decentralised choices: {j['choices']}",
        f"centralised choices:   {cen['choices'] if cen else 'no feasible plan'}",
        "matches centralised: " + ("yes" if j["matches_centralised"] else "NO"),
    ]
    if cen:
        lines.append(f"team targets {cen['team_targets']}, total length {cen['total_length_km']:.2f} km")
    m = j["messages"]["totals"]
    lines.append(f"radio: {m['sent']} sent, {m['delivered']} delivered, {m['bytes']} bytes")
    if j["stage_latency_s"] is not None:
        lines.append(f"latency {1e3 * j['stage_latency_s']:.1f} ms; startup {j['startup_s']:.2f} s")
    return "\n".join(lines)
