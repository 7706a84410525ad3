"""Recordings of plane runs (Example 2): one decision a UAV, a whole path, at stage 0.

The world goes in once: threats (with their keep-out circles), targets, the Voronoi graph the
paths are built on, the starts. Then each UAV's chosen path — centrally for ``simulate``; for a
mission, the path each agent committed beside the centralised choice over the same candidates.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .layout import CENTRAL, GRAPH, LOG_EVENTS, PLANS, TARGETS, THREATS, UAVS, Timeline, uav_colour

if TYPE_CHECKING:
    import rerun as rr

    from coordinator.central.plane import PlaneResult
    from coordinator.mission.plane_report import PlaneMissionReport
    from planners.plane.candidates import VehicleCandidates
    from planners.plane.world import PlaneWorld

__all__ = ["PlaneRecorder"]


def _circle(centre: np.ndarray, radius: float, points: int = 48) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * np.pi, points)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


class PlaneRecorder:
    """Log one plane run into ``stream``."""

    def __init__(self, stream: rr.RecordingStream, world: PlaneWorld) -> None:
        import rerun as rr

        self._rr = rr
        self.stream = stream
        self.world = world
        self.n = int(world.n_vehicles)
        self._world()

    def _world(self) -> None:
        from planners.plane.voronoi import voronoi_graph

        rr, s, w = self._rr, self.stream, self.world
        s.set_time(Timeline.STAGE.value, sequence=0)
        threats = np.asarray(w.threats, dtype=np.float64).reshape(-1, 2)
        s.log(THREATS, rr.Points2D(threats, radii=0.08, colors=[(200, 40, 40)] * len(threats)), static=True)
        radii = np.asarray(w.threat_radii, dtype=np.float64).reshape(-1)
        circles = [_circle(c, float(r)) for c, r in zip(threats, radii, strict=True) if r > 0]
        if circles:
            s.log(f"{THREATS}/keep_out", rr.LineStrips2D(circles, radii=0.02, colors=[(200, 40, 40)] * len(circles)),
                  static=True)
        targets = np.asarray(w.targets, dtype=np.float64).reshape(-1, 2)
        s.log(TARGETS, rr.Points2D(targets, radii=0.1, colors=[(30, 150, 60)] * len(targets)), static=True)
        graph = voronoi_graph(w)
        edges = [graph.positions[[a, b]] for a, b in np.asarray(graph.edges).reshape(-1, 2)]
        if edges:
            s.log(GRAPH, rr.LineStrips2D(edges, radii=0.01, colors=[(170, 170, 170)] * len(edges)), static=True)
        starts = np.asarray(w.starts, dtype=np.float64).reshape(-1, 2)
        s.log(UAVS, rr.Points2D(starts, radii=0.12, colors=[uav_colour(n) for n in range(self.n)],
                                labels=[f"UAV {n}" for n in range(self.n)]))

    def _paths(self, entity: str, candidates: Sequence[VehicleCandidates], choices: Sequence[int | None],
               radius: float) -> None:
        """The chosen paths, one strip per UAV that has one (``uav`` names whose)."""
        rr = self._rr
        chosen = [(n, c) for n, c in enumerate(choices) if c is not None and c >= 0]
        strips = [np.asarray(candidates[n].samples[c], dtype=np.float64).reshape(-1, 2) for n, c in chosen]
        self.stream.log(entity, rr.LineStrips2D(strips, radii=radius, colors=[uav_colour(n) for n, _ in chosen],
                                                labels=[f"UAV {n}" for n, _ in chosen]),
                        rr.AnyValues(uav=np.array([n for n, _ in chosen], dtype=np.int64)))

    def simulated(self, result: PlaneResult) -> None:
        """The central plan of ``simulate``."""
        self._paths(PLANS, result.candidates, list(result.choices), 0.04)
        if result.plan.fallback is not None:
            self.stream.log(LOG_EVENTS, self._rr.TextLog(f"stage 0: {result.plan.fallback}", level="WARN"))

    def mission_done(self, report: PlaneMissionReport, candidates: Sequence[VehicleCandidates]) -> None:
        """The committed paths of a mission, beside the centralised choice."""
        rr = self._rr
        self._paths(PLANS, candidates, report.choices, 0.04)
        if report.centralised is not None:
            self._paths(CENTRAL, candidates, list(report.centralised.choices), 0.015)
        for n in report.record.missing:
            self.stream.log(LOG_EVENTS, rr.TextLog(f"stage 0: no commit from UAV {n}", level="WARN"))
        self.stream.log(LOG_EVENTS, rr.TextLog("stage 0: the team " + ("matches" if report.matches_centralised
                                                                       else "differs from") + " the centralised plan"))
