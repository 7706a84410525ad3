"""Mission control: the stage clock, the Team seam and its runtimes, analysis and reports.

:mod:`coordinator.mission.team`
    The :class:`Team` seam and :class:`TeamSetup`.
:mod:`coordinator.mission.memory_team`, :mod:`coordinator.mission.process_team`, :mod:`coordinator.mission.docker_team`
    The in-memory team (virtual time), spawned processes and parts started by hand over Zenoh,
    and a team in Docker containers (:mod:`coordinator.mission.docker_engine`: the engine, the image).
:mod:`coordinator.mission.flight`
    :func:`fly`: the one mission loop over any team (crash faults included).
:mod:`coordinator.mission.stage_clock`
    The coordinator's state machine: stage starts, commits, the autopilot's contingencies.
:mod:`coordinator.mission.run`
    :func:`run_mission`: flight, centralised reference and the world's report.
:mod:`coordinator.mission.report`, :mod:`coordinator.mission.plane_report`, :mod:`coordinator.mission.analysis`
    What a mission reports, and the stage-by-stage comparison with the centralised plans.
:mod:`coordinator.mission.launcher`, :mod:`coordinator.mission.registry`, :mod:`coordinator.mission.crashes`
    Child processes, running missions on this machine, when crash faults kill and restart.
:mod:`coordinator.mission.readiness`, :mod:`coordinator.mission.pair_dirs`
    What a start-up waits for and what never came; the temporary directories of spawned missions.
"""

from .docker_team import DockerTeam
from .flight import Flight, fly
from .memory_team import MemoryTeam, run_lattice_memory_mission
from .plane_report import PlaneMissionReport
from .process_team import HandStartedTeam, SpawnedTeam, ZenohTeam
from .report import MESSAGE_COUNTERS, MissionReport
from .run import PROTOCOL_ALGORITHMS, MissionInterrupted, mission_setup, run_mission
from .stage_clock import StageClock, StageRecord
from .team import Team, TeamSetup

__all__ = [
    "Team",
    "TeamSetup",
    "MemoryTeam",
    "SpawnedTeam",
    "HandStartedTeam",
    "DockerTeam",
    "ZenohTeam",
    "Flight",
    "fly",
    "run_lattice_memory_mission",
    "StageClock",
    "StageRecord",
    "MissionReport",
    "PlaneMissionReport",
    "MESSAGE_COUNTERS",
    "PROTOCOL_ALGORITHMS",
    "MissionInterrupted",
    "mission_setup",
    "run_mission",
]
