"""The distributed mission: decentralised flight, centralised reference, comparison, report.

:func:`run_mission` is one function for both worlds and every runtime: it flies the scenario
decentralised on a :class:`~coordinator.mission.team.Team` (:func:`~coordinator.mission.flight.fly`),
then flies the same scenario centrally and compares the two in the world's report —
:class:`~coordinator.mission.report.MissionReport` on the lattice, one decision a UAV in the
plane (:class:`~coordinator.mission.plane_report.PlaneMissionReport`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

from netsim.errors import FaultError, NetsimError
from netsim.faults import FaultSchedule
from netsim.keys import validate_mission
from netsim.messages import PROTOCOL_ALGORITHMS
from planners import InfeasibleError
from scenario import InputWarning, Scenario, ScenarioError
from scenario.world import LatticeTeam, PlaneTeam, WorldKind, team_world

from .analysis import deadline_warning
from .flight import Flight, FlightInterrupted, fly
from .plane_report import PlaneMissionReport, choice_of
from .process_team import SpawnedTeam
from .report import MissionReport
from .stage_clock import StageRecord
from .team import AgentRecords, Team, TeamSetup

__all__ = ["PROTOCOL_ALGORITHMS", "MissionInterrupted", "MissionRecorder", "run_mission", "mission_setup"]


class MissionInterrupted(KeyboardInterrupt):
    """Ctrl-C (or a SIGTERM the command line turns into one) after at least one stage:
    :attr:`report` compares the stages flown so far, and says it was interrupted."""

    def __init__(self, report: MissionReport | PlaneMissionReport) -> None:
        super().__init__()
        self.report = report


class MissionRecorder(Protocol):
    """Records a mission as it flies (:class:`coordinator.recording.session.MissionRecording`)."""

    def agent_records(self) -> AgentRecords | None:
        """Where the agents record their own views, if they do."""

    def start(self, setup: TeamSetup) -> None:
        """Before the team starts: the world."""

    def stage(self, rec: StageRecord) -> None:
        """Each finished stage, as it finishes."""

    def finish(self, report: Any, setup: TeamSetup) -> None:
        """The report: what only the end of the mission knows; then the recording is complete."""

    def close(self) -> None:
        """Always, last (idempotent)."""


def _check_algorithm(algorithm: str) -> None:
    if algorithm not in PROTOCOL_ALGORITHMS:
        raise ScenarioError(f"a mission runs one of {', '.join(PROTOCOL_ALGORITHMS)}, not {algorithm!r}",
                            source="command line", key="--algorithm")


def mission_setup(scenario: Scenario, *, stages: int | None = None, mission: str | None = None,
                  faults: str | Path | None = None, seed: int = 0) -> TeamSetup:
    """Check a mission's inputs and describe it for a team.

    Raises
    ------
    ScenarioError
        A bad mission name, a field too short for ``stages``, or a bad fault schedule.
    """
    if mission is not None:
        try:
            validate_mission(mission)
        except NetsimError as exc:
            raise ScenarioError(str(exc), source="command line", key="--mission") from exc
    world = team_world(scenario)
    n_stages = world.stages if stages is None else stages
    if isinstance(world, LatticeTeam):
        need = n_stages + world.lookahead
        if n_stages < 1 or world.lattice_field.n_rows < need:
            raise ScenarioError(f"{n_stages} stages need a field of at least {need} rows, it has "
                                f"{world.lattice_field.n_rows}", source=scenario.source, key="mission.stages")
    elif stages not in (None, 1):
        raise ScenarioError("plane scenarios are planned in one stage (L = 1)", source="command line", key="--stages")
    schedule = None
    if faults is not None:
        try:
            schedule = FaultSchedule.from_toml_file(faults, world.n_vehicles)
        except (FaultError, NetsimError) as exc:
            raise ScenarioError(str(exc), source=str(faults)) from exc
        for note in schedule.ineffective():
            warnings.warn(f"{faults}: {note}", InputWarning, stacklevel=2)
    return TeamSetup(world, n_stages, mission=mission, faults=schedule,
                     faults_path=None if faults is None else str(faults), seed=seed,
                     scenario_path=None if scenario.path is None else str(scenario.path))


def run_mission(
    scenario: Scenario,
    algorithm: str,
    *,
    team: Team | None = None,
    stages: int | None = None,
    mission: str | None = None,
    period_s: float | None = None,
    budget_s: float = 5.0,
    on_stage: Callable[[StageRecord], None] | None = None,
    ready_timeout_s: float = 60.0,
    faults: str | Path | None = None,
    seed: int = 0,
    recorder: MissionRecorder | None = None,
) -> MissionReport | PlaneMissionReport:
    """Fly ``scenario`` decentralised on ``team`` and centrally; compare.

    Parameters
    ----------
    scenario : Scenario
        Either world, loaded from a file (agent and netsim processes load the same file).
    algorithm : {"optimal", "best-leader", "best-paths"}
    team : Team, optional
        Who runs the netsim and the agents; default a
        :class:`~coordinator.mission.process_team.SpawnedTeam` (one OS process each).
    stages : int, optional
        Default: the scenario's.
    mission : str, optional
        Mission name (key prefix); default the team's choice (random when spawning).
    period_s : float, optional
        Fixed stage period; default as fast as possible.
    budget_s : float
        Each stage's deadline.
    on_stage : callable, optional
        Progress callback, with each finished stage's record.
    ready_timeout_s : float
        How long the agents may take to come up.
    faults : path, optional
        Fault schedule (TOML, ``docs/faults.md``): the netsim applies the radio faults, the
        coordinator kills and restarts agents for crash faults.
    seed : int
        Seed of the link model's random draws (loss, jitter).
    recorder : MissionRecorder, optional
        Records the mission (``--record``); the agents record their own views too when it
        says where.

    Raises
    ------
    ScenarioError
        Bad arguments (exit status 2).
    CoordinatorError
        A part that fails to start, or a mission that does not finish.
    MissionInterrupted
        Ctrl-C after at least one stage: the report of the stages flown (before that, the
        :class:`KeyboardInterrupt` itself).
    """
    _check_algorithm(algorithm)
    setup = mission_setup(scenario, stages=stages, mission=mission, faults=faults, seed=seed)
    if recorder is None:
        return _fly(scenario, setup, algorithm, team, period_s, budget_s, on_stage, ready_timeout_s)
    try:
        setup = replace(setup, agent_records=recorder.agent_records())
        recorder.start(setup)

        def record(rec: StageRecord) -> None:
            recorder.stage(rec)
            if on_stage is not None:
                on_stage(rec)

        report = _fly(scenario, setup, algorithm, team, period_s, budget_s, record, ready_timeout_s)
        recorder.finish(report, setup)
        return report
    finally:
        recorder.close()


def _fly(scenario: Scenario, setup: TeamSetup, algorithm: str, team: Team | None, period_s: float | None,
         budget_s: float, on_stage: Callable[[StageRecord], None] | None,
         ready_timeout_s: float) -> MissionReport | PlaneMissionReport:
    t0 = time.monotonic()
    try:
        flight = fly(team if team is not None else SpawnedTeam(ready_timeout_s=ready_timeout_s), setup, algorithm,
                     period_s=period_s, budget_s=budget_s, on_stage=on_stage, ready_timeout_s=ready_timeout_s)
    except FlightInterrupted as exc:
        report = _REPORTS[setup.world.kind](scenario, setup, algorithm, exc.flight, time.monotonic() - t0)
        report.interrupted = True
        raise MissionInterrupted(report) from exc
    wall = time.monotonic() - t0
    late = deadline_warning(flight.records, setup.world.n_vehicles, flight.netsim, budget_s)
    if late is not None:
        warnings.warn(late, InputWarning, stacklevel=3)
    return _REPORTS[setup.world.kind](scenario, setup, algorithm, flight, wall)


def _lattice_report(scenario: Scenario, setup: TeamSetup, algorithm: str, flight: Flight,
                    wall_s: float) -> MissionReport:
    from coordinator.central.lattice import collected_returns, simulate

    world = setup.world
    assert isinstance(world, LatticeTeam)
    centralised = simulate(scenario, algorithm, stages=len(flight.records))  # fewer if interrupted
    returns = collected_returns(world.lattice_field, flight.trajectory)
    return MissionReport(algorithm, flight.transport, flight.mission, flight.trajectory, returns, centralised,
                         flight.records, flight.netsim, flight.processes, flight.startup_s, wall_s, flight.agents,
                         spec=world.spec, lattice_field=world.lattice_field, faults_file=setup.faults_path,
                         coordinator_rejected=flight.coordinator_rejected)


def _plane_report(scenario: Scenario, setup: TeamSetup, algorithm: str, flight: Flight,
                  wall_s: float) -> PlaneMissionReport:
    from coordinator.central.plane import simulate_plane

    world = setup.world
    assert isinstance(world, PlaneTeam)
    cands = world.candidates
    rec = flight.records[0]
    choices = [None if n in rec.missing else choice_of(cands[n].samples, rec.plans[n])
               for n in range(world.n_vehicles)]
    try:
        centralised = simulate_plane(world.plane, algorithm, candidates=cands)
    except InfeasibleError:
        centralised = None
    return PlaneMissionReport(algorithm, flight.transport, flight.mission, choices, centralised, rec, flight.netsim,
                              flight.processes, flight.startup_s, wall_s, plane=world.plane, candidates=cands,
                              faults_file=setup.faults_path)


_REPORTS: dict[WorldKind, Callable[[Scenario, TeamSetup, str, Flight, float], Any]] = {
    WorldKind.LATTICE: _lattice_report,
    WorldKind.PLANE: _plane_report,
}
