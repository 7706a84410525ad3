"""The UAV's protocol logic as a sans-I/O state machine.

:class:`AgentProtocol` takes events in — a stage start, a decoded radio message, a
timer tick, all stamped with the runner's ``now`` — and returns outputs: radio messages
to send (:class:`~agent.rounds.Send`), the stage's committed plan (:class:`Committed`)
and timer requests (:class:`WakeAt`). It never touches a socket or a clock; the runners
of :mod:`agent.runner` (Zenoh) and :mod:`coordinator.memory_mission` (in-memory) bind it
to a transport.

Stage discipline
----------------
* A message of the current stage is handed to the round; of a *later* stage it is
  buffered (bounded) until that stage starts; of an *earlier* stage it is dropped and
  counted (``stale``). Duplicates (same sender, stage and sequence number) are dropped
  (``duplicate``); so are messages not addressed to this agent or not from a chain
  neighbour (``not_neighbour``).
* Every stage has a deadline. If the round has not decided by then, the agent commits
  its *contingency*: the unexecuted rest of its last committed plan, then straight
  flight (``u = 0``).
* ``attempt`` numbers rounds inside a stage: attempt 1 is the fallback to the exact
  optimum when a heuristic finds nothing feasible (see :mod:`agent.rounds`).
"""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import dataclass

import numpy as np

from netsim.messages import Message, Restart

from .rounds import Decide, Fallback, RoundContext, Send, make_round
from .world import AgentWorld

__all__ = ["Committed", "WakeAt", "AgentProtocol", "MAX_BUFFERED"]

#: Future-stage messages kept at most (beyond that they are dropped and counted).
MAX_BUFFERED = 64


@dataclass(frozen=True, eq=False)
class Committed:
    """Output: the plan committed for ``stage``; row 0 is the next position.

    Attributes
    ----------
    stage : int
    plan : ndarray of float64, shape (L, D)
    contingency : bool
        True when the round missed its deadline and the contingency was flown.
    detail : str
    attempt : int
        0 for the requested algorithm, 1 for the optimal fallback.
    """

    stage: int
    plan: np.ndarray
    contingency: bool
    detail: str
    attempt: int = 0


@dataclass(frozen=True)
class WakeAt:
    """Output: call :meth:`AgentProtocol.tick` at (runner) time ``at`` seconds."""

    at: float


Output = Send | Committed | WakeAt


class AgentProtocol:
    """One UAV's side of every planning protocol.

    Parameters
    ----------
    index : int
        Position of this vehicle in the chain, 0-based.
    n_agents : int
    algorithm : {"optimal", "best-leader", "best-paths"}
    world : AgentWorld
        This vehicle's own sensing and dynamics.
    position : array_like, shape (D,)
        Initial position.
    mission : str
        Mission name, stamped on every message.
    """

    def __init__(
        self,
        *,
        index: int,
        n_agents: int,
        algorithm: str,
        world: AgentWorld,
        position: np.ndarray,
        mission: str,
    ) -> None:
        if not 0 <= index < n_agents:
            raise ValueError(f"agent index {index} outside 0..{n_agents - 1}")
        self.index = index
        self.n_agents = n_agents
        self.algorithm = algorithm
        self.world = world
        self.mission = mission
        self.position = np.asarray(position, dtype=np.float64).reshape(-1)
        self.contingency = world.straight(self.position)
        self.stage = -1
        self.deadline = float("inf")
        self.committed = True
        self.attempt = 0
        self.round = None
        self.counters: Counter[str] = Counter()
        self._seq = itertools.count()
        self._seen: set[tuple[int, int, int]] = set()
        self._buffer: list[Message] = []

    # -- events --------------------------------------------------------------------------

    def begin_stage(self, stage: int, now: float, deadline: float) -> list[Output]:
        """Start planning ``stage``; commit by ``deadline`` (runner time)."""
        out: list[Output] = []
        if stage <= self.stage:
            self.counters["stale_stage_start"] += 1
            return out
        if not self.committed:
            out += self._commit_contingency("superseded by the next stage")
        self.stage, self.deadline, self.committed, self.attempt = stage, deadline, False, 0
        self._seen = {k for k in self._seen if k[1] >= stage}
        self.round = make_round(self.algorithm, self._context())
        out += self._apply(self.round.start())
        pending, self._buffer = [m for m in self._buffer if m.stage == stage], [
            m for m in self._buffer if m.stage > stage
        ]
        for msg in pending:
            out += self._dispatch(msg)
        if not self.committed:
            out.append(WakeAt(deadline))
        return out

    def receive(self, msg: Message, now: float) -> list[Output]:
        """Handle one decoded radio message."""
        key = (msg.sender, msg.stage, msg.seq)
        if key in self._seen:
            self.counters["duplicate"] += 1
            return []
        if msg.recipient != self.index or msg.sender not in (self.index - 1, self.index + 1):
            self.counters["not_neighbour"] += 1
            return []
        if msg.mission != self.mission:
            self.counters["wrong_mission"] += 1
            return []
        self._seen.add(key)
        if msg.stage < self.stage or (msg.stage == self.stage and self.committed and not isinstance(msg, Restart)):
            self.counters["stale"] += 1
            return []
        if msg.stage > self.stage:
            if len(self._buffer) >= MAX_BUFFERED:
                self.counters["buffer_full"] += 1
                return []
            self.counters["buffered"] += 1
            self._buffer.append(msg)
            return []
        return self._dispatch(msg)

    def tick(self, now: float) -> list[Output]:
        """Timer: fly the contingency if the deadline has passed without a decision."""
        if not self.committed and now >= self.deadline:
            return self._commit_contingency("deadline")
        return []

    # -- internals -----------------------------------------------------------------------

    def _context(self) -> RoundContext:
        return RoundContext(
            self.index, self.n_agents, self.stage, self.position, self.world, self.mission,
            attempt=self.attempt, seq=self._seq,
        )

    def _dispatch(self, msg: Message) -> list[Output]:
        attempt = int(getattr(msg, "attempt", 0))
        if attempt < self.attempt:
            self.counters["stale_attempt"] += 1
            return []
        out: list[Output] = []
        if attempt > self.attempt:
            out += self._switch_to_fallback(start=False)
        if isinstance(msg, Restart):
            if self.index > 0:
                out += self._restart_upstream()
            else:
                out += self._apply(self.round.start())  # type: ignore[union-attr]
            return out
        out += self._apply(self.round.receive(msg))  # type: ignore[union-attr]
        return out

    def _switch_to_fallback(self, start: bool) -> list[Output]:
        self.attempt = 1
        self.counters["fallback"] += 1
        self.round = make_round("optimal", self._context())
        return self._apply(self.round.start()) if start else []

    def _restart_upstream(self) -> list[Output]:
        c = self._context()
        return [Send(self.index - 1, Restart(**c.header(self.index - 1), attempt=self.attempt))]

    def _apply(self, outputs: list) -> list[Output]:
        out: list[Output] = []
        for o in outputs:
            if isinstance(o, Send):
                self.counters[f"sent_{o.message.KIND}"] += 1
                out.append(o)
            elif isinstance(o, Decide):
                out += self._commit(o.plan, False, o.detail)
            elif isinstance(o, Fallback):
                if self.attempt > 0:
                    continue  # the exact optimum failed too: the deadline flies the contingency
                if self.index == 0:
                    out += self._switch_to_fallback(start=True)
                else:
                    out += self._switch_to_fallback(start=False)
                    out += self._restart_upstream()
        return out

    def _commit(self, plan: np.ndarray, contingency: bool, detail: str) -> list[Output]:
        if self.committed:
            return []
        plan = np.asarray(plan, dtype=np.float64)
        self.committed = True
        self.position = plan[0].copy()
        # Contingency for the next stage: the rest of this plan, then straight flight.
        self.contingency = np.concatenate([plan[1:], self.world.straight(plan[-1])[: 1]], axis=0)
        if contingency:
            self.counters["contingency"] += 1
        return [Committed(self.stage, plan, contingency, detail, self.attempt)]

    def _commit_contingency(self, why: str) -> list[Output]:
        return self._commit(self.contingency, True, f"contingency ({why})")
