"""When to kill and restart agent processes: the crash faults of a schedule.

The radio side of a crash (dropping the agent's traffic) is the netsim's; killing the
process and starting a new one is the coordinator's. Both read the same
:class:`~netsim.faults.FaultSchedule`, so they agree on the window. Crashes take effect
at stage boundaries: just before a stage starts, every agent whose crash window
contains that stage (and the mission time) is killed, and every killed agent whose
windows no longer do is restarted (a window with no end means no restart).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from netsim.faults import FaultSchedule

__all__ = ["CrashPlan"]


@dataclass
class CrashPlan:
    """The crash state machine of one mission.

    Parameters
    ----------
    schedule : FaultSchedule or None
    """

    schedule: FaultSchedule | None
    down: set[int] = field(default_factory=set)

    def actions(self, stage: int, mission_time: float) -> tuple[list[int], list[int]]:
        """Agents to kill and to restart before ``stage`` starts at ``mission_time``."""
        crashes = self.schedule.crashes() if self.schedule is not None else []
        want_down = {c.agent for c in crashes if c.window.active(stage, mission_time)}
        kill = sorted(want_down - self.down)
        restart = sorted(a for a in self.down - want_down)
        self.down = (self.down | set(kill)) - set(restart)
        return kill, restart
