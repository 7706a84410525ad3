"""Recordings of lattice runs (Example 1): the central ``simulate`` and the decentralised mission.

A mission is recorded in two passes over one stream. While it flies, each finished stage adds
what the coordinator learnt (where the UAVs went, what they committed, the links as the agents
judged them, contingencies, its events, the return, the stage's latency), so a live viewer
follows the mission. When the report is made, the rest goes in at the stages it belongs to: the
centralised plan from the team's own state at each stage (beside the committed one, so a
divergence shows), the centralised reference run, each link's state and messages as the netsim
counted them, the faults applied, the violations and the centralised plots. Nothing is computed
on the mission's critical path but the live part's few log calls.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from coordinator.central.lattice import PlannedStage, SimulationResult
from coordinator.mission.analysis import link_states
from planners import InfeasibleError, LatticeSpec, PlannerError, plan_lattice_with_fallback
from scenario import LatticeField

from .layout import (
    CENTRAL,
    CONTINGENCY,
    FIELD,
    LINK_COLOURS,
    LINKS_MAP,
    LOG_EVENTS,
    LOG_FAULTS,
    PLANS,
    PLOTS,
    REFERENCE,
    TRAILS,
    UAVS,
    VIOLATIONS,
    Timeline,
    field_image,
    lattice_points,
    link_entity,
    uav_colour,
)

if TYPE_CHECKING:
    import rerun as rr

    from coordinator.mission.report import MissionReport
    from coordinator.mission.stage_clock import StageRecord

__all__ = ["LatticeRecorder", "fault_log_line"]


def fault_log_line(entry: dict[str, Any]) -> str:
    """The log line of one applied fault (an entry of the report's ``faults.applied``)."""
    spec = {k: v for k, v in entry.get("spec", {}).items() if k not in ("kind",)}
    detail = ", ".join(f"{k} = {v}" for k, v in spec.items())
    name = f" {entry['name']!r}" if entry.get("name") else ""
    return f"fault {entry.get('fault')} ({entry.get('kind')}{name}) {entry.get('event')}s: {detail}"


class LatticeRecorder:
    """Log one lattice run into ``stream``.

    Parameters
    ----------
    stream : rerun.RecordingStream
    spec : LatticeSpec
    lattice_field : LatticeField
    starts : array_like of int, shape (N,)
    algorithm : str
    """

    def __init__(self, stream: rr.RecordingStream, spec: LatticeSpec, lattice_field: LatticeField,
                 starts: Sequence[int] | np.ndarray, algorithm: str) -> None:
        import rerun as rr

        self._rr = rr
        self.stream = stream
        self.spec = spec
        self.field = lattice_field
        self.algorithm = algorithm
        self.trajectory: list[np.ndarray] = [np.asarray(starts, dtype=np.int64).reshape(-1)]
        self.n = int(self.trajectory[0].shape[0])
        self._t0: float | None = None
        self._times: dict[int, float] = {}
        self._cumulative = 0.0
        self._world()
        self._at(0)
        self._positions(0)

    # -- live ---------------------------------------------------------------------------

    def simulated(self, stage: PlannedStage) -> None:
        """One stage of ``simulate`` (its progress callback)."""
        assert stage.plan.paths is not None
        self._at(stage.stage)
        self._plans(PLANS, stage.stage, np.asarray(stage.plan.paths, dtype=np.int64))
        self._returns("centralised", stage.stage, stage.stage_return)
        if stage.plan.fallback is not None:
            self.stream.log(LOG_EVENTS, self._rr.TextLog(f"stage {stage.stage}: {stage.plan.fallback}", level="WARN"))
        self.trajectory.append(np.asarray(stage.next_positions, dtype=np.int64))
        self._at(stage.stage + 1)
        self._positions(stage.stage + 1)

    def flown(self, rec: StageRecord) -> None:
        """One finished stage of a mission (the stage clock's ``on_stage``)."""
        rr, s, k = self._rr, self.stream, rec.stage
        if self._t0 is None:
            self._t0 = rec.started_at
        self._at(k, rec.started_at)
        paths = np.array([np.rint(np.asarray(rec.plans[n], dtype=np.float64).reshape(-1)) for n in range(self.n)],
                         dtype=np.int64)
        self._plans(PLANS, k, paths)
        here = self.trajectory[k]
        flew = [n for n in range(self.n) if rec.contingency.get(n)]
        if flew:
            s.log(CONTINGENCY, rr.Points2D(lattice_points(here[flew], k, self.field.x_min), radii=0.6,
                                           colors=[(250, 200, 0)] * len(flew),
                                           labels=[f"UAV {n}: contingency" for n in flew]))
        else:
            s.log(CONTINGENCY, rr.Clear(recursive=False))
        for event in rec.events:
            s.log(LOG_EVENTS, rr.TextLog(f"stage {k}: {event}", level="WARN"))
        if rec.missing:
            s.log(LOG_EVENTS, rr.TextLog(f"stage {k}: no commit from UAV {', '.join(map(str, rec.missing))}",
                                         level="WARN"))
        if rec.last_commit_at is not None:
            s.log(f"{PLOTS}/latency", rr.Scalars(rec.last_commit_at - rec.started_at))
        nxt = paths[:, 0]
        self._returns("decentralised", k, self._collected(k + 1, nxt))
        self.trajectory.append(nxt)
        self._at(k + 1, rec.finished_at)
        self._positions(k + 1)

    # -- after the run ------------------------------------------------------------------

    def simulation_done(self, result: SimulationResult) -> None:
        """Nothing more to add for ``simulate``; kept for symmetry with :meth:`mission_done`."""
        del result

    def mission_done(self, report: MissionReport) -> None:
        """What the report adds: centralised plans and run, links, faults, violations, plots."""
        rr, s = self._rr, self.stream
        traj = np.asarray(report.trajectory, dtype=np.int64)
        ref = np.asarray(report.centralised.trajectory, dtype=np.int64)
        states = link_states(report.records, self.n, report.netsim)
        per_stage_link = report.netsim.get("per_stage_link", {})
        per_stage = report.netsim.get("per_stage", {})
        cumulative = 0.0
        for k, rec in enumerate(report.records):
            self._at(k, rec.started_at)
            central = self._central_plan(k, traj[k])
            if central is not None:
                self._plans(CENTRAL, k, central, radius=0.05)
            s.log(REFERENCE, rr.Points2D(lattice_points(ref[k], k, self.field.x_min), radii=0.25,
                                         colors=[(40, 40, 40)] * self.n,
                                         labels=[f"UAV {n} (centralised run)" for n in range(self.n)]))
            stage_states = states[k] if k < len(states) else []
            strips = [lattice_points(traj[k][a:a + 2], k, self.field.x_min) for a in range(len(stage_states))]
            s.log(LINKS_MAP, rr.LineStrips2D(strips, radii=0.1, colors=[LINK_COLOURS[st] for st in stage_states]),
                  rr.AnyValues(link=[f"{a}-{a + 1}" for a in range(len(stage_states))],
                               state=[str(st) for st in stage_states]))
            counts = per_stage_link.get(str(k), {})
            for a in range(self.n - 1):
                both = [counts.get(f"{a}->{a + 1}", {}), counts.get(f"{a + 1}->{a}", {})]
                s.log(f"{link_entity(a)}/messages", rr.Scalars(float(sum(c.get("sent", 0) for c in both))))
                dropped = sum(c.get("dropped_range", 0) + c.get("dropped_fault", 0) for c in both)
                s.log(f"{link_entity(a)}/dropped", rr.Scalars(float(dropped)))
            s.log(f"{PLOTS}/messages", rr.Scalars(float(per_stage.get(str(k), {}).get("sent", 0))))
            value = float(report.centralised.stage_returns[k])
            cumulative += value
            s.log(f"{PLOTS}/return/centralised", rr.Scalars(value))
            s.log(f"{PLOTS}/cumulative/centralised", rr.Scalars(cumulative))
        self._at(len(report.records), None)
        s.log(REFERENCE, rr.Points2D(lattice_points(ref[-1], len(ref) - 1, self.field.x_min), radii=0.25,
                                     colors=[(40, 40, 40)] * self.n))
        for entry in report.faults()["applied"]:
            self._at(int(entry.get("stage", 0)), None)
            s.log(LOG_FAULTS, rr.TextLog(fault_log_line(entry), level="WARN"))
        for v in report.violations():
            k = int(v["stage"])
            self._at(k + 1, None)
            a, b = v["pair"]
            mid = lattice_points(np.array([(traj[k + 1][a] + traj[k + 1][b]) / 2.0]), k + 1, self.field.x_min)
            s.log(VIOLATIONS, rr.Points2D(mid, radii=0.8, colors=[(200, 0, 200)], labels=["violation"]))
            s.log(LOG_EVENTS, rr.TextLog(f"stage {k}: UAVs {a} and {b} {v['spacing']:g} apart: {v['cause']}",
                                         level="ERROR"))

    # -- pieces -------------------------------------------------------------------------

    def _at(self, k: int, t: float | None = None) -> None:
        """Log at stage ``k`` (and team-clock time ``t``, or the time stage ``k`` started)."""
        self.stream.reset_time()  # rerun's time context is per thread, shared by every stream
        self.stream.set_time(Timeline.STAGE.value, sequence=k)
        if t is not None:
            self._times.setdefault(k, t)
        else:
            t = self._times.get(k)
        if t is not None and self._t0 is not None:
            self.stream.set_time(Timeline.TIME.value, duration=max(0.0, t - self._t0))

    def _world(self) -> None:
        rr = self._rr
        self.stream.log(FIELD, rr.Image(field_image(self.field.rows)), static=True)
        self.stream.log(f"{PLOTS}/return/decentralised", rr.SeriesLines(colors=[(31, 119, 180)], names=["decentralised"]),
                        static=True)
        self.stream.log(f"{PLOTS}/return/centralised", rr.SeriesLines(colors=[(60, 60, 60)], names=["centralised"]),
                        static=True)
        self.stream.log(f"{PLOTS}/cumulative/decentralised",
                        rr.SeriesLines(colors=[(31, 119, 180)], names=["decentralised"]), static=True)
        self.stream.log(f"{PLOTS}/cumulative/centralised",
                        rr.SeriesLines(colors=[(60, 60, 60)], names=["centralised"]), static=True)

    def _positions(self, k: int) -> None:
        rr, s = self._rr, self.stream
        xs = self.trajectory[k]
        s.log(UAVS, rr.Points2D(lattice_points(xs, k, self.field.x_min), radii=0.45,
                                colors=[uav_colour(n) for n in range(self.n)],
                                labels=[f"UAV {n}" for n in range(self.n)]),
              rr.AnyValues(lateral=xs.astype(np.int64), row=np.full(self.n, k, dtype=np.int64)))
        past = np.stack(self.trajectory[: k + 1])
        for n in range(self.n):
            s.log(f"{TRAILS}/{n}", rr.LineStrips2D([lattice_points(past[:, n], np.arange(k + 1), self.field.x_min)],
                                                   radii=0.12, colors=[uav_colour(n)]))

    def _plans(self, entity: str, k: int, paths: np.ndarray, *, radius: float = 0.08) -> None:
        """Each UAV's plan over rows ``k+1 .. k+L``, from its position on row ``k``."""
        rr = self._rr
        here = self.trajectory[k]
        rows = np.arange(k, k + paths.shape[1] + 1)
        for n in range(self.n):
            xs = np.concatenate([[here[n]], paths[n]])
            self.stream.log(f"{entity}/{n}", rr.LineStrips2D([lattice_points(xs, rows, self.field.x_min)], radii=radius,
                                                             colors=[uav_colour(n)]))

    def _central_plan(self, k: int, positions: np.ndarray) -> np.ndarray | None:
        """The centralised planner's paths from the team's own positions at stage ``k``."""
        try:
            plan = plan_lattice_with_fallback(self.spec, self.field.window(k, self.spec.lookahead), positions,
                                              self.algorithm)
        except (InfeasibleError, PlannerError):
            return None
        return None if plan.paths is None else np.asarray(plan.paths, dtype=np.int64)

    def _collected(self, row: int, xs: np.ndarray) -> float:
        total = 0.0
        for x in xs:
            col = int(x) - self.field.x_min
            if 0 <= col < self.field.width:
                total += float(self.field.rows[row, col])
        return total

    def _returns(self, series: str, k: int, value: float) -> None:
        rr = self._rr
        self._cumulative += value
        self.stream.log(f"{PLOTS}/return/{series}", rr.Scalars(value))
        self.stream.log(f"{PLOTS}/cumulative/{series}", rr.Scalars(self._cumulative))
