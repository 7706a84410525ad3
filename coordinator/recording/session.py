"""A run's recording from start to end, for either world: what the CLI hands the run.

:class:`MissionRecording` is the :class:`~coordinator.mission.run.MissionRecorder` a mission is
given: :func:`~coordinator.mission.run.run_mission` starts it with the team's setup, feeds it each
finished stage and finishes it with the report, for every runtime alike (the agents' own files,
with ``--record-agents``, are arranged through :class:`~coordinator.mission.team.AgentRecords`
and merged here). :class:`SimulationRecording` does the same for ``simulate``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from scenario.world import LatticeTeam, PlaneTeam

from .lattice import LatticeRecorder
from .layout import blueprint
from .merge import merge_recordings
from .plane import PlaneRecorder
from .stream import close_stream, open_stream
from .target import RecordTarget

if TYPE_CHECKING:
    import rerun as rr

    from coordinator.central.lattice import PlannedStage, SimulationResult
    from coordinator.central.plane import PlaneResult
    from coordinator.mission.stage_clock import StageRecord
    from coordinator.mission.team import AgentRecords, TeamSetup
    from planners.plane.world import PlaneWorld
    from scenario import Scenario

__all__ = ["MissionRecording", "SimulationRecording", "agent_records"]


def agent_records(target: RecordTarget) -> AgentRecords | None:
    """Where the agents record their own views (an empty directory made now), when asked to."""
    from coordinator.mission.team import AgentRecords

    if not target.agents:
        return None
    directory = target.agents_dir
    directory.mkdir(parents=True, exist_ok=True)
    for old in directory.glob("*.rrd"):
        old.unlink()
    return AgentRecords(str(directory), target.recording_id)


class _Recording:
    def __init__(self, target: RecordTarget) -> None:
        self.target = target
        self.stream: rr.RecordingStream | None = None

    def close(self) -> None:
        """Flush and close the stream; idempotent (a failed run keeps what was recorded)."""
        if self.stream is not None:
            stream, self.stream = self.stream, None
            close_stream(stream)


class MissionRecording(_Recording):
    """Record a mission (see the module docstring)."""

    def __init__(self, target: RecordTarget, algorithm: str) -> None:
        super().__init__(target)
        self.algorithm = algorithm
        self._lattice: LatticeRecorder | None = None
        self._plane: PlaneRecorder | None = None

    def agent_records(self) -> AgentRecords | None:
        return agent_records(self.target)

    def start(self, setup: TeamSetup) -> None:
        world = setup.world
        agents = world.n_vehicles if self.target.agents else 0
        self.stream = open_stream(self.target, blueprint(mission=True, agents=agents))
        if isinstance(world, LatticeTeam):
            self._lattice = LatticeRecorder(self.stream, world.spec, world.lattice_field,
                                            world.report_trajectory(world.starts[None])[0], self.algorithm)
        elif isinstance(world, PlaneTeam):
            self._plane = PlaneRecorder(self.stream, world.plane)

    def stage(self, rec: StageRecord) -> None:
        if self._lattice is not None:
            self._lattice.flown(rec)

    def finish(self, report: Any, setup: TeamSetup) -> None:
        if self._lattice is not None:
            self._lattice.mission_done(report)
        elif self._plane is not None and isinstance(setup.world, PlaneTeam):
            self._plane.mission_done(report, setup.world.candidates)
        self.close()
        if self.target.agents:
            merge_recordings(self.target.path, sorted(self.target.agents_dir.glob("*.rrd")))


class SimulationRecording(_Recording):
    """Record a ``simulate`` run of either world."""

    def __init__(self, target: RecordTarget) -> None:
        super().__init__(target)
        self._lattice: LatticeRecorder | None = None

    def lattice(self, scenario: Scenario, algorithm: str) -> None:
        assert scenario.lattice is not None and scenario.team is not None
        self.stream = open_stream(self.target, blueprint(mission=False))
        self._lattice = LatticeRecorder(self.stream, scenario.spec, scenario.lattice.field, scenario.team.positions,
                                        algorithm)

    def stage(self, stage: PlannedStage) -> None:
        if self._lattice is not None:
            self._lattice.simulated(stage)

    def lattice_done(self, result: SimulationResult) -> None:
        if self._lattice is not None:
            self._lattice.simulation_done(result)
        self.close()

    def plane(self, world: PlaneWorld, result: PlaneResult) -> None:
        self.stream = open_stream(self.target, blueprint(mission=False))
        PlaneRecorder(self.stream, world).simulated(result)
        self.close()
