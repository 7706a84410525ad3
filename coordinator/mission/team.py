"""The Team seam: whatever runs a mission's netsim and agents, seen from the coordinator.

:func:`coordinator.mission.run.fly` drives a mission through this one interface, so the stage
clock, crash handling and the report are written once for every runtime:

* :class:`~coordinator.mission.memory_team.MemoryTeam` — one process, the in-memory network,
  virtual time (deterministic; thousands of stages in the tests);
* :class:`~coordinator.mission.process_team.SpawnedTeam` — the netsim and every agent spawned as
  OS processes, talking over Zenoh;
* :class:`~coordinator.mission.process_team.HandStartedTeam` — parts started by hand
  (``coopsearch netsim`` / ``coopsearch agent``), possibly on other machines: connect to them.

* :class:`~coordinator.mission.docker_team.DockerTeam` — the netsim and every agent each in a
  Docker container on a network of the mission's own; it alone can cut a part off the network
  for real (``disconnect`` faults). After start-up it is a
  :class:`~coordinator.mission.process_team.ZenohTeam` like the two above.

The life of a team, as :func:`~coordinator.mission.run.fly` calls it::

    team.start(setup)                  # bring up the netsim and the agents
    transport = team.connect(handler, peer)  # the coordinator's own transport, for the stage clock
    team.await_ready(clock)            # every agent has said Hello
    clock.start(); team.run(until=lambda: clock.done, timeout_s=...)
    stats = team.finish()              # the netsim's statistics, once the last messages settled
                                       # (interrupted: team.stats_now(timeout_s), as they stand)
    team.close()                       # always: nothing of the team outlives the mission
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, Any, Protocol

from netsim.faults import FaultSchedule
from netsim.messages import Keyring
from netsim.transport import Handler, PeerHandler, Transport
from scenario.world import TeamWorld

if TYPE_CHECKING:
    from .stage_clock import StageClock

__all__ = ["AgentRecords", "Runtime", "TeamSetup", "Team"]


class Runtime(StrEnum):
    """Where a team's netsim and agents run: one OS process each, one Docker container each, or
    in the coordinator's process on the in-memory network (``mission --runtime``, a sweep's
    ``runtime`` axis)."""

    PROCESS = "process"
    DOCKER = "docker"
    MEMORY = "memory"


@dataclass(frozen=True)
class AgentRecords:
    """Where every agent records its own view (``--record-agents``).

    Attributes
    ----------
    directory : str
        Each agent process writes ``agent-N-PID.rrd`` here (:func:`agent.recording.agent_record_path`).
    recording_id : str
        The coordinator's recording id, so the files merge into its recording.
    """

    directory: str
    recording_id: str


@dataclass(frozen=True)
class TeamSetup:
    """What a team needs to start a mission.

    Attributes
    ----------
    world : TeamWorld
        The scenario's world adapter (team size, starts, radio range and metric).
    stages : int
        Stages the mission flies (agents of a random field extend it to this length).
    mission : str or None
        Mission name; ``None``: the team picks one (random for spawned processes).
    faults : FaultSchedule or None
        The radio faults the netsim applies (crashes are the coordinator's, through
        :meth:`Team.crash` / :meth:`Team.restart`).
    faults_path : str or None
        The schedule's file, for netsim processes that load it themselves.
    seed : int
        Seed of the link model's random draws.
    scenario_path : str or None
        The scenario file, for agent and netsim processes that load it themselves.
    agent_records : AgentRecords or None
        Whether and where the agents record their own views.
    """

    world: TeamWorld
    stages: int
    mission: str | None = None
    faults: FaultSchedule | None = None
    faults_path: str | None = None
    seed: int = 0
    scenario_path: str | None = None
    agent_records: AgentRecords | None = None


class Team(Protocol):
    """A mission's netsim and agents, however they run (see the module docstring).

    Attributes
    ----------
    transport_name : str
        The report's ``transport``: ``"memory"`` or ``"zenoh"``.
    mission : str
        The mission name (set by :meth:`start`).
    keys : Keyring or None
        The coordinator's keys, which it signs and verifies with (set by :meth:`start`).
    can_disconnect : bool
        Whether :meth:`disconnect` can take a part off a real network (containers only).
    """

    transport_name: str
    mission: str
    keys: Keyring | None
    can_disconnect: bool

    def start(self, setup: TeamSetup) -> None:
        """Bring up the netsim and one agent per UAV (or check that they are there)."""

    def connect(self, handler: Handler, peer_handler: PeerHandler | None = None) -> Transport:
        """The coordinator's transport, delivering messages to ``handler`` and the liveliness of
        the agents and the netsim to ``peer_handler``."""

    def grace_s(self, budget_s: float) -> float:
        """How long after a stage's deadline the coordinator waits for late commits."""

    def await_ready(self, clock: StageClock, timeout_s: float) -> float:
        """Wait until every agent has said Hello; returns the start-up time in seconds."""

    def run(self, until: Callable[[], bool], timeout_s: float) -> bool:
        """Deliver messages and timers until ``until()`` holds; False if ``timeout_s`` passed."""

    def now(self) -> float:
        """The team's clock (virtual in memory), seconds."""

    def crash(self, agent: int) -> str | None:
        """Kill ``agent``'s process; what happened, or ``None`` where the team cannot."""

    def after_crashes(self) -> None:
        """Called once after the crashes before a stage, before any restart."""

    def restart(self, agent: int) -> str | None:
        """Start ``agent`` again (it rejoins); what happened, or ``None`` where the team cannot."""

    def disconnect(self, part: int) -> str | None:
        """Take ``part`` (an agent, or ``NETSIM_PART``) off the mission network; what happened."""

    def reconnect(self, part: int) -> str | None:
        """Put ``part`` back on the mission network; what happened."""

    def finish(self) -> dict[str, Any]:
        """The netsim's statistics, once the mission's last messages have settled."""

    def stats_now(self, timeout_s: float) -> dict[str, Any]:
        """The netsim's statistics as they stand (an interrupted mission), without waiting for
        messages to settle; ``{}`` if it does not answer within ``timeout_s``."""

    def agent_reports(self, clock: StageClock) -> list[dict[str, Any]]:
        """Per agent: the counters and refusals it reported (``rejected``, ``counters``)."""

    def processes(self) -> dict[str, Any]:
        """The report's ``processes``: pids and endpoint where there are processes."""

    def close(self) -> None:
        """Stop every part the team started; idempotent."""
