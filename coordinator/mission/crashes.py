"""When to take parts of a team down and bring them back: crash and disconnect faults.

The radio side of a crash (dropping the agent's traffic) is the netsim's; killing the
process and starting a new one is the coordinator's. A disconnect has no radio side: the
container runtime takes the part's container off the mission network. Both read the same
:class:`~netsim.faults.FaultSchedule`, so they agree on the window. They take effect at stage
boundaries: just before a stage starts, every part whose window contains that stage (and the
mission time) is taken down, and every part taken down whose windows no longer do is brought
back (a window with no end means never).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from netsim.errors import FaultError
from netsim.faults import Crash, Disconnect, FaultSchedule, Window, fault_from_dict
from netsim.messages import FaultAction

__all__ = ["NETSIM_PART", "DownPlan", "crash_plan", "disconnect_plan", "live_command"]

#: The part index a disconnect of the netsim's container has (agents are 0..N-1).
NETSIM_PART = -1


@dataclass
class DownPlan:
    """The down/up state machine of one kind of fault over one mission.

    Parameters
    ----------
    windows : list of (part, Window, name)
        Each fault's part (agent index, or :data:`NETSIM_PART`), window and name.
    """

    windows: list[tuple[int, Window, str]]
    down: set[int] = field(default_factory=set)

    def __bool__(self) -> bool:
        return bool(self.windows)

    def add(self, part: int, window: Window, name: str) -> None:
        """A fault injected while the mission runs (``coopsearch fault MISSION crash AGENT``)."""
        self.windows.append((part, window, name))

    def clear(self, name: str) -> None:
        """End the faults named ``name`` (every one for ``""``): their parts come back next stage."""
        self.windows = [w for w in self.windows if name and w[2] != name]

    def actions(self, stage: int, mission_time: float) -> tuple[list[int], list[int]]:
        """Parts to take down and to bring back before ``stage`` starts at ``mission_time``."""
        want_down = {part for part, window, _ in self.windows if window.active(stage, mission_time)}
        take_down = sorted(want_down - self.down)
        bring_back = sorted(self.down - want_down)
        self.down = (self.down | set(take_down)) - set(bring_back)
        return take_down, bring_back


def crash_plan(schedule: FaultSchedule | None) -> DownPlan:
    """The agents the schedule's crash faults kill, and when they restart."""
    return DownPlan([(c.agent, c.window, c.name) for c in schedule.crashes()] if schedule is not None else [])


def disconnect_plan(schedule: FaultSchedule | None) -> DownPlan:
    """The parts the schedule's disconnect faults take off the network, and when they return."""
    if schedule is None:
        return DownPlan([])
    return DownPlan([(NETSIM_PART if d.netsim else int(d.agent or 0), d.window, d.name) for d in schedule.disconnects()])


def live_command(action: str, argument: str, n_agents: int, crashes: DownPlan, disconnects: DownPlan | None) -> None:
    """Take on a live :class:`~netsim.messages.FaultCommand` (the one the netsim hears too).

    A crash it adds to ``crashes``; a disconnect to ``disconnects`` (None: the runtime has no
    containers, and ``coopsearch fault`` refuses it there); a clear ends the named faults of
    both. One the netsim would refuse changes nothing here either (it will not show in its log
    as applied); every other kind is the radio's alone.
    """
    if action == FaultAction.CLEAR:
        for plan in (crashes, disconnects):
            if plan is not None:
                plan.clear(argument)
        return
    try:
        fault = fault_from_dict(json.loads(argument), "fault", n_agents)
    except (ValueError, FaultError):
        return
    if isinstance(fault, Crash):
        crashes.add(fault.agent, fault.window, fault.name)
    elif isinstance(fault, Disconnect) and disconnects is not None:
        disconnects.add(NETSIM_PART if fault.netsim else int(fault.agent or 0), fault.window, fault.name)
