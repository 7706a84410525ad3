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

from dataclasses import dataclass, field

from netsim.faults import FaultSchedule, Window

__all__ = ["NETSIM_PART", "DownPlan", "crash_plan", "disconnect_plan"]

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
