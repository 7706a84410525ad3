"""The thin runner that binds an :class:`~agent.protocol.AgentProtocol` to a transport.

It is the only agent code that encodes, decodes and touches a
:class:`~netsim.transport.Transport`; the same runner serves the in-memory network and
Zenoh. Inbound (serial, on the transport's thread):

* ``stage``: :class:`StageStart` begins a stage (``deadline_s`` is the stage's budget in
  seconds from its receipt, so no clock needs to agree across machines);
  :class:`Rejoin` (to a restarted agent) restores its UAV's state; :class:`Shutdown`
  ends the run.
* ``radio``: a neighbour's message, decoded and validated (with the mission key when
  one is set); anything malformed, forged or of the wrong kind is dropped and counted in
  :attr:`AgentRunner.rejected` — it never reaches the protocol and never raises.

Outbound: radio messages to the netsim, and on commit a :class:`Commit`, which the
coordinator records and the netsim reads as telemetry (row 0 of the plan: the position in
the next stage, for that stage's links). A :class:`Telemetry` goes out only on start and on
rejoin.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Callable

import numpy as np

from netsim.errors import MessageError, TransportError
from netsim.messages import (
    COORDINATOR,
    MAX_SEQ,
    Commit,
    Hello,
    Keyring,
    Message,
    Rejoin,
    Shutdown,
    StageStart,
    Telemetry,
    decode,
    encode,
)
from netsim.transport import Timer, Transport

from .protocol import AgentProtocol, Committed
from .recording import AgentRecorder
from .reliability import RELIABLE
from .rounds import Send

__all__ = ["AgentRunner", "RADIO_KINDS"]

#: Protocol counters of refused input (reported with each commit, under ``rejected``).
REJECTING_PROTOCOL_COUNTERS = ("not_neighbour", "wrong_mission", "buffer_full", "bad_contingency", "bad_rejoin")
#: Protocol housekeeping that is normal on a lossy radio (reported apart: retransmitted
#: copies, acks of what was already acknowledged, a stage that moved on).
HOUSEKEEPING_COUNTERS = ("duplicate", "stale", "stale_ack", "duplicate_ack", "stale_stage_start", "stale_attempt",
                         "retransmit", "held_future", "late", "late_beacon")
REPORTED_PROTOCOL_COUNTERS = REJECTING_PROTOCOL_COUNTERS + HOUSEKEEPING_COUNTERS

#: Stages from here on are refused: the stage after them must still be encodable.
MAX_STAGE = MAX_SEQ - 1

#: Kinds an agent accepts on its radio inbox: the reliable ones and their acks.
RADIO_KINDS = RELIABLE | {"ack"}


class AgentRunner:
    """Drive one protocol from one transport.

    Parameters
    ----------
    protocol : AgentProtocol
    keys : Keyring, optional
        This agent's keys; when set, everything it sends is signed with its own key, and it
        accepts on the radio only what the netsim delivered to it (its delivery key) and on
        the stage channel only what the coordinator signed (the control key).
    on_commit : callable, optional
        Called with each :class:`~agent.protocol.Committed` (for tests and logs).
    pid : int, optional
        The incarnation id announced in Hello (default: this process's pid; an in-memory
        team gives each simulated process its own).
    recorder : AgentRecorder, optional
        Records what this agent knows (``--record-agents``); the protocol never sees it.

    Attributes
    ----------
    rejected : Counter
        Inbound messages refused, by reason.
    done : bool
        True once a Shutdown arrived.
    """

    def __init__(
        self,
        protocol: AgentProtocol,
        keys: Keyring | None = None,
        on_commit: Callable[[Committed], None] | None = None,
        pid: int | None = None,
        recorder: AgentRecorder | None = None,
    ) -> None:
        self.protocol = protocol
        self.recorder = recorder
        # Identifies this incarnation of the agent in Hello (the OS pid of its process).
        self.pid = os.getpid() if pid is None else int(pid)
        self.keys = keys
        # What this agent signs with, and what each inbound channel must verify under.
        self._sign = None if keys is None else keys.agent_key(protocol.index)
        self._accept = {} if keys is None else {"radio": keys.delivery_key(protocol.index),
                                                "stage": keys.control_key()}
        self.on_commit = on_commit
        self.transport: Transport | None = None
        self.rejected: Counter[str] = Counter()
        self.done = False
        self.shutdown_reason = ""
        # The one armed timer, at the protocol's next_wake() (see _arm).
        self._timer: Timer | None = None
        self._wake_at: float | None = None

    def rejection_summary(self) -> str:
        """What this agent refused so far (runner and protocol counters), as compact JSON."""
        counts = dict(self.rejected)
        for reason in REPORTED_PROTOCOL_COUNTERS:
            if self.protocol.counters.get(reason):
                counts[f"protocol:{reason}"] = self.protocol.counters[reason]
        text = json.dumps(counts, separators=(",", ":"), sort_keys=True)
        return text if len(text) <= 2048 else "{}"

    def bind(self, transport: Transport) -> None:
        """Attach the transport (built with :meth:`handle` as its handler)."""
        self.transport = transport

    def hello(self) -> None:
        """Announce this agent to the coordinator (with its position as telemetry)."""
        p = self.protocol
        self._publish("hello", Hello(mission=p.mission, sender=p.index, recipient=COORDINATOR, pid=self.pid,
                                     synced=p.synced))
        # The position belongs to the next stage once the current one is committed.
        stage = max(0, p.stage + 1 if p.committed else p.stage)
        self._publish("telemetry", Telemetry(mission=p.mission, sender=p.index, stage=stage, position=p.position))

    # -- inbound -----------------------------------------------------------------------

    def handle(self, channel: str, payload: bytes) -> None:
        """Transport handler: one inbound message."""
        if self.done or self.transport is None:
            return
        try:
            if self.keys is not None and channel not in self._accept:
                raise MessageError(f"nothing is accepted on {channel!r}", "channel")
            msg = decode(payload, self._accept.get(channel))
        except MessageError as exc:
            self.rejected[exc.reason or "malformed"] += 1
            return
        now = self.transport.now()
        if msg.mission != self.protocol.mission:
            self.rejected["mission"] += 1
            return
        if channel == "stage":
            if isinstance(msg, (StageStart, Rejoin)) and msg.stage >= MAX_STAGE:
                self.rejected["stage_out_of_range"] += 1  # no next stage could be numbered
            elif isinstance(msg, StageStart) and msg.sender == COORDINATOR:
                self.protocol.algorithm = msg.algorithm
                was_synced = self.protocol.synced
                if self.recorder is not None:
                    self.recorder.stage_began(self.protocol)
                self._emit(self._guarded(self.protocol.begin_stage, msg.stage, now, msg.deadline_s, msg.final),
                           now)
                if was_synced and not self.protocol.synced:
                    self.hello()  # it missed stages: ask the coordinator where its UAV is
            elif isinstance(msg, Rejoin) and msg.sender == COORDINATOR:
                p = self.protocol
                if msg.recipient == p.index and p.rejoin(msg.stage, msg.position, msg.contingency):
                    # Tell the netsim where this UAV is, for the radio range of this stage.
                    self._publish("telemetry", Telemetry(mission=p.mission, sender=p.index, stage=msg.stage,
                                                         position=p.position))
            elif isinstance(msg, Shutdown) and msg.sender == COORDINATOR:
                self.done = True
                self.shutdown_reason = msg.reason
            else:
                self.rejected["control_kind"] += 1
            return
        if channel == "radio":
            if msg.KIND not in RADIO_KINDS:
                self.rejected["radio_kind"] += 1
                return
            if self.recorder is not None:
                self.recorder.message_in(self.protocol.stage)
            self._emit(self._guarded(self.protocol.receive, msg, now), now)
            return
        self.rejected["channel"] += 1

    def lose_sync(self) -> None:
        """The team went out of reach: forget the UAV's state until the coordinator's Rejoin."""
        if self.transport is not None and not self.done:
            now = self.transport.now()
            self._emit(self._guarded(self.protocol.lose_sync, now), now)

    def peer(self, role: str, ident: int, alive: bool) -> None:
        """Transport peer handler: a neighbour's liveliness changed."""
        if role == "agent" and self.transport is not None and not self.done:
            now = self.transport.now()
            self._emit(self._guarded(self.protocol.peer, ident, alive, now), now)

    def _guarded(self, call, *args):  # noqa: ANN001, ANN202 - protocol entry points
        """Run a protocol entry point; input that is authentic but inconsistent with this
        agent's state must not crash the UAV (it is counted instead)."""
        try:
            return call(*args)
        except (ValueError, IndexError) as exc:
            self.rejected["inconsistent"] += 1
            self.protocol.counters[f"inconsistent:{type(exc).__name__}"] += 1
            return []

    def _tick(self) -> None:
        self._timer, self._wake_at = None, None
        if self.transport is not None and not self.done:
            now = self.transport.now()
            self._emit(self._guarded(self.protocol.tick, now), now)

    def _publish_commit(self, o: Committed) -> None:
        p = self.protocol
        self._publish(
            "commit",
            Commit(
                mission=p.mission, sender=p.index, recipient=COORDINATOR, stage=o.stage,
                plan=np.asarray(o.plan, dtype=np.float64), contingency=o.contingency,
                detail=o.detail[:256], left_link=o.left_link, right_link=o.right_link,
                attempt=o.attempt, rejected=self.rejection_summary(),
            ),
        )
        if self.on_commit is not None:
            self.on_commit(o)
        if self.recorder is not None:
            self.recorder.committed(self.protocol, o)

    def _arm(self) -> None:
        """Keep one timer, at the protocol's next wake time: a timer per request would wake
        the process for every acknowledged message's retransmission time too."""
        at = self.protocol.next_wake()
        if at == self._wake_at:
            return
        if self._timer is not None:
            self._timer.cancel()
        self._timer, self._wake_at = None, at
        if at is not None and self.transport is not None:
            self._timer = self.transport.call_later(max(0.0, at - self.transport.now()), self._tick)

    # -- outbound ----------------------------------------------------------------------

    def _publish(self, channel: str, msg: Message) -> None:
        assert self.transport is not None
        try:
            self.transport.publish(channel, encode(msg, self._sign))
        except (MessageError, TransportError):
            self.rejected["publish_failed"] += 1

    @staticmethod
    def _urgency(o: object) -> int:
        """Planning messages first (a neighbour waits on them); then the next stage's
        beacons (the handshake with a neighbour that has committed is a round trip that the
        next stage may wait on: the netsim routes them once our commit says where we will
        be), the commit itself (the coordinator's stage ends with the last); acks last."""
        if isinstance(o, Send):
            kind = o.message.KIND
            return 4 if kind == "ack" else 1 if kind == "beacon" else 0
        return 2

    def _emit(self, outputs: list, now: float) -> None:
        assert self.transport is not None
        commits = False
        for o in sorted(outputs, key=self._urgency):
            if isinstance(o, Send):
                try:
                    self.transport.send_radio(o.recipient, encode(o.message, self._sign))
                except (TransportError, MessageError):
                    self.rejected["send_failed"] += 1
                else:
                    if self.recorder is not None:
                        self.recorder.message_out(self.protocol.stage)
            elif isinstance(o, Committed):
                # The netsim reads our next position from it too: our next-stage beacons and
                # our neighbours' wait there for it (the next stage's start would tell it, later).
                self._publish_commit(o)
                commits = True
        if commits:
            self.protocol.prepare_next()  # after the commit's messages: off the critical path
        if not self.done:
            self._arm()
