"""The UAV's protocol logic as a sans-I/O state machine: the stages, in order.

:class:`AgentProtocol` takes events in — a stage start, a decoded radio message, a
neighbour's liveliness, a timer tick, all stamped with the runner's ``now`` — and
returns outputs: radio messages to send (:class:`~agent.rounds.Send`) and the stage's
committed plan (:class:`Committed`); :meth:`AgentProtocol.next_wake` says when it next needs a
:meth:`~AgentProtocol.tick`. It never touches a socket or a clock; :mod:`agent.runner` binds it
to a transport and keeps one timer armed at that time. It orchestrates three layers, each
in its own module: link sensing (:mod:`agent.links`), reliability (:mod:`agent.reliability`:
outbox, duplicates, acknowledgements) and the planning round (:mod:`agent.rounds`).

A stage, for one agent
----------------------
1. **Link sensing** (:class:`~agent.links.LinkSensing`). A beacon handshake per link decides
   it up or down for the stage, by the probe time at the latest. The next stage's beacons go
   out as soon as this agent commits, so a stage usually starts with its links decided.
2. **Planning** (:attr:`Phase.PLANNING`). Once both links are decided, the round of the
   stage's algorithm (:mod:`agent.algorithms`) runs on this agent's segment (the agents
   between two down links). Planning messages that arrive earlier are held for it.
3. **Commit** by the deadline: the round's decision, or else the *contingency* — the
   unexecuted rest of the last committed plan, then straight flight (``u = 0``). Once
   committed, the agent tells its left neighbour what it flies next: inside a planning
   message its round declares for it (:attr:`~agent.rounds.Round.tells_left`), else in a
   :class:`~netsim.messages.ContingencyUpdate`.

Messages of other stages. A message of a *later* stage is held (bounded by
:data:`MAX_BUFFERED`) until that stage starts — a neighbour may start a stage before us, as
real processes receive the StageStart at different times — and is then handled as if it had
come after the start. A message of an *earlier* stage is dropped and counted (``stale``), and
so are messages not addressed to this agent or not from a chain neighbour; only what a
neighbour flies next, which stays true after our stage moved on, is kept (and acknowledged).

What is safe. With faults that start and end at stage boundaries (link down, one-way or
both, partitions, range, crashes and restarts at stage boundaries) both ends of every
link reach the same up/down verdict, each segment runs the exact algorithm on its own,
and across every down link the right vehicle flies its contingency while the left one
plans against it, or flies its own if it has not heard it since it last planned with that
neighbour: no separation violation can occur (see ``docs/faults.md``). Losses
inside a stage can make the two ends disagree; that residual risk is measured.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum, auto

import numpy as np

from netsim.messages import Ack, Beacon, ContingencyUpdate, Message, Restart

from .algorithms import ROUNDS
from .links import Link, LinkSensing, LinkStatus
from .reliability import RELIABLE, Reliability
from .rounds import Decide, Fallback, Round, RoundContext, Segment, Send
from .world import AgentWorld

__all__ = ["Committed", "AgentProtocol", "Timing", "Phase", "Output", "MAX_BUFFERED", "RELIABLE"]

#: Future-stage messages kept at most (beyond that they are dropped and counted).
MAX_BUFFERED = 256

#: Messages from the right neighbour that may carry what it flies next.
_CARRIES_CONTINGENCY = ROUNDS.tells_left | {ContingencyUpdate.KIND}


@dataclass(frozen=True)
class Timing:
    """Protocol timers as fractions of the stage budget.

    Attributes
    ----------
    probe_fraction : float
        A link not confirmed by then is down for the stage.
    retransmit_fraction : float
        Interval between retransmissions of an unacknowledged message.
    """

    probe_fraction: float = 0.25
    retransmit_fraction: float = 0.01


@dataclass(frozen=True, eq=False)
class Committed:
    """Output: the plan committed for ``stage``; row 0 is the next position.

    Attributes
    ----------
    stage : int
    plan : ndarray of float64, shape (L, D)
    contingency : bool
        True when the round did not decide and the contingency was flown.
    detail : str
    attempt : int
        0 for the requested algorithm, 1 for the optimal fallback.
    left_link, right_link : LinkStatus
        This agent's view of its links for the stage.
    """

    stage: int
    plan: np.ndarray
    contingency: bool
    detail: str
    attempt: int = 0
    left_link: LinkStatus = LinkStatus.NONE
    right_link: LinkStatus = LinkStatus.NONE


Output = Send | Committed


def _outputs(*parts: Iterable[Output]) -> list[Output]:
    """The outputs of several steps, in order, as one list."""
    return [o for part in parts for o in part]


class Phase(Enum):
    """Where an agent is in its stages."""

    #: A restarted process: it knows nothing of its UAV's state, so it plans nothing (and
    #: sends no beacons) until the coordinator's rejoin.
    UNSYNCED = auto()
    #: No stage under way: none begun yet, or rejoined for the next one.
    IDLE = auto()
    #: The stage's links are being decided; planning messages are held.
    SENSING = auto()
    #: The stage's round runs.
    PLANNING = auto()
    #: The stage's plan is committed (its messages may still be retransmitted).
    COMMITTED = auto()


#: Phases in which no stage waits for this agent's commit.
_SETTLED = frozenset({Phase.UNSYNCED, Phase.IDLE, Phase.COMMITTED})


@dataclass
class _Stage:
    """The stage under way: its number, deadline, and planning messages held for its round."""

    stage: int
    deadline: float
    held: list[Message] = field(default_factory=list)


class AgentProtocol:
    """One UAV's side of every planning protocol.

    Parameters
    ----------
    index : int
        Position of this vehicle in the chain, 0-based.
    n_agents : int
    algorithm : {"optimal", "best-leader", "best-paths"}
        May be changed between stages (the coordinator names it in each StageStart).
    world : AgentWorld
        This vehicle's own sensing and dynamics.
    position : array_like, shape (D,)
        Initial position.
    mission : str
        Mission name, stamped on every message.
    timing : Timing, optional
    synced : bool
        False for a restarted process (:attr:`Phase.UNSYNCED` until :meth:`rejoin`).

    Attributes
    ----------
    phase : Phase
    stage : int
        The stage begun last (-1 before the first).
    st : _Stage or None
        The stage under way (None in :attr:`Phase.UNSYNCED` and :attr:`Phase.IDLE`).
    round : Round or None
        The stage's round, once planning has begun.
    final : bool
        No stage follows the current one (the coordinator's StageStart says so).
    counters : Counter
        What happened, by name (shared by every layer).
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
        timing: Timing | None = None,
        synced: bool = True,
    ) -> None:
        if not 0 <= index < n_agents:
            raise ValueError(f"agent index {index} outside 0..{n_agents - 1}")
        self.index = index
        self.n_agents = n_agents
        self.algorithm = algorithm
        self.world = world
        self.mission = mission
        self.timing = timing or Timing()
        self.position = np.asarray(position, dtype=np.float64).reshape(-1)
        self.contingency = world.straight(self.position)
        self.stage = -1
        self.phase = Phase.IDLE if synced else Phase.UNSYNCED
        self.attempt = 0
        self.round: Round | None = None
        self.st: _Stage | None = None
        self.counters: Counter[str] = Counter()
        self.final = False
        self.radio = Reliability(mission=mission, index=index, n_agents=n_agents, counters=self.counters)
        self.links = LinkSensing(index=index, n_agents=n_agents, counters=self.counters, radio=self.radio)
        self._future: list[Message] = []
        # Whether the left neighbour has what we fly next (see _apply and _tell_left).
        self._told_left = True

    @property
    def committed(self) -> bool:
        """No stage waits for this agent's commit (the current one is committed, or none is
        under way)."""
        return self.phase in _SETTLED

    @property
    def synced(self) -> bool:
        """This agent knows its UAV's state (it is not a restarted process awaiting rejoin)."""
        return self.phase is not Phase.UNSYNCED

    # -- events --------------------------------------------------------------------------

    def begin_stage(self, stage: int, now: float, budget_s: float, final: bool = False) -> list[Output]:
        """Start planning ``stage`` at ``now`` with ``budget_s`` seconds to commit
        (``final``: no stage follows it)."""
        out: list[Output] = []
        if self.phase is Phase.UNSYNCED:
            self.counters["unsynced_stage_start"] += 1
            return out
        if stage <= self.stage:
            self.counters["stale_stage_start"] += 1
            return out
        if stage > self.stage + 1 and self.stage >= 0:
            # Stages went by unheard (the session was cut): the autopilot flew them, so this
            # agent no longer knows where its UAV is. Plan again once the coordinator says.
            self.counters["missed_stages"] += 1
            return out + self.lose_sync(now)
        if not self.committed:
            out += self._commit_contingency("superseded by the next stage", now)
        deadline = now + budget_s
        self.stage, self.phase, self.attempt, self.round = stage, Phase.SENSING, 0, None
        self._told_left = False
        self.final = bool(final)
        self.st = _Stage(stage, deadline)
        self.radio.begin_stage(stage, deadline, max(1e-6, self.timing.retransmit_fraction * budget_s))
        out += self.links.begin_stage(stage, now, now + self.timing.probe_fraction * budget_s, self.algorithm,
                                      self.contingency)
        pending, self._future = [m for m in self._future if m.stage == stage], [m for m in self._future if m.stage > stage]
        for msg in pending:
            out += self._acknowledgements(msg, now)
            out += self._dispatch(msg, now)
        out += self._maybe_start(now)
        if self.phase is Phase.SENSING:
            # Waiting for a link (one may be decided only by the neighbour's first planning
            # message): compute what the round starts from now, not once that message is here.
            self._prepare(stage)
        return out

    def prepare_next(self) -> None:
        """Compute ahead what the next stage's round starts from, once this stage is
        committed: the runner calls it after the commit's messages are out, so the work
        overlaps the rest of the team's stage and the coordinator's round trip, instead of
        seven agents doing it at once when the next stage starts."""
        if self.phase in (Phase.IDLE, Phase.COMMITTED) and not self.final:
            self._prepare(self.stage + 1)

    def receive(self, msg: Message, now: float) -> list[Output]:
        """Handle one decoded radio message."""
        if msg.recipient != self.index or not self.links.is_neighbour(msg.sender):
            self.counters["not_neighbour"] += 1
            return []
        if msg.mission != self.mission:
            self.counters["wrong_mission"] += 1
            return []
        if isinstance(msg, Ack):
            self._on_ack(msg)
            return self._maybe_start(now)
        if isinstance(msg, Beacon):
            return self._on_beacon(msg, now)
        started = self._acknowledgements(msg, now)
        carried = getattr(msg, "contingency", None) if msg.KIND in _CARRIES_CONTINGENCY else None
        late_info = msg.KIND in _CARRIES_CONTINGENCY and msg.stage < self.stage
        if late_info and carried is not None:
            # What a neighbour flies next stays true after our stage moved on (it may be
            # all we will know of it if the link now goes down).
            self.links.learn(msg.sender, msg.stage + 1, carried, self.contingency)
        ack = [self.radio.ack(msg)] if msg.KIND in RELIABLE and (msg.stage >= self.stage or late_info) else []
        if not self.radio.fresh(msg, self.stage):
            return _outputs(self.radio.acks(ack))
        if msg.stage > self.stage:
            if not self._hold(msg):
                return _outputs(self.radio.acks(ack))
            return _outputs(self.radio.ack_held(msg, ack, now))
        result = started + self._dispatch(msg, now)
        return self.radio.ack_handled(msg, ack, result, now) + result

    def peer(self, index: int, alive: bool, now: float) -> list[Output]:
        """A chain neighbour's liveliness changed (its process died or came back)."""
        if not self.links.set_alive(index, alive):
            return []
        if alive or self.committed:
            return []
        link = self.links.link(index)
        if link is None:
            return []
        self.counters["peer_lost"] += 1
        if link.decide_down():
            return self._maybe_start(now)
        # Lost in the middle of planning: what it agreed to is unknowable; fly the contingency.
        return self._commit_contingency(f"neighbour {index} lost mid-stage", now)

    def tick(self, now: float) -> list[Output]:
        """Timers: deferred Acks, retransmissions, the probe time and the deadline."""
        self.counters["tick"] += 1
        st = self.st
        acks: list[Output] = list(self.radio.due_acks(now))
        if st is None or now >= st.deadline and self.committed:
            return acks
        if now >= st.deadline:
            return acks + self._commit_contingency("deadline", now)
        out = acks
        if now >= self.links.probe_at and not self.committed:
            self.links.expire()
            out += self._maybe_start(now)
        out += self.radio.retransmit(now)
        return out

    def next_wake(self) -> float | None:
        """When :meth:`tick` is next needed (runner time, seconds), or None if never: the
        earliest deferred Ack, retransmission before the deadline, probe time while a link is
        undecided, and the deadline while the stage is uncommitted. Derived from the state
        after every event, so a timer whose cause is gone (an acknowledged message, a decided
        link) never fires: the runner keeps a single timer armed at this time."""
        times = self.radio.wake_times()
        if self.st is not None and not self.committed:
            times.append(self.st.deadline)
            if self.links.undecided():
                times.append(self.links.probe_at)
        return min(times, default=None)

    def lose_sync(self, now: float) -> list[Output]:
        """This agent can no longer know its UAV's state (its session to the team was cut):
        commit the contingency of a stage under way, and wait for a :meth:`rejoin`."""
        out: list[Output] = []
        if self.phase is Phase.UNSYNCED:
            return out
        if self.st is not None and not self.committed:
            out += self._commit_contingency("session lost", now)
        self.phase, self.st, self.round = Phase.UNSYNCED, None, None
        self.radio.end_stage()
        self.links.reset()
        self.counters["lost_sync"] += 1
        return out

    def rejoin(self, stage: int, position: np.ndarray, contingency: np.ndarray) -> bool:
        """After a restart: at the start of ``stage`` the UAV is at ``position`` and its
        autopilot's contingency is ``contingency``; plan again from that stage.

        Returns False (and changes nothing) for a stage this agent has already begun.
        """
        if stage <= self.stage:
            return False
        if np.shape(contingency) != self.contingency.shape or np.shape(position) != self.position.shape:
            self.counters["bad_rejoin"] += 1
            return False
        self.stage, self.phase, self.st, self.round = stage - 1, Phase.IDLE, None, None
        self.radio.end_stage()
        self.links.reset()
        self.position = np.asarray(position, dtype=np.float64).reshape(-1).copy()
        self.contingency = np.asarray(contingency, dtype=np.float64).copy()
        self._future = [m for m in self._future if m.stage >= stage]
        self.counters["rejoined"] += 1
        return True

    # -- inbound -------------------------------------------------------------------------

    def _acknowledgements(self, msg: Message, now: float) -> list[Output]:
        """The acknowledgement ``msg`` carries for messages of ours. Returns what follows
        when it completes a link's handshake (the round may start)."""
        if self.links.confirms(msg):
            # The neighbour plans with us, so it knows the link is up: it has our answer to
            # its beacon.
            return self._maybe_start(now) if self.links.confirmed(msg) else []
        self.radio.implied_by(msg)
        return []

    def _on_ack(self, msg: Ack) -> None:
        if self.st is not None and self.links.acked_early(msg):
            return
        if self.radio.acked(msg):
            self.links.acked(msg.sender, msg.acked_seq)

    def _on_beacon(self, msg: Beacon, now: float) -> list[Output]:
        """A neighbour's beacon: a first copy goes to its link's handshake, or is held for
        its (later) stage; a retransmitted copy is acknowledged at once."""
        if not self.radio.fresh(msg, self.stage):
            return _outputs(self.radio.acks([self.radio.ack(msg)])) if msg.stage >= self.stage else []
        self._acknowledgements(msg, now)
        link, early = self.links.for_beacon(msg.sender, msg.stage)
        if link is None:  # a later stage: answered once it begins here
            self._hold(msg)
            return []
        return self._heard_beacon(link, msg, now, early)

    def _heard_beacon(self, link: Link, msg: Beacon, now: float, early: bool) -> list[Output]:
        out: list[Output] = []
        sent = self.links.heard(link, msg, now, early, self.algorithm, self.contingency)
        if sent is None:
            return out
        out += sent
        if not early:
            out += self._maybe_start(now)
        return out

    def _hold(self, msg: Message) -> bool:
        """Keep ``msg`` of a later stage until that stage begins; False if the buffer is full."""
        if len(self._future) >= MAX_BUFFERED:
            self.counters["buffer_full"] += 1
            return False
        self.counters["held_future"] += 1
        self._future.append(msg)
        return True

    def _dispatch(self, msg: Message, now: float) -> list[Output]:
        """A first copy of a message of the current stage, past the reliability layer."""
        st = self.st
        if st is None:  # rejoined before this stage's end: it was never this process's to plan
            self.counters["stale"] += 1
            return []
        carried = getattr(msg, "contingency", None) if msg.KIND in _CARRIES_CONTINGENCY else None
        if carried is not None:
            self.links.learn(msg.sender, msg.stage + 1, carried, self.contingency)
            if isinstance(msg, ContingencyUpdate):
                return []
        if isinstance(msg, Beacon):  # held for this stage
            link = self.links.link(msg.sender)
            return [] if link is None else self._heard_beacon(link, msg, now, early=False)
        if self.committed:
            self.counters["late"] += 1
            return []
        if self.phase is Phase.SENSING:
            st.held.append(msg)
            return []
        return self._deliver(msg, now)

    def _deliver(self, msg: Message, now: float) -> list[Output]:
        """A planning message to the running round (or a Restart of the segment)."""
        assert self.round is not None
        attempt = int(getattr(msg, "attempt", 0))
        if attempt < self.attempt:
            self.counters["stale_attempt"] += 1
            return []
        out: list[Output] = []
        if attempt > self.attempt:
            out += self._switch_to_fallback(now, start=False)
        if isinstance(msg, Restart):
            if self.round.ctx.segment.first:
                out += self._apply(self.round.start(), now)
            else:
                out += self._restart_upstream(now)
            return out
        out += self._apply(self.round.receive(msg), now)
        return out

    # -- planning --------------------------------------------------------------------------

    def _prepare(self, stage: int) -> None:
        """Have the world compute what this agent's round of ``stage`` starts from (where its
        round says it does, :meth:`~agent.rounds.Round.prepares`)."""
        if not ROUNDS.rules(self.algorithm).prepares(self.index):
            return
        try:
            self.world.prepare(stage, self.position, self.algorithm)
        except (ValueError, IndexError):
            pass  # the round meets the same error itself and flies the contingency

    def _context(self, segment: Segment | None = None) -> RoundContext:
        seg = segment or Segment(first=True, last=True)
        return RoundContext(self.index, self.n_agents, self.stage, self.position, self.world, self.mission,
                            seg, attempt=self.attempt, seq=self.radio.seq)

    def _segment(self) -> Segment:
        """This agent's place in its segment, from the stage's link verdicts."""
        left = self.links.link(self.index - 1)
        right = self.links.link(self.index + 1)
        first = left is None or left.status == LinkStatus.DOWN
        last = right is None or right.status == LinkStatus.DOWN
        fixed = None
        right_path = None
        if left is not None and left.status == LinkStatus.DOWN:
            fixed = self.contingency  # head of a segment: fly the contingency
        if right is not None and right.status == LinkStatus.DOWN and fixed is None:
            known = self.links.current(self.index + 1)
            if known is None:
                # Nothing sure to plan against (none heard, or the neighbour may have flown a
                # plan since): fly our own, feasible with its contingency.
                fixed = self.contingency
            else:
                right_path = self.world.roll(known.path, self.stage - known.stage)
        return Segment(first=first, last=last, fixed=fixed, right_path=right_path)

    def _maybe_start(self, now: float) -> list[Output]:
        """Start the round once every link of the stage is decided."""
        st = self.st
        if self.phase is not Phase.SENSING or st is None:
            return []
        if self.links.undecided():
            return []
        seg = self._segment()
        if seg.first and seg.last and seg.fixed is not None:
            return self._commit(seg.fixed, True, "isolated: contingency")
        try:
            self.round = ROUNDS.make(self.algorithm, self._context(seg))
            self.phase = Phase.PLANNING
            out = self._apply(self.round.start(), now)
        except (ValueError, IndexError) as exc:
            # E.g. a stage beyond what the sensor can see: nothing to plan with.
            self.counters[f"cannot_plan:{type(exc).__name__}"] += 1
            return self._commit_contingency(f"cannot plan: {exc}", now)
        held, st.held = st.held, []
        for msg in held:
            if self.committed:
                break
            out += self._deliver(msg, now)
        return out

    def _switch_to_fallback(self, now: float, start: bool) -> list[Output]:
        assert self.round is not None
        self.attempt = 1
        self.counters["fallback"] += 1
        seg = self.round.ctx.segment
        self.round = ROUNDS.make(self.algorithm, self._context(seg))
        return self._apply(self.round.start(), now) if start else []

    def _restart_upstream(self, now: float) -> list[Output]:
        restart = Restart(**self.radio.header(self.index - 1, self.stage), attempt=self.attempt)
        return list(self.radio.send(Send(self.index - 1, restart), now))

    def _apply(self, outputs: list, now: float) -> list[Output]:
        """Carry out a round's outputs: messages go out (to the left neighbour with our next
        contingency, where the round declares it and we have committed), a decision
        commits, a fallback switches to the optimum."""
        out: list[Output] = []
        for o in outputs:
            if isinstance(o, Send):
                if self.committed and o.recipient == self.index - 1 and o.message.KIND in ROUNDS.tells_left:
                    # The left neighbour learns what we fly next (for a link that goes down).
                    o = Send(o.recipient, dataclasses.replace(o.message, contingency=self.contingency))  # type: ignore[call-arg]
                    self._told_left = True
                    self.counters[f"contingency_in_{o.message.KIND}"] += 1
                out += self.radio.send(o, now)
            elif isinstance(o, Decide):
                out += self._commit(o.plan, False, o.detail)
            elif isinstance(o, Fallback):
                if self.attempt > 0:
                    continue  # the exact optimum failed too: the deadline flies the contingency
                assert self.round is not None
                first = self.round.ctx.segment.first
                out += self._switch_to_fallback(now, start=first)
                if not first and o.relay:
                    out += self._restart_upstream(now)
        if self.committed and not self._told_left:
            out += self._tell_left(now)
        return out

    # -- commit ----------------------------------------------------------------------------

    def _tell_left(self, now: float) -> list[Output]:
        """After committing: send the next stage's contingency to the left neighbour."""
        self._told_left = True
        if self.links.view(self.index - 1) != LinkStatus.UP:
            return []
        msg = ContingencyUpdate(**self.radio.header(self.index - 1, self.stage), contingency=self.contingency)
        return list(self.radio.send(Send(self.index - 1, msg), now))

    def _commit(self, plan: np.ndarray, contingency: bool, detail: str) -> list[Output]:
        if self.committed:
            return []
        plan = np.asarray(plan, dtype=np.float64)
        self.phase = Phase.COMMITTED
        self.position = plan[0].copy()
        # Contingency for the next stage: the rest of this plan, then straight flight.
        self.contingency = self.world.roll(plan, 1)
        if contingency:
            self.counters["contingency"] += 1
        out: list[Output] = [Committed(self.stage, plan, contingency, detail, self.attempt,
                                       self.links.view(self.index - 1), self.links.view(self.index + 1))]
        return out + self._probe_next()

    def _probe_next(self) -> list[Output]:
        """Beacons of the next stage, sent on committing this one (see :mod:`agent.links`)."""
        if self.final or self.st is None:
            return []
        return list(self.links.probe_next(self.stage + 1, self.algorithm, self.contingency))

    def _commit_contingency(self, why: str, now: float) -> list[Output]:
        out = self._commit(self.contingency, True, f"contingency ({why})")
        if out and not self._told_left and self.st is not None:
            out += self._tell_left(now)
        return out
