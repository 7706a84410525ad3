"""Reliability of one agent's radio: the outbox, duplicate filtering and acknowledgements.

Beacons and planning messages (:data:`RELIABLE`) are retransmitted every
``retransmit_fraction`` of the stage budget until acknowledged or the stage ends; the
receiver processes one copy (duplicates are dropped by sender, stage and sequence number)
and acknowledges with an :class:`~netsim.messages.Ack`, except where the protocol's next
message already says it arrived: then that message is the acknowledgement (*implied*), and
the outbox drops what it acknowledges on receipt. The answering beacon acknowledges the
opening one (:mod:`agent.links`); a neighbour's next-stage beacon, which says it committed,
acknowledges what it committed on; for planning messages the rounds declare which answers
which (:class:`~agent.rounds.Round`: :attr:`~agent.rounds.Round.answers`,
:meth:`~agent.rounds.Round.acknowledged_by`), and this layer knows no algorithm.

An answer can be a round trip to the segment's end away, longer than the sender's
retransmission interval in a long chain or a slow stage: if it has not gone out within half
that interval the Ack is sent after all (*deferred*, from the protocol's tick). A
retransmitted copy is acknowledged explicitly at once, and so is a message whose answer is
not declared, or that its recipient commits on without probing the next stage at once.
A message of a later stage, held until that stage starts, is acknowledged as if it had come
after the start: by the answer its round declares (or deferred), else at once.
"""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import dataclass

from netsim.messages import Ack, Beacon, ContingencyUpdate, Message, Restart

from .algorithms import ROUNDS, RoundTable
from .rounds import Send

__all__ = ["RELIABLE", "Pending", "Reliability"]

#: Message kinds that are acknowledged and retransmitted.
RELIABLE = frozenset({Beacon.KIND, Restart.KIND, ContingencyUpdate.KIND}) | ROUNDS.kinds


@dataclass
class Pending:
    """A reliable message of ours awaiting its acknowledgement, next sent at ``next_at``."""

    send: Send
    next_at: float


class Reliability:
    """The outbox, duplicate filter and acknowledgements of one agent.

    Parameters
    ----------
    mission : str
    index : int
        This agent, the sender of everything here.
    n_agents : int
    counters : Counter
        Shared with the protocol (``sent_<kind>``, ``retransmit``, ``duplicate`` ...).
    rounds : RoundTable
        Whose declarations say which planning message acknowledges which.

    Attributes
    ----------
    seq : iterator of int
        Sequence numbers of every message this agent sends (the rounds' too).
    outbox : dict of int to Pending, or None
        Unacknowledged messages of the current stage by sequence number; None while no
        stage is under way.
    """

    def __init__(self, *, mission: str, index: int, n_agents: int, counters: Counter[str],
                 rounds: RoundTable = ROUNDS) -> None:
        self.mission = mission
        self.index = index
        self.n_agents = n_agents
        self.counters = counters
        self.rounds = rounds
        self.seq = itertools.count()
        self.outbox: dict[int, Pending] | None = None
        self.stage: int | None = None
        self.deadline = float("inf")
        self.retransmit_s = 0.0
        self._seen: set[tuple[int, int, int]] = set()
        # Acks deferred because an answer should say it (see defer): (peer, stage, seq) ->
        # (due time, the Ack to send then, the kinds of our answer that make it needless).
        self._deferred: dict[tuple[int, int, int], tuple[float, Send, tuple[str, ...]]] = {}
        self._ack_delay_s: float | None = None

    def header(self, recipient: int, stage: int) -> dict:
        """Envelope of a message of ours to ``recipient`` for ``stage`` (next sequence number),
        as :meth:`~agent.rounds.RoundContext.header` makes it for the rounds."""
        return {"mission": self.mission, "sender": self.index, "recipient": recipient, "stage": stage,
                "seq": next(self.seq)}

    # -- stages ----------------------------------------------------------------------------

    def begin_stage(self, stage: int, deadline: float, retransmit_s: float) -> None:
        """A new, empty outbox for ``stage``; forget what no message of it can refer to."""
        self.outbox, self.stage = {}, stage
        self.deadline, self.retransmit_s = deadline, retransmit_s
        self._ack_delay_s = 0.5 * retransmit_s
        self._deferred = {k: v for k, v in self._deferred.items() if k[1] >= stage - 1}
        self._seen = {k for k in self._seen if k[1] >= stage}

    def end_stage(self) -> None:
        """No stage under way (a rejoin): nothing of ours is retransmitted any more."""
        self.outbox, self.stage = None, None

    # -- outbound --------------------------------------------------------------------------

    def send(self, send: Send, now: float) -> list[Send]:
        """``send`` goes out now: counted, acks it makes needless dropped, and kept for
        retransmission if reliable (while a stage is under way)."""
        self.counters[f"sent_{send.message.KIND}"] += 1
        if self._deferred:
            self._answered(send)
        if self.outbox is not None and send.message.KIND in RELIABLE:
            self.track(send, now)
        return [send]

    def track(self, send: Send, now: float) -> None:
        """Retransmit ``send`` (already out) from a retransmission interval after ``now``."""
        assert self.outbox is not None
        self.outbox[send.message.seq] = Pending(send, now + self.retransmit_s)

    def forget(self, seq: int) -> None:
        """Our message ``seq`` is acknowledged by implication: stop retransmitting it."""
        if self.outbox is not None:
            self.outbox.pop(seq, None)

    def retransmit(self, now: float) -> list[Send]:
        """Every unacknowledged message whose retransmission is due."""
        out: list[Send] = []
        for p in (self.outbox or {}).values():
            if p.next_at <= now:
                # Each transmission is a new copy: the netsim routes a (seq, copy) once.
                p.send = Send(p.send.recipient, p.send.message.retransmission())
                out.append(p.send)
                p.next_at = now + self.retransmit_s
                self.counters["retransmit"] += 1
        return out

    def wake_times(self) -> list[float]:
        """When this layer next needs a tick: deferred Acks, and retransmissions before the
        stage's deadline."""
        times = [due for due, _, _ in self._deferred.values()]
        if self.outbox is not None:
            times += [p.next_at for p in self.outbox.values() if p.next_at < self.deadline]
        return times

    # -- inbound ---------------------------------------------------------------------------

    def fresh(self, msg: Message, stage: int) -> bool:
        """Whether ``msg`` is a first copy of no earlier stage than ``stage`` (then it is
        remembered); duplicates and stale messages are counted."""
        key = (msg.sender, msg.stage, msg.seq)
        if key in self._seen:
            self.counters["duplicate"] += 1
            return False
        if msg.stage < stage:
            self.counters["stale"] += 1
            return False
        self._seen.add(key)
        return True

    def ack(self, msg: Message) -> Send:
        """Our Ack of ``msg`` (takes a sequence number; not yet counted: see :meth:`acks`)."""
        ack = Ack(mission=self.mission, sender=self.index, recipient=msg.sender, stage=msg.stage,
                  seq=next(self.seq), acked_seq=msg.seq)
        return Send(msg.sender, ack)

    def acks(self, out: list[Send]) -> list[Send]:
        """``out``, Acks going out now (counted)."""
        self.counters["sent_ack"] += len(out)
        return out

    def defer(self, msg: Message, ack: Send, now: float, answers: tuple[str, ...]) -> list[Send]:
        """Leave the Ack of ``msg`` to our answer (a message of one of the kinds ``answers``,
        same stage, to its sender), unless that is not sent within half the sender's
        retransmission interval: then the Ack goes after all (:meth:`due_acks`). An answer
        can be a whole round trip to the segment's end away (a long chain, a slow stage);
        without the bound its sender would retransmit meanwhile."""
        if self._ack_delay_s is None:
            return self.acks([ack])  # no stage yet: no interval known
        self._deferred[(msg.sender, msg.stage, msg.seq)] = (now + self._ack_delay_s, ack, answers)
        return []

    def due_acks(self, now: float) -> list[Send]:
        """Deferred Acks whose answer has not come in time."""
        if not self._deferred:
            return []
        out: list[Send] = []
        for key, (due, ack, _) in list(self._deferred.items()):
            if due <= now:
                del self._deferred[key]
                out.append(ack)
                self.counters["deferred_ack"] += 1
        return self.acks(out)

    def ack_held(self, msg: Message, ack: list[Send], now: float) -> list[Send]:
        """``ack`` (an Ack of ``msg``, or nothing) for ``msg`` held for a later stage: our
        answer will acknowledge it once that stage starts here, if its round declares one."""
        answers = self.rounds.answered_by(msg, self.index, self.n_agents)
        if ack and answers:
            return self.defer(msg, ack[0], now, answers)
        return self.acks(ack)

    def ack_handled(self, msg: Message, ack: list[Send], result: list, now: float) -> list[Send]:
        """``ack`` (an Ack of ``msg``, or nothing) for a first copy of this stage, whose
        handling produced ``result``: needless if ``result`` answers it, deferred if an
        answer is declared, else sent."""
        answers = self.rounds.answered_by(msg, self.index, self.n_agents)
        if ack and self._acked_by(msg, result):
            ack = []  # the answer acknowledges it
        elif ack and answers:
            return self.defer(msg, ack[0], now, answers)
        return self.acks(ack)

    def acked(self, msg: Ack) -> bool:
        """An Ack of one of our messages of the current stage (False, counted, if of none)."""
        if self.outbox is None or msg.stage != self.stage:
            self.counters["stale_ack"] += 1
            return False
        if self.outbox.pop(msg.acked_seq, None) is None:
            self.counters["duplicate_ack"] += 1
        return True

    def implied_by(self, msg: Message) -> None:
        """Drop from the outbox what ``msg`` acknowledges: a neighbour's beacon what it
        committed on in the stage before, a planning message what its round declares."""
        if self.outbox is None:
            return
        attempt: int | None
        if isinstance(msg, Beacon):  # the neighbour committed: it has what it committed on
            kinds, stage, attempt = tuple(self.rounds.commits_recipient), msg.stage - 1, None
        else:
            kinds = self.rounds.acknowledged_by(msg, self.index, self.n_agents)
            if not kinds:
                return
            stage, attempt = msg.stage, getattr(msg, "attempt", 0)
        for seq, p in list(self.outbox.items()):
            m = p.send.message
            if p.send.recipient == msg.sender and m.KIND in kinds and m.stage == stage \
                    and (attempt is None or getattr(m, "attempt", 0) == attempt):
                del self.outbox[seq]
                self.counters["implied_ack"] += 1

    def _acked_by(self, msg: Message, result: list) -> bool:
        """Whether the outputs of handling ``msg`` (a first copy, of this stage) already
        answer it: a message its round declares the answer, or for a message its recipient
        commits on the next stage's beacon to its sender."""
        if msg.KIND in self.rounds.commits_recipient:
            return any(isinstance(o, Send) and o.recipient == msg.sender and o.message.KIND == Beacon.KIND
                       and o.message.stage == msg.stage + 1 for o in result)
        answers = self.rounds.answered_by(msg, self.index, self.n_agents)
        return bool(answers) and any(isinstance(o, Send) and o.recipient == msg.sender
                                     and o.message.KIND in answers for o in result)

    def _answered(self, send: Send) -> None:
        """``send`` is going out: acks it makes needless are dropped."""
        kind, stage = send.message.KIND, send.message.stage
        for key, (_, _, answers) in list(self._deferred.items()):
            if key[0] == send.recipient and key[1] == stage and kind in answers:
                del self._deferred[key]
                self.counters["implied_ack_sent"] += 1
