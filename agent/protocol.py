"""The UAV's protocol logic as a sans-I/O state machine.

:class:`AgentProtocol` takes events in — a stage start, a decoded radio message, a
neighbour's liveliness, a timer tick, all stamped with the runner's ``now`` — and
returns outputs: radio messages to send (:class:`~agent.rounds.Send`) and the stage's
committed plan (:class:`Committed`); :meth:`AgentProtocol.next_wake` says when it next needs a
:meth:`~AgentProtocol.tick`. It never touches a socket or a clock; :mod:`agent.runner` binds it
to a transport and keeps one timer armed at that time.

A stage, for one agent
----------------------
1. **Link sensing.** A three-message handshake per link, carrying both ends'
   contingencies: one end *opens* it with a :class:`Beacon`, the other *answers* with its
   own (``answers`` = the opener's sequence number, which acknowledges it), and the opener
   acknowledges the answer. A link is *up* for the stage once the neighbour's beacon has
   arrived *and* our own has been acknowledged, so both directions work; it is *down* if
   that has not happened within the probe time (``probe_fraction`` of the stage budget)
   or the neighbour's liveliness token is gone, and a beacon that arrives after that gets
   no answer. The end that opens is the one that commits the stage before later (the left
   end in the chain rounds, the end further from the chain's middle in best leader, see
   :meth:`AgentProtocol._opens`); if both open, each acknowledges the other's beacon.
   The beacons of stage ``k + 1`` go out as soon as the agent commits stage ``k`` (unless
   the coordinator said ``k`` is the final stage), not when ``k + 1`` starts: the
   exchange then runs while the rest of the team finishes ``k``, and a stage usually
   starts with its links decided, so planning begins at once. The netsim routes such an
   early beacon with the positions of *its* stage (it holds it until both ends' commits
   of the stage before, which say where each will be, are in); the verdict is the same
   as if it had been sent at the start.
2. **Planning.** Once both links are decided, the round of :mod:`agent.rounds` runs on
   this agent's segment (the agents between two down links). Planning messages that
   arrive earlier are held for it.
3. **Commit** by the deadline: the round's decision, or else the *contingency* — the
   unexecuted rest of the last committed plan, then straight flight (``u = 0``).

Reliability. Beacons and planning messages are retransmitted every
``retransmit_fraction`` of the budget until acknowledged or the stage ends; the receiver
processes one copy (duplicates are dropped by sender, stage and sequence number) and
acknowledges with an :class:`Ack`, except where the protocol's next message already says it
arrived: the answering beacon acknowledges the opening one, the chain rounds' forward the
answer to its sender's beacon (the forward goes only over a link its sender knows is up),
a :class:`ChainBackward` the :class:`ChainForward` it answers, best leader's
:class:`LeaderSums` the :class:`LeaderSweep` that passed its sender on the way to the
segment's end and its opener's :class:`LeaderSweep` the answer to that end's beacon, and the
left neighbour's next-stage beacon (it committed) our :class:`ChainBackward`. A fault-free
link then carries 4 messages a stage in the chain protocols (two beacons, the forward and
the backward; 8 if every message had its own Ack) and 8 to 11 in best leader (N = 7: 52 a
stage; 14 a link with an Ack for each): two beacons, two sweeps, two sums and their Acks, and
right of the chain's middle a contingency update and its Ack. Off the middle, the sums an
agent relays only once it has decided (see :func:`~agent.rounds.relays_after_deciding`)
acknowledge the sums it decided with, and leftwards carry its next contingency instead of an
update. The answering end of a best-leader link starts planning, and so relays the sweeps,
only once it knows the link; the opener's sweep reaches it no later than the other sweep
does, except on the link left of the middle of an even chain, whose answer is acknowledged
at once (see :meth:`AgentProtocol._sweep_in_time`). An answer can be a round trip to the segment's end away,
longer than the sender's retransmission interval in a long chain or a slow stage: if it
has not gone out within half that interval the Ack is sent after all
(deferred, from :meth:`AgentProtocol.tick`). A retransmitted copy is acknowledged explicitly
at once, and so is a backward that does not make its receiver probe the next stage. A
message of a *later* stage is held (bounded) until that stage starts — a neighbour may start
a stage before us, as real processes receive the StageStart at different times — and a
forward or sweep held so is acknowledged by the answer that follows (or deferred), as if it
had come after the start; a message of an *earlier* stage is dropped and counted
(``stale``);
so are messages not addressed to this agent or not from a chain neighbour.

What is safe. With faults that start and end at stage boundaries (link down, one-way or
both, partitions, range, crashes and restarts at stage boundaries) both ends of every
link reach the same up/down verdict, each segment runs the exact algorithm on its own,
and across every down link the right vehicle flies its contingency while the left one
plans against it: no separation violation can occur (see ``docs/faults.md``). Losses
inside a stage can make the two ends disagree; that residual risk is measured.
"""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

import dataclasses

from netsim.messages import Ack, Beacon, ContingencyUpdate, Message, Restart

from .algorithms import ROUNDS
from .rounds import Decide, Fallback, RoundContext, Segment, Send
from .world import AgentWorld

__all__ = ["Committed", "AgentProtocol", "Timing", "MAX_BUFFERED", "LINK_NONE", "LINK_DOWN", "LINK_UP"]

#: Future-stage messages kept at most (beyond that they are dropped and counted).
MAX_BUFFERED = 256

LINK_NONE, LINK_DOWN, LINK_UP = -1, 0, 1

#: Messages from the right neighbour that may carry what it flies next.
_CARRIES_CONTINGENCY = ROUNDS.tells_left | {ContingencyUpdate.KIND}

#: Message kinds that are acknowledged and retransmitted.
RELIABLE = frozenset({Beacon.KIND, Restart.KIND, ContingencyUpdate.KIND}) | ROUNDS.kinds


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
    left_link, right_link : int
        This agent's view of its links for the stage (-1 none, 0 down, 1 up).
    """

    stage: int
    plan: np.ndarray
    contingency: bool
    detail: str
    attempt: int = 0
    left_link: int = LINK_NONE
    right_link: int = LINK_NONE


Output = Send | Committed


@dataclass
class _Link:
    peer: int
    alive: bool = True
    heard: bool = False
    acked: bool = False
    beacon_seq: int | None = None
    status: int | None = None  # None until decided for the stage


@dataclass
class _Pending:
    send: Send
    next_at: float


@dataclass
class _Known:
    """A neighbour's contingency as last heard: the path for stage ``stage``."""

    stage: int
    path: np.ndarray


@dataclass
class _StageState:
    stage: int
    deadline: float
    probe_at: float
    retransmit_s: float
    links: dict[int, _Link] = field(default_factory=dict)
    held: list[Message] = field(default_factory=list)
    outbox: dict[int, _Pending] = field(default_factory=dict)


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
        False for a restarted process: it knows nothing of its UAV's state, so it plans
        nothing (and sends no beacons) until the coordinator's :meth:`rejoin`.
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
        self.committed = True
        self.attempt = 0
        self.round = None
        self.st: _StageState | None = None
        self.counters: Counter[str] = Counter()
        self._seq = itertools.count()
        self._seen: set[tuple[int, int, int]] = set()
        self._future: list[Message] = []
        self._alive = {p: True for p in (index - 1, index + 1) if 0 <= p < n_agents}
        self._known: dict[int, _Known] = {}
        self._told_left = True
        self.synced = synced
        #: No stage follows the current one (the coordinator's StageStart says so).
        self.final = False
        # Links of stage ``_early_stage`` probed on committing the stage before it.
        self._early: dict[int, tuple[_Link, Send]] = {}
        self._early_stage: int | None = None
        # Acks deferred because an answer should say it (see _defer_ack): (peer, stage, seq)
        # -> (due time, the Ack to send then, the kind of our answer that makes it needless).
        self._deferred: dict[tuple[int, int, int], tuple[float, Send, tuple[str, ...]]] = {}
        self._ack_delay_s: float | None = None

    # -- events --------------------------------------------------------------------------

    def begin_stage(self, stage: int, now: float, budget_s: float, final: bool = False) -> list[Output]:
        """Start planning ``stage`` at ``now`` with ``budget_s`` seconds to commit
        (``final``: no stage follows it)."""
        out: list[Output] = []
        if not self.synced:
            self.counters["unsynced_stage_start"] += 1
            return out
        if stage <= self.stage:
            self.counters["stale_stage_start"] += 1
            return out
        if not self.committed:
            out += self._commit_contingency("superseded by the next stage", now)
        deadline = now + budget_s
        self.stage, self.committed, self.attempt, self.round = stage, False, 0, None
        self._told_left = False
        self.final = bool(final)
        self.st = st = _StageState(stage, deadline, now + self.timing.probe_fraction * budget_s,
                                   max(1e-6, self.timing.retransmit_fraction * budget_s))
        self._ack_delay_s = 0.5 * st.retransmit_s
        self._deferred = {k: v for k, v in self._deferred.items() if k[1] >= stage - 1}
        self._seen = {k for k in self._seen if k[1] >= stage}
        early = self._early if self._early_stage == stage else {}
        self._early, self._early_stage = {}, None
        for peer, alive in self._alive.items():
            if not alive:
                st.links[peer] = _Link(peer, alive=False, status=LINK_DOWN)
            elif peer in early:
                # Probed since our last commit: our beacon is out (and maybe acknowledged).
                link, send = early[peer]
                st.links[peer] = link
                if not link.acked:
                    st.outbox[link.beacon_seq] = _Pending(send, now + st.retransmit_s)  # type: ignore[index]
                self._resolve(link)
            else:
                link = st.links[peer] = _Link(peer)
                if self._opens(peer):
                    send = self._beacon(peer, stage)
                    link.beacon_seq = send.message.seq
                    self.counters["opened_link"] += 1
                    out += self._send(send, now)
        pending, self._future = [m for m in self._future if m.stage == stage], [m for m in self._future if m.stage > stage]
        for msg in pending:
            out += self._implied_ack(msg, now)
            out += self._dispatch(msg, now)
        out += self._maybe_start(now)
        if self.round is None and not self.committed:
            # Waiting for a link (in the chain rounds the left one is decided by the forward
            # itself): compute what the round starts from now, not once the message is here.
            self._prepare(stage)
        return out

    def prepare_next(self) -> None:
        """Compute ahead what the next stage's round starts from, once this stage is
        committed: the runner calls it after the commit's messages are out, so the work
        overlaps the rest of the team's stage and the coordinator's round trip, instead of
        seven agents doing it at once when the next stage starts."""
        if self.committed and not self.final and self.synced:
            self._prepare(self.stage + 1)

    def _prepare(self, stage: int) -> None:
        """Have the world compute what this agent's round of ``stage`` starts from: optimal's
        candidate sets, best leader's myopic paths, and in best paths the chain's first
        agent's (the others start from their neighbour's paths)."""
        if not ROUNDS.rules(self.algorithm).prepares(self.index):
            return
        try:
            self.world.prepare(stage, self.position, self.algorithm)
        except (ValueError, IndexError):
            pass  # the round meets the same error itself and flies the contingency

    def receive(self, msg: Message, now: float) -> list[Output]:
        """Handle one decoded radio message."""
        if msg.recipient != self.index or msg.sender not in self._alive:
            self.counters["not_neighbour"] += 1
            return []
        if msg.mission != self.mission:
            self.counters["wrong_mission"] += 1
            return []
        out: list[Output] = []
        if isinstance(msg, Ack):
            self._on_ack(msg, now)
            return self._maybe_start(now)
        if isinstance(msg, Beacon):
            return self._on_beacon(msg, now)
        started = self._implied_ack(msg, now)
        late_info = msg.KIND in _CARRIES_CONTINGENCY and msg.stage < self.stage
        if late_info and msg.contingency is not None:
            # What a neighbour flies next stays true after our stage moved on (it may be
            # all we will know of it if the link now goes down).
            self._learn(msg.sender, msg.stage + 1, msg.contingency)
        key = (msg.sender, msg.stage, msg.seq)
        first = key not in self._seen
        if msg.KIND in RELIABLE and (msg.stage >= self.stage or late_info):
            out.append(Send(msg.sender, self._ack(msg)))
        if not first:
            self.counters["duplicate"] += 1
            return self._count_acks(out)
        if msg.stage < self.stage:
            self.counters["stale"] += 1
            return self._count_acks(out)
        self._seen.add(key)
        if msg.stage > self.stage:
            if len(self._future) >= MAX_BUFFERED:
                self.counters["buffer_full"] += 1
                return self._count_acks(out)
            self.counters["held_future"] += 1
            self._future.append(msg)
            answers = self._answer_kinds(msg)
            if out and answers:
                # Our answer will acknowledge it once its stage starts here.
                return self._defer_ack(msg, out[0], now, answers)
            return self._count_acks(out)
        result = started + self._dispatch(msg, now)
        answers = self._answer_kinds(msg)
        if out and self._acked_by(msg, result):
            out = []  # the answer acknowledges it
        elif out and answers:
            return self._defer_ack(msg, out[0], now, answers) + result
        return self._count_acks(out) + result

    def _count_acks(self, out: list[Output]) -> list[Output]:
        self.counters["sent_ack"] += len(out)
        return out

    def _answer_kinds(self, msg: Message) -> tuple[str, ...]:
        """Kinds of our message to ``msg``'s sender (same stage) that will acknowledge it."""
        return ROUNDS.answered_by(msg, self.index, self.n_agents)

    def _defer_ack(self, msg: Message, ack: Send, now: float, answers: tuple[str, ...]) -> list[Output]:
        """Leave the Ack of ``msg`` to our answer (a message of one of the kinds ``answers``,
        same stage, to its sender), unless that is not sent within half the sender's
        retransmission interval: then the Ack goes after all (from :meth:`tick`). An answer
        can be a whole round trip to the segment's end away (a long chain, a slow stage);
        without the bound its sender would retransmit meanwhile."""
        if self._ack_delay_s is None:
            return self._count_acks([ack])  # no stage yet: no interval known
        due = now + self._ack_delay_s
        self._deferred[(msg.sender, msg.stage, msg.seq)] = (due, ack, answers)
        return []

    def _answered(self, send: Send) -> None:
        """``send`` is going out: acks it makes needless are dropped."""
        kind, stage = send.message.KIND, send.message.stage
        for key, (_, _, answers) in list(self._deferred.items()):
            if key[0] == send.recipient and key[1] == stage and kind in answers:
                del self._deferred[key]
                self.counters["implied_ack_sent"] += 1

    def _due_acks(self, now: float) -> list[Output]:
        out: list[Output] = []
        for key, (due, ack, _) in list(self._deferred.items()):
            if due <= now:
                del self._deferred[key]
                out.append(ack)
                self.counters["deferred_ack"] += 1
        return self._count_acks(out)

    def _acked_by(self, msg: Message, result: list[Output]) -> bool:
        """Whether the outputs of handling ``msg`` (a first copy, of this stage) already
        answer it, so no :class:`Ack` is needed: an answer its round declares, or for a
        message its recipient commits on the next stage's beacon to its sender."""
        if msg.KIND in ROUNDS.commits_recipient:
            return any(isinstance(o, Send) and o.recipient == msg.sender and o.message.KIND == Beacon.KIND
                       and o.message.stage == msg.stage + 1 for o in result)
        answers = self._answer_kinds(msg)
        return bool(answers) and any(isinstance(o, Send) and o.recipient == msg.sender
                                     and o.message.KIND in answers for o in result)

    def _implied_ack(self, msg: Message, now: float) -> list[Output]:
        """The acknowledgement a message carries for one of ours (see the module docstring).
        Returns what follows when it completes a link's handshake (the round may start)."""
        if ROUNDS.confirms_link(msg.KIND, self.index - msg.sender):
            # The neighbour plans with us, so it knows the link is up: it has our answer to
            # its beacon.
            link, early = self._find_link(msg.sender, msg.stage)
            if link is not None and link.beacon_seq is not None and self._beacon_acked(link, early) and not early:
                self._resolve(link)
                return self._maybe_start(now)
            return []
        st = self.st
        if st is None:
            return []
        attempt: int | None
        if isinstance(msg, Beacon):  # the neighbour committed: it has what it committed on
            kinds, stage, attempt = tuple(ROUNDS.commits_recipient), msg.stage - 1, None
        else:
            kinds, stage, attempt = ROUNDS.acknowledged_by(msg, self.index, self.n_agents), msg.stage, \
                getattr(msg, "attempt", 0)
            if not kinds:
                return []
        for seq, p in list(st.outbox.items()):
            m = p.send.message
            if p.send.recipient == msg.sender and m.KIND in kinds and m.stage == stage \
                    and (attempt is None or getattr(m, "attempt", 0) == attempt):
                del st.outbox[seq]
                self.counters["implied_ack"] += 1
        return []

    # -- link sensing ----------------------------------------------------------------------

    def _opens(self, peer: int) -> bool:
        """Whether this agent opens the beacon handshake of its link to ``peer`` (the other
        end answers). The end that commits the stage before later opens: its beacon is
        answered at once (the netsim holds a beacon until both ends have committed), so that
        end, the one the next stage waits for, knows the link two hops after its commit. In
        the chain rounds the backward pass ends on the left, so the left end opens; best
        leader's commits end at both ends of the chain, so the end further from its middle
        opens (the left one on a tie)."""
        return self.index == ROUNDS.rules(self.algorithm).opener(min(self.index, peer), self.n_agents)

    def _find_link(self, peer: int, stage: int) -> tuple[_Link | None, bool]:
        """Our link to ``peer`` for ``stage``, and whether it is one probed early (the stage
        has not begun here)."""
        st = self.st
        if st is not None and stage == st.stage and stage == self.stage:
            return st.links.get(peer), False
        if stage == self._early_stage and peer in self._early:
            return self._early[peer][0], True
        return None, False

    def _on_beacon(self, msg: Beacon, now: float) -> list[Output]:
        """A neighbour's beacon: it opens the link's handshake (we answer it) or it is the
        answer to ours (we acknowledge it)."""
        key = (msg.sender, msg.stage, msg.seq)
        if msg.stage < self.stage:
            self.counters["duplicate" if key in self._seen else "stale"] += 1
            return []
        if key in self._seen:
            self.counters["duplicate"] += 1  # a retransmitted copy: acknowledged at once
            return self._count_acks([Send(msg.sender, self._ack(msg))])
        self._seen.add(key)
        self._implied_ack(msg, now)
        link, early = self._find_link(msg.sender, msg.stage)
        if link is None and msg.stage == self._early_stage:
            link, early = _Link(msg.sender), True
            self._early[msg.sender] = (link, None)  # type: ignore[assignment]
        if link is None:  # a later stage: answered once it begins here
            if len(self._future) >= MAX_BUFFERED:
                self.counters["buffer_full"] += 1
                return []
            self.counters["held_future"] += 1
            self._future.append(msg)
            return []
        return self._heard_beacon(link, msg, now, early)

    def _heard_beacon(self, link: _Link, msg: Beacon, now: float, early: bool) -> list[Output]:
        self._learn(msg.sender, msg.stage, msg.contingency)
        if link.status == LINK_DOWN:
            # Decided without it: answering now could make the neighbour see the link up.
            self.counters["late_beacon"] += 1
            return []
        link.heard = True
        out: list[Output] = []
        if link.beacon_seq is None:
            # It opens the handshake: our beacon answers it, and so acknowledges it.
            send = self._beacon(msg.sender, msg.stage, answers=msg.seq)
            link.beacon_seq = send.message.seq
            if early:
                self._early[msg.sender] = (link, send)  # retransmitted once the stage begins
                self.counters["sent_beacon"] += 1
                out.append(send)
            else:
                out += self._send(send, now)
        else:
            if msg.answers == link.beacon_seq:
                self._beacon_acked(link, early)  # the answer to ours
            ack = Send(msg.sender, self._ack(msg))
            kinds = ROUNDS.rules(self.algorithm).beacon_acked_by(self.index, msg.sender, self.n_agents,
                                                                 msg.answers == link.beacon_seq)
            out += self._defer_ack(msg, ack, now, kinds) if kinds else self._count_acks([ack])
        if not early:
            self._resolve(link)
            out += self._maybe_start(now)
        return out

    def _beacon(self, peer: int, stage: int, answers: int = -1) -> Send:
        """Our beacon of ``stage`` to ``peer`` (answering its beacon ``answers``, or opening)."""
        header = self._header(peer)
        header["stage"] = stage
        return Send(peer, Beacon(**header, contingency=self.contingency, answers=answers))

    def _beacon_acked(self, link: _Link, early: bool) -> bool:
        """An answer or a planning message says our beacon on ``link`` arrived; False if we
        knew already."""
        if link.acked:
            return False
        link.acked = True
        self.counters["implied_ack"] += 1
        if not early and self.st is not None:
            self.st.outbox.pop(link.beacon_seq, None)  # type: ignore[arg-type]
        return True

    def _ack(self, msg: Message) -> Ack:
        return Ack(mission=self.mission, sender=self.index, recipient=msg.sender, stage=msg.stage,
                   seq=next(self._seq), acked_seq=msg.seq)

    def peer(self, index: int, alive: bool, now: float) -> list[Output]:
        """A chain neighbour's liveliness changed (its process died or came back)."""
        if index not in self._alive:
            return []
        self._alive[index] = alive
        st = self.st
        if alive or st is None or self.committed:
            return []
        link = st.links.get(index)
        if link is None:
            return []
        self.counters["peer_lost"] += 1
        if link.status is None:
            link.status = LINK_DOWN
            return self._maybe_start(now)
        # Lost in the middle of planning: what it agreed to is unknowable; fly the contingency.
        return self._commit_contingency(f"neighbour {index} lost mid-stage", now)

    def tick(self, now: float) -> list[Output]:
        """Timers: retransmissions, the probe time and the deadline."""
        self.counters["tick"] += 1
        st = self.st
        acks = self._due_acks(now) if self._deferred else []
        if st is None or now >= st.deadline and self.committed:
            return acks
        if now >= st.deadline:
            return acks + self._commit_contingency("deadline", now)
        out: list[Output] = acks
        if now >= st.probe_at and not self.committed:
            for link in st.links.values():
                if link.status is None:
                    link.status = LINK_DOWN
                    self.counters["link_down"] += 1
            out += self._maybe_start(now)
        for p in st.outbox.values():
            if p.next_at <= now:
                out.append(p.send)
                p.next_at = now + st.retransmit_s
                self.counters["retransmit"] += 1
        return out

    def next_wake(self) -> float | None:
        """When :meth:`tick` is next needed (runner time, seconds), or None if never: the
        earliest deferred Ack, retransmission before the deadline, probe time while a link is
        undecided, and the deadline while the stage is uncommitted. Derived from the state
        after every event, so a timer whose cause is gone (an acknowledged message, a decided
        link) never fires: the runner keeps a single timer armed at this time."""
        times = [due for due, _, _ in self._deferred.values()]
        st = self.st
        if st is not None:
            times += [p.next_at for p in st.outbox.values() if p.next_at < st.deadline]
            if not self.committed:
                times.append(st.deadline)
                if any(link.status is None for link in st.links.values()):
                    times.append(st.probe_at)
        return min(times, default=None)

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
        self.stage, self.committed, self.st, self.round = stage - 1, True, None, None
        self.position = np.asarray(position, dtype=np.float64).reshape(-1).copy()
        self.contingency = np.asarray(contingency, dtype=np.float64).copy()
        self._future = [m for m in self._future if m.stage >= stage]
        self._early, self._early_stage = {}, None
        self.synced = True
        self.counters["rejoined"] += 1
        return True

    # -- internals -----------------------------------------------------------------------

    def _header(self, recipient: int) -> dict:
        """Envelope of a message of ours to ``recipient`` this stage (next sequence number),
        as :meth:`RoundContext.header` makes it for the rounds."""
        return {"mission": self.mission, "sender": self.index, "recipient": recipient,
                "stage": self.stage, "seq": next(self._seq)}

    def _context(self, segment: Segment | None = None) -> RoundContext:
        seg = segment or Segment(first=True, last=True)
        return RoundContext(self.index, self.n_agents, self.stage, self.position, self.world, self.mission,
                            seg, attempt=self.attempt, seq=self._seq)

    def _send(self, send: Send, now: float) -> list[Output]:
        st = self.st
        self.counters[f"sent_{send.message.KIND}"] += 1
        if self._deferred:
            self._answered(send)
        if st is not None and send.message.KIND in RELIABLE:
            st.outbox[send.message.seq] = _Pending(send, now + st.retransmit_s)
        return [send]

    def _on_ack(self, msg: Ack, now: float) -> None:
        st = self.st
        if st is not None and self._early_stage is not None and msg.stage == self._early_stage:
            probe = self._early.get(msg.sender)
            if probe is None or probe[0].beacon_seq != msg.acked_seq or probe[0].acked:
                self.counters["duplicate_ack"] += 1
                return
            probe[0].acked = True  # not in the outbox: begin_stage retransmits it if unacked
            return
        if st is None or msg.stage != st.stage:
            self.counters["stale_ack"] += 1
            return
        if st.outbox.pop(msg.acked_seq, None) is None:
            self.counters["duplicate_ack"] += 1
        link = st.links.get(msg.sender)
        if link is not None and link.beacon_seq == msg.acked_seq:
            link.acked = True
            self._resolve(link)

    def _learn(self, peer: int, stage: int, path: np.ndarray) -> None:
        if np.shape(path) != self.contingency.shape or not np.isfinite(path).all():
            self.counters["bad_contingency"] += 1  # authentic but nonsensical: ignore it
            return
        known = self._known.get(peer)
        if known is None or stage >= known.stage:
            self._known[peer] = _Known(stage, np.asarray(path, dtype=np.float64))

    def _resolve(self, link: _Link) -> None:
        if link.status is None and link.heard and link.acked and link.alive:
            link.status = LINK_UP

    def _dispatch(self, msg: Message, now: float) -> list[Output]:
        st = self.st
        assert st is not None
        if msg.KIND in _CARRIES_CONTINGENCY and msg.contingency is not None:
            self._learn(msg.sender, msg.stage + 1, msg.contingency)
            if isinstance(msg, ContingencyUpdate):
                return []
        if isinstance(msg, Beacon):  # held for this stage
            link = st.links.get(msg.sender)
            return [] if link is None else self._heard_beacon(link, msg, now, early=False)
        if self.committed:
            self.counters["late"] += 1
            return []
        if self.round is None:
            st.held.append(msg)
            return []
        return self._deliver(msg, now)

    def _deliver(self, msg: Message, now: float) -> list[Output]:
        attempt = int(getattr(msg, "attempt", 0))
        if attempt < self.attempt:
            self.counters["stale_attempt"] += 1
            return []
        out: list[Output] = []
        if attempt > self.attempt:
            out += self._switch_to_fallback(now, start=False)
        if isinstance(msg, Restart):
            if self.round.ctx.segment.first:  # type: ignore[union-attr]
                out += self._apply(self.round.start(), now)  # type: ignore[union-attr]
            else:
                out += self._restart_upstream(now)
            return out
        out += self._apply(self.round.receive(msg), now)  # type: ignore[union-attr]
        return out

    def _segment(self) -> Segment:
        st = self.st
        assert st is not None
        left = st.links.get(self.index - 1)
        right = st.links.get(self.index + 1)
        first = left is None or left.status == LINK_DOWN
        last = right is None or right.status == LINK_DOWN
        fixed = None
        right_path = None
        if left is not None and left.status == LINK_DOWN:
            fixed = self.contingency  # head of a segment: fly the contingency
        if right is not None and right.status == LINK_DOWN and fixed is None:
            known = self._known.get(self.index + 1)
            if known is None:
                fixed = self.contingency  # nothing known to plan against: fly our own
            else:
                right_path = self.world.roll(known.path, self.stage - known.stage)
        return Segment(first=first, last=last, fixed=fixed, right_path=right_path)

    def _link_view(self, peer: int) -> int:
        st = self.st
        link = None if st is None else st.links.get(peer)
        if link is None:
            return LINK_NONE
        return LINK_UP if link.status == LINK_UP else LINK_DOWN

    def _maybe_start(self, now: float) -> list[Output]:
        st = self.st
        if st is None or self.committed or self.round is not None:
            return []
        if any(link.status is None for link in st.links.values()):
            return []
        seg = self._segment()
        if seg.first and seg.last and seg.fixed is not None:
            return self._commit(seg.fixed, True, "isolated: contingency")
        try:
            self.round = ROUNDS.make(self.algorithm, self._context(seg))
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
        self.attempt = 1
        self.counters["fallback"] += 1
        seg = self.round.ctx.segment  # type: ignore[union-attr]
        self.round = ROUNDS.make(self.algorithm, self._context(seg))
        return self._apply(self.round.start(), now) if start else []

    def _restart_upstream(self, now: float) -> list[Output]:
        return self._send(Send(self.index - 1, Restart(**self._header(self.index - 1), attempt=self.attempt)), now)

    def _apply(self, outputs: list, now: float) -> list[Output]:
        out: list[Output] = []
        for o in outputs:
            if isinstance(o, Send):
                if self.committed and o.recipient == self.index - 1 and o.message.KIND in ROUNDS.tells_left:
                    # The left neighbour learns what we fly next (for a link that goes down).
                    o = Send(o.recipient, dataclasses.replace(o.message, contingency=self.contingency))
                    self._told_left = True
                    self.counters[f"contingency_in_{o.message.KIND}"] += 1
                out += self._send(o, now)
            elif isinstance(o, Decide):
                out += self._commit(o.plan, False, o.detail)
            elif isinstance(o, Fallback):
                if self.attempt > 0:
                    continue  # the exact optimum failed too: the deadline flies the contingency
                first = self.round.ctx.segment.first  # type: ignore[union-attr]
                out += self._switch_to_fallback(now, start=first)
                if not first and o.relay:
                    out += self._restart_upstream(now)
        if self.committed and not self._told_left:
            out += self._tell_left(now)
        return out

    def _tell_left(self, now: float) -> list[Output]:
        """After committing: send the next stage's contingency to the left neighbour."""
        self._told_left = True
        st = self.st
        left = None if st is None else st.links.get(self.index - 1)
        if left is None or left.status != LINK_UP:
            return []
        msg = ContingencyUpdate(**self._header(self.index - 1), contingency=self.contingency)
        return self._send(Send(self.index - 1, msg), now)

    def _commit(self, plan: np.ndarray, contingency: bool, detail: str) -> list[Output]:
        if self.committed:
            return []
        plan = np.asarray(plan, dtype=np.float64)
        self.committed = True
        self.position = plan[0].copy()
        # Contingency for the next stage: the rest of this plan, then straight flight.
        self.contingency = self.world.roll(plan, 1)
        if contingency:
            self.counters["contingency"] += 1
        out: list[Output] = [Committed(self.stage, plan, contingency, detail, self.attempt,
                                       self._link_view(self.index - 1), self._link_view(self.index + 1))]
        return out + self._probe_next()

    def _probe_next(self) -> list[Output]:
        """Beacons of the next stage, sent on committing this one (see the module docstring).
        Not retransmitted before that stage starts: until the neighbour commits too the
        netsim holds them (their range is that of the next stage), so an early copy would
        only queue behind the first; :meth:`begin_stage` retransmits one not yet
        acknowledged."""
        if self.final or self.st is None:
            return []
        out: list[Output] = []
        self._early, self._early_stage = {}, self.stage + 1
        for peer, alive in self._alive.items():
            if alive and self._opens(peer):
                send = self._beacon(peer, self.stage + 1)
                self._early[peer] = (_Link(peer, beacon_seq=send.message.seq), send)
                self.counters["sent_beacon"] += 1
                self.counters["opened_link"] += 1
                out.append(send)
        return out

    def _commit_contingency(self, why: str, now: float) -> list[Output]:
        out = self._commit(self.contingency, True, f"contingency ({why})")
        if out and not self._told_left and self.st is not None:
            out += self._tell_left(now)
        return out
