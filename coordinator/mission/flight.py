"""One decentralised flight over any :class:`~coordinator.mission.team.Team`.

:func:`fly` is the mission loop, written once for every runtime and world: start the team,
bind the :class:`~coordinator.mission.stage_clock.StageClock` to the coordinator's transport,
wait for every agent's Hello, run the stages — killing and restarting agents at the stage
boundaries a schedule's crash faults name — and collect what the netsim and the agents counted.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from coordinator.errors import CoordinatorError
from scenario import ScenarioError

from .crashes import NETSIM_PART, crash_plan, disconnect_plan, live_command
from .stage_clock import StageClock, StageRecord
from .team import Team, TeamSetup

__all__ = ["INTERRUPTED_STATS_TIMEOUT_S", "Flight", "FlightInterrupted", "fly", "mission_timeout_s"]

#: How long an interrupted flight asks the netsim for what it counted so far, seconds.
INTERRUPTED_STATS_TIMEOUT_S = 1.0


@dataclass
class Flight:
    """What a decentralised flight produced.

    Attributes
    ----------
    trajectory : ndarray
        As the world reports it (lattice: int64 ``(S + 1, N)``; plane: ``(S + 1, N, D)``).
    records : list of StageRecord
    netsim : dict
        The netsim's statistics (counters per stage and link, faults applied, rejections).
    agents : list of dict
        Per agent: the refusals and protocol counters it reported.
    processes : dict
        The report's ``processes``.
    startup_s : float
        Until every agent had said Hello.
    elapsed_s : float
        The team's clock from start-up to the end (virtual seconds in memory).
    mission : str
    transport : str
    coordinator_rejected : dict
        Messages the coordinator refused, by reason.
    """

    trajectory: np.ndarray
    records: list[StageRecord]
    netsim: dict[str, Any]
    agents: list[dict[str, Any]]
    processes: dict[str, Any]
    startup_s: float
    elapsed_s: float
    mission: str
    transport: str
    coordinator_rejected: dict[str, int]


class FlightInterrupted(KeyboardInterrupt):
    """Ctrl-C (or a SIGTERM the command line turns into one) after at least one stage: the team
    is closed, and :attr:`flight` holds the stages flown so far.

    A :class:`KeyboardInterrupt`, so that whoever does not look for it sees the interrupt."""

    def __init__(self, flight: Flight) -> None:
        super().__init__()
        self.flight = flight


def mission_timeout_s(stages: int, budget_s: float, period_s: float | None) -> float:
    """How long a whole mission may take before it is declared stuck."""
    return stages * (budget_s * 1.5 + 1.0 + (period_s or 0.0)) + 10.0


def fly(
    team: Team,
    setup: TeamSetup,
    algorithm: str,
    *,
    period_s: float | None = None,
    budget_s: float = 5.0,
    on_stage: Callable[[StageRecord], None] | None = None,
    ready_timeout_s: float = 60.0,
) -> Flight:
    """Fly ``setup``'s mission on ``team`` with ``algorithm``; the team is closed afterwards.

    Raises
    ------
    CoordinatorError
        A part that fails to start, agents that never say Hello, or a mission that does
        not finish within :func:`mission_timeout_s`.
    FlightInterrupted
        Interrupted after at least one stage: the flight so far (before that, the
        :class:`KeyboardInterrupt` itself).
    """
    crashes, disconnects = crash_plan(setup.faults), disconnect_plan(setup.faults)
    interrupted: KeyboardInterrupt | None = None
    if disconnects and not team.can_disconnect:
        raise ScenarioError("disconnect faults are real network faults: they need the container runtime (--runtime docker)",
                            source=setup.faults_path or "faults", key="kind")
    try:
        team.start(setup)
        mission_start: list[float] = []

        def before_stage(k: int) -> list[str]:
            if not mission_start:
                mission_start.append(team.now())
            t = team.now() - mission_start[0]
            kill, restart = crashes.actions(k, t)
            cut, restore = disconnects.actions(k, t)
            events = [e for e in (team.crash(i) for i in kill) if e is not None]
            for p in cut:
                event = team.disconnect(p)
                if event is not None:
                    # Off the network, not dead: its stages wait for it as for a late commit.
                    clock.expect_back(range(setup.world.n_vehicles) if p == NETSIM_PART else [p])
                    events.append(event)
            if kill:
                team.after_crashes()
            for i in restart:
                event = team.restart(i)
                if event is not None:
                    clock.await_hello(i)
                    events.append(event)
            events += [e for e in (team.reconnect(p) for p in restore) if e is not None]
            return events

        def on_fault(action: str, argument: str) -> None:
            live_command(action, argument, setup.world.n_vehicles, crashes,
                         disconnects if team.can_disconnect else None)

        clock = StageClock(
            mission=team.mission, stages=setup.stages, world=setup.world, budget_s=budget_s,
            grace_s=team.grace_s(budget_s), period_s=period_s, keys=team.keys, on_stage=on_stage,
            algorithm=algorithm, before_stage=before_stage, on_fault=on_fault,
        )
        clock.bind(team.connect(clock.handle, clock.peer))
        startup = team.await_ready(clock, ready_timeout_s)
        t0 = team.now()
        try:
            clock.start()
            limit = mission_timeout_s(setup.stages, budget_s, period_s)
            if not team.run(lambda: clock.done, limit):
                raise CoordinatorError(f"mission did not finish within {limit:.0f} s")
            netsim = team.finish()
        except KeyboardInterrupt as exc:
            if not clock.records:
                raise
            interrupted = exc
            # What the netsim counted so far, if it still answers (the same Ctrl-C may stop it).
            netsim = team.stats_now(INTERRUPTED_STATS_TIMEOUT_S)
        elapsed = team.now() - t0
        agents = team.agent_reports(clock)
        processes = team.processes()
    finally:
        team.close()
    # A stage that was ending when the interrupt came may have its row but not its record yet.
    flown = len(clock.records)
    trajectory = setup.world.report_trajectory(np.stack(clock.trajectory[:flown + 1]))
    flight = Flight(trajectory, clock.records[:flown], netsim, agents, processes, startup, elapsed, team.mission,
                    team.transport_name, dict(clock.rejected))
    if interrupted is not None:
        raise FlightInterrupted(flight) from interrupted
    return flight
