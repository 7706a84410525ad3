"""Recordings of lattice runs (Example 1): the central ``simulate`` and the decentralised mission.

A mission is recorded in two passes over one stream. While it flies, each finished stage adds
what the coordinator learnt (where the UAVs went, what they committed, the links as the agents
judged them, contingencies, its events, the return, the stage's latency), so a live viewer
follows the mission. When the report is made, the rest goes in at the stages it belongs to: the
centralised plan from the team's own state at each stage (beside the committed one, so a
divergence shows), the centralised reference run, each link's state and messages as the netsim
counted them, the faults applied, the violations and the centralised plots, each series in one
columnar call. Styling (colours, sizes, labels) is logged once, statically, so a stage costs only
its data: a handful of log calls.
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
        self._returns: list[float] = []
        self._total = 0.0
        self._flew_before = False  # whether the last stage drew contingency markers
        self._world()
        self._at(0)
        self._positions(0)

    # -- live ---------------------------------------------------------------------------

    def simulated(self, stage: PlannedStage) -> None:
        """One stage of ``simulate`` (its progress callback)."""
        assert stage.plan.paths is not None
        k = stage.stage
        self._at(k)
        self._plans(PLANS, k, np.asarray(stage.plan.paths, dtype=np.int64))
        if stage.plan.fallback is not None:
            self.stream.log(LOG_EVENTS, self._rr.TextLog(f"stage {k}: {stage.plan.fallback}", level="WARN"))
        self._returns.append(float(stage.stage_return))
        self.trajectory.append(np.asarray(stage.next_positions, dtype=np.int64))
        self._at(k + 1)
        self._positions(k + 1)

    def flown(self, rec: StageRecord) -> None:
        """One finished stage of a mission (the stage clock's ``on_stage``)."""
        rr, s, k = self._rr, self.stream, rec.stage
        if self._t0 is None:
            self._t0 = rec.started_at
        self._at(k, rec.started_at)
        paths = np.array([np.rint(np.asarray(rec.plans[n], dtype=np.float64).reshape(-1)) for n in range(self.n)],
                         dtype=np.int64)
        self._plans(PLANS, k, paths)
        flew = [n for n in range(self.n) if rec.contingency.get(n)]
        if flew:
            s.log(CONTINGENCY, rr.Points2D(lattice_points(self.trajectory[k][flew], k, self.field.x_min),
                                           labels=[f"UAV {n}: contingency" for n in flew]))
        elif k and self._flew_before:
            s.log(CONTINGENCY, rr.Clear(recursive=False))
        self._flew_before = bool(flew)
        for event in rec.events:
            s.log(LOG_EVENTS, rr.TextLog(f"stage {k}: {event}", level="WARN"))
        if rec.missing:
            s.log(LOG_EVENTS, rr.TextLog(f"stage {k}: no commit from UAV {', '.join(map(str, rec.missing))}",
                                         level="WARN"))
        if rec.last_commit_at is not None:
            s.log(f"{PLOTS}/latency", rr.Scalars(rec.last_commit_at - rec.started_at))
        nxt = paths[:, 0]
        value = self._collected(k + 1, nxt)
        self._returns.append(value)
        self._total = self._total + value
        s.log(f"{PLOTS}/return/decentralised", rr.Scalars(value))
        s.log(f"{PLOTS}/cumulative/decentralised", rr.Scalars(self._total))
        self.trajectory.append(nxt)
        self._at(k + 1, rec.finished_at)
        self._positions(k + 1)

    # -- after the run ------------------------------------------------------------------

    def simulation_done(self, result: SimulationResult) -> None:
        """The returns of ``simulate``, as one series each."""
        self._series("centralised", list(result.stage_returns))

    def mission_done(self, report: MissionReport) -> None:
        """What the report adds: centralised plans and run, links, faults, violations, plots."""
        rr, s = self._rr, self.stream
        traj = np.asarray(report.trajectory, dtype=np.int64)
        ref = np.asarray(report.centralised.trajectory, dtype=np.int64)
        states = link_states(report.records, self.n, report.netsim)
        for k in range(len(report.records)):
            self._at(k)
            if k < len(report.centralised.plans) and np.array_equal(traj[k], ref[k]):
                central: np.ndarray | None = report.centralised.plans[k]  # the same state: the same plan
            else:
                central = self._central_plan(k, traj[k])
            if central is not None:
                self._plans(CENTRAL, k, central)
            s.log(REFERENCE, rr.Points2D.from_fields(positions=lattice_points(ref[k], k, self.field.x_min)))
            row = states[k] if k < len(states) else []
            strips = [lattice_points(traj[k][a:a + 2], k, self.field.x_min) for a in range(len(row))]
            s.log(LINKS_MAP, rr.LineStrips2D(strips, colors=[LINK_COLOURS[st] for st in row]),
                  rr.AnyValues(link=[f"{a}-{a + 1}" for a in range(len(row))], state=[str(st) for st in row]))
        self._at(len(report.records))
        s.log(REFERENCE, rr.Points2D.from_fields(positions=lattice_points(ref[-1], len(ref) - 1, self.field.x_min)))
        self._mission_series(report)
        for entry in report.faults()["applied"]:
            self._at(int(entry.get("stage", 0)))
            s.log(LOG_FAULTS, rr.TextLog(fault_log_line(entry), level="WARN"))
        for v in report.violations():
            k = int(v["stage"])
            self._at(k + 1)
            a, b = v["pair"]
            mid = lattice_points(np.array([(traj[k + 1][a] + traj[k + 1][b]) / 2.0]), k + 1, self.field.x_min)
            s.log(VIOLATIONS, rr.Points2D(mid, labels=["violation"]))
            s.log(LOG_EVENTS, rr.TextLog(f"stage {k}: UAVs {a} and {b} {v['spacing']:g} apart: {v['cause']}",
                                         level="ERROR"))

    def _mission_series(self, report: MissionReport) -> None:
        """Per-stage series only the netsim and the centralised run know, one call each."""
        stages = len(report.records)
        per_stage_link = report.netsim.get("per_stage_link", {})
        per_stage = report.netsim.get("per_stage", {})
        for a in range(self.n - 1):
            sent, dropped = [], []
            for k in range(stages):
                counts = per_stage_link.get(str(k), {})
                both = [counts.get(f"{a}->{a + 1}", {}), counts.get(f"{a + 1}->{a}", {})]
                sent.append(float(sum(c.get("sent", 0) for c in both)))
                dropped.append(float(sum(c.get("dropped_range", 0) + c.get("dropped_fault", 0) for c in both)))
            self._column(f"{link_entity(a)}/messages", sent)
            self._column(f"{link_entity(a)}/dropped", dropped)
        self._column(f"{PLOTS}/messages", [float(per_stage.get(str(k), {}).get("sent", 0)) for k in range(stages)])
        self._series("centralised", list(report.centralised.stage_returns))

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
        """What never changes: the field, and how every entity is drawn."""
        rr, s = self._rr, self.stream
        colours = [uav_colour(n) for n in range(self.n)]
        labels = [f"UAV {n}" for n in range(self.n)]
        s.log(FIELD, rr.Image(field_image(self.field.rows)), static=True)
        s.log(UAVS, rr.Points2D.from_fields(colors=colours, labels=labels, radii=0.45), static=True)
        s.log(TRAILS, rr.LineStrips2D.from_fields(colors=colours, radii=0.12), static=True)
        s.log(PLANS, rr.LineStrips2D.from_fields(colors=colours, radii=0.08), static=True)
        s.log(CENTRAL, rr.LineStrips2D.from_fields(colors=colours, radii=0.04), static=True)
        s.log(REFERENCE, rr.Points2D.from_fields(colors=[(40, 40, 40)], radii=0.25,
                                                 labels=[f"UAV {n} (centralised run)" for n in range(self.n)]),
              static=True)
        s.log(LINKS_MAP, rr.LineStrips2D.from_fields(radii=0.1), static=True)
        s.log(CONTINGENCY, rr.Points2D.from_fields(colors=[(250, 200, 0)], radii=0.6), static=True)
        s.log(VIOLATIONS, rr.Points2D.from_fields(colors=[(200, 0, 200)], radii=0.8), static=True)
        for which, colour in (("decentralised", (31, 119, 180)), ("centralised", (60, 60, 60))):
            for plot in ("return", "cumulative"):
                s.log(f"{PLOTS}/{plot}/{which}", rr.SeriesLines(colors=[colour], names=[which]), static=True)

    def _positions(self, k: int) -> None:
        rr, s = self._rr, self.stream
        xs = self.trajectory[k]
        s.log(UAVS, rr.Points2D.from_fields(positions=lattice_points(xs, k, self.field.x_min)),
              rr.AnyValues(lateral=xs.astype(np.int64), row=np.full(self.n, k, dtype=np.int64)))
        s.log(TRAILS, rr.LineStrips2D.from_fields(strips=self._strips(np.stack(self.trajectory[: k + 1], axis=1), 0)))

    def _plans(self, entity: str, k: int, paths: np.ndarray) -> None:
        """Every UAV's plan over rows ``k+1 .. k+L`` from its position on row ``k``: strip ``n`` is UAV ``n``'s."""
        xs = np.concatenate([self.trajectory[k][:, None], paths], axis=1)
        self.stream.log(entity, self._rr.LineStrips2D.from_fields(strips=self._strips(xs, k)))

    def _strips(self, xs: np.ndarray, first_row: int) -> np.ndarray:
        """``(N, R)`` lateral positions on rows ``first_row …`` as ``(N, R, 2)`` points, one strip a UAV."""
        x = np.asarray(xs, dtype=np.float64) - self.field.x_min + 0.5
        rows = np.broadcast_to(first_row + 0.5 + np.arange(x.shape[1], dtype=np.float64), x.shape)
        return np.stack([x, rows], axis=-1)

    def _column(self, entity: str, values: list[float]) -> None:
        """A whole per-stage series in one call (stages ``0 .. len(values) - 1``)."""
        rr = self._rr
        stages = np.arange(len(values))
        indexes = [rr.TimeColumn(Timeline.STAGE.value, sequence=stages)]
        if self._t0 is not None and all(k in self._times for k in range(len(values))):
            indexes.append(rr.TimeColumn(Timeline.TIME.value,
                                         duration=[max(0.0, self._times[k] - self._t0) for k in range(len(values))]))
        self.stream.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=np.asarray(values)))

    def _series(self, which: str, returns: list[float]) -> None:
        """Return per stage and cumulative, of one run."""
        cumulative, total = [], 0.0
        for v in returns:
            total = total + float(v)
            cumulative.append(total)
        self._column(f"{PLOTS}/return/{which}", [float(v) for v in returns])
        self._column(f"{PLOTS}/cumulative/{which}", cumulative)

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
                total = total + float(self.field.rows[row, col])
        return total
