"""What the netsim does with traffic, independent of how it arrives (sans-I/O).

:class:`NetsimCore` is shared by the relay process (:mod:`netsim.relay`, Zenoh callbacks) and
the in-memory network (:mod:`netsim.memory`, virtual time), so that both route, count and
reject identically: it peeks at radio headers and routes them through the
:class:`~netsim.linkmodel.LinkModel`, learns positions from stage starts, commits and
telemetry, holds next-stage messages until their stage's positions are known, applies live
fault commands and keeps the statistics.

With a :class:`~netsim.messages.Keyring`, every inbound message is first *screened*: its MAC
must verify under the key of the party its key expression names (agent *i* for
``radio/tx/<i>``, ``telemetry/<i>`` and ``control/commit/<i>``, the coordinator for stage
positions and fault commands), before any byte of it is decoded (:meth:`NetsimCore.screen`).
A radio message is then routed once per transmission (sender, stage, seq, copy, recipient):
a second one is a ``replay``, a sender's transmissions in one stage are bounded (``flood``), and each
delivery is re-signed with its recipient's delivery key (:meth:`NetsimCore.delivery`), the
only key an agent accepts on its inbox.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from enum import StrEnum
from typing import Any

import numpy as np

from .errors import FaultError, MessageError, NetsimError
from .faults import fault_from_dict
from .linkmodel import LinkModel
from .messages import (
    BROADCAST,
    COORDINATOR,
    Commit,
    FaultAction,
    FaultCommand,
    Keyring,
    Message,
    StagePositions,
    Telemetry,
    decode,
    peek_header,
    resign,
    verify,
)

__all__ = ["Inbound", "NetsimCore", "MAX_TRANSMISSIONS_PER_STAGE"]

#: Radio transmissions one sender may have routed in one stage (beyond: ``flood``). A
#: stage's protocol sends a few dozen per agent, retransmissions included.
MAX_TRANSMISSIONS_PER_STAGE = 4096

#: How many stages before the latest started a radio message may belong to (older: ``stale``).
_WINDOW_STAGES = 2


class Inbound(StrEnum):
    """What the netsim receives, by the key it arrives on."""

    RADIO = "radio"  # radio/tx/<i>
    TELEMETRY = "telemetry"  # telemetry/<i>
    COMMIT = "commit"  # control/commit/<i>
    STAGE = "stage"  # netsim/stage
    FAULT = "fault"  # netsim/fault


_FROM_AGENT = frozenset({Inbound.RADIO, Inbound.TELEMETRY, Inbound.COMMIT})


class NetsimCore:
    """What the netsim does with traffic, independent of how it arrives (sans-I/O).

    Used by the relay process and by the memory network, so that both route, count and reject
    identically. Times passed in are the caller's clock; mission time (for fault windows) counts
    from the first stage start (:meth:`on_stage`). A netsim started by hand serves mission after
    mission: each stage 0 after the first starts from the state of a fresh netsim.

    Positions come from three sources: each stage's start says where every UAV is (the
    coordinator's :class:`~netsim.messages.StagePositions`), an agent's commit says where it
    will be in the next stage as soon as it commits, for the early link probes (see
    :meth:`_early`), and telemetry where an agent is when it starts or rejoins.

    Parameters
    ----------
    mission : str
        Mission name; messages of other missions are rejected.
    link : LinkModel
        The radio.
    keys : Keyring, optional
        The netsim's keys; if given, traffic that does not verify under its sender's key is
        refused (reason ``"mac"``) and deliveries are re-signed for their recipients.
    """

    def __init__(self, mission: str, link: LinkModel, keys: Keyring | None = None) -> None:
        self.mission = mission
        self.keys = keys
        #: The ``seq`` of the running mission's stage positions (its coordinator's run), and
        #: those of the missions before it on this netsim.
        self.incarnation: int | None = None
        self._past: set[int] = set()
        self._start(link)

    @property
    def stats_key(self) -> bytes | None:
        """What the statistics reply is signed with (the coordinator's key)."""
        return None if self.keys is None else self.keys.coordinator_key()

    def _start(self, link: LinkModel) -> None:
        """Everything one mission's traffic changes, as before its first message."""
        self.link = link
        self.t0: float | None = None
        self.rejected: dict[str, int] = {}
        #: Refusals of :meth:`screen` (kept apart: the relay counts them outside its lock).
        self.screened: Counter[str] = Counter()
        #: MAC refusals by the agent the key expression named (a part with another key).
        self.refused_by_sender: Counter[int] = Counter()
        self.commands: list[dict[str, Any]] = []
        # Radio messages accepted for routing, by stage and kind (protocol accounting).
        self.kinds: dict[int, dict[str, int]] = {}
        #: Latest stage started (StagePositions seen), -1 before the first.
        self.stage_clock = -1
        # Messages of the next stage sent before an end's position for it is known (see
        # on_radio), and copies released since the caller last took them.
        self._held: list[tuple[int, int, int, bytes]] = []
        self._released: list[tuple[float, int, bytes]] = []
        # Transmissions routed, (seq, copy, recipient) by (sender, stage), for the latest stages.
        self._window: dict[tuple[int, int], set[tuple[int, int, int]]] = {}

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def mission_time(self, t: float) -> float:
        """Seconds since mission start (0 before the first StageStart)."""
        return 0.0 if self.t0 is None else max(0.0, t - self.t0)

    def screen(self, inbound: Inbound, tx: int | None, payload: bytes) -> str | None:
        """Why ``payload``, arriving on an ``inbound`` key (of agent ``tx`` for agents' keys),
        is refused before any of it is decoded; None if its MAC verifies (or without keys).

        Pure: reads only the keyring, so the relay calls it from any thread, outside its lock
        (a flood of forged bytes then never contends with routing or the statistics).
        Count a refusal with :meth:`count_screened`.
        """
        if self.keys is None:
            return None
        if inbound in _FROM_AGENT:
            if tx is None or not 0 <= tx < self.link.n_agents:
                return "sender_mismatch"
            key = self.keys.agent_key(tx)
        else:
            key = self.keys.coordinator_key()
        return None if verify(payload, key) else "mac"

    def count_screened(self, reason: str, inbound: Inbound, tx: int | None) -> None:
        """Count a refusal of :meth:`screen` (a MAC one also by the agent it claimed)."""
        self.screened[reason] += 1
        if reason == "mac" and inbound in _FROM_AGENT and tx is not None:
            self.refused_by_sender[tx] += 1

    def _screened(self, inbound: Inbound, tx: int | None, payload: bytes) -> bool:
        reason = self.screen(inbound, tx, payload)
        if reason is not None:
            self.count_screened(reason, inbound, tx)
        return reason is None

    def delivery(self, payload: bytes, dst: int) -> bytes:
        """``payload`` (routed to agent ``dst``) as delivered: re-signed with ``dst``'s
        delivery key."""
        return payload if self.keys is None else resign(payload, self.keys.delivery_key(dst))

    def on_radio(self, tx_sender: int, payload: bytes, t: float, *, screened: bool = False) -> list[tuple[float, int]]:
        """Route one message published on ``radio/tx/<tx_sender>`` at time ``t``
        (``screened``: :meth:`screen` passed it already).

        Returns
        -------
        list of (delay, dst)
            One entry per copy to deliver (extra delay in seconds, recipient agent); deliver
            :meth:`delivery` of the payload.
        """
        if not screened and not self._screened(Inbound.RADIO, tx_sender, payload):
            return []
        try:
            h = peek_header(payload)
        except MessageError as exc:
            self._reject(exc.reason)
            return []
        if h.mission != self.mission:
            self._reject("mission")
            return []
        n = self.link.n_agents
        if h.sender != tx_sender or not 0 <= tx_sender < n:
            self._reject("sender_mismatch")
            return []
        if h.recipient == BROADCAST:
            dsts = [d for d in range(n) if d != tx_sender]
        elif 0 <= h.recipient < n and h.recipient != tx_sender:
            dsts = [h.recipient]
        else:
            self._reject("recipient")
            return []
        if h.stage < self.stage_clock - _WINDOW_STAGES:
            self._reject("stale")
            return []
        routed = self._window.setdefault((h.sender, h.stage), set())
        transmission = (h.seq, h.copy, h.recipient)
        if transmission in routed:
            self._reject("replay")
            return []
        if len(routed) >= MAX_TRANSMISSIONS_PER_STAGE:
            self._reject("flood")
            return []
        routed.add(transmission)
        per = self.kinds.setdefault(h.stage, {})
        per[h.kind] = per.get(h.kind, 0) + len(dsts)
        now = self.mission_time(t)
        out = []
        for dst in dsts:
            if self._early(tx_sender, dst, h.stage) and len(self._held) < self.max_held:
                self._held.append((h.stage, tx_sender, dst, payload))
                continue
            for d in self.link.route(tx_sender, dst, h.stage, now, len(payload)).delays:
                out.append((d, dst))
        return out

    @property
    def max_held(self) -> int:
        """Early messages held at most (beyond, they are routed at once)."""
        return 8 * self.link.n_agents + 256

    def _early(self, src: int, dst: int, stage: int) -> bool:
        """Whether a message of ``stage`` must wait: it belongs to a stage not started yet,
        and an end's position for that stage is not known yet.

        Agents probe the next stage's links as soon as they commit (see
        :mod:`agent.protocol`), when a neighbour may not have committed, so its position
        for that stage is still unknown. The radio range of a message is that of *its*
        stage, so it waits for the position (the neighbour's commit) or the stage's
        start (which brings every position), whichever comes first.

        The netsim may see a stage start later than the agents see theirs (the router hands
        it samples of different links in no causal order), so a message up to *two* stages
        beyond the latest start it has seen is such a message too: agents run stage k on its
        start and probe k + 1 on committing it, possibly before the netsim has seen k start.
        Anything further ahead is no agent's and is routed at once.

        Before the first stage start, only a message between ends of which one has no position
        at all waits (agents that started before this netsim: their first telemetry went to
        nobody, and stage 0's start brings their positions).
        """
        if not self.stage_clock < stage <= self.stage_clock + 2:
            return False
        a, b = self.link.latest_stage(src), self.link.latest_stage(dst)
        if self.stage_clock < 0:
            return a is None or b is None
        return a is None or b is None or a < stage or b < stage

    def _dimensions(self) -> set[int]:
        """Lengths of the positions known (one, once any is: a mismatch is refused)."""
        return {len(p) for i in range(self.link.n_agents) if (p := self.link.position(i)) is not None}

    def _release(self, t: float) -> None:
        if not self._held:
            return
        now = self.mission_time(t)
        keep = []
        for entry in self._held:
            stage, src, dst, payload = entry
            if self._early(src, dst, stage):
                keep.append(entry)
                continue
            for d in self.link.route(src, dst, stage, now, len(payload)).delays:
                self._released.append((d, dst, payload))
        self._held = keep

    def take_released(self) -> list[tuple[float, int, bytes]]:
        """Copies of held messages that became routable, as ``(delay, dst, payload)``:
        call after :meth:`on_telemetry` and :meth:`on_stage` and deliver them."""
        out, self._released = self._released, []
        return out

    def _decoded(self, inbound: Inbound, tx: int | None, payload: bytes, screened: bool) -> Message | None:
        """``payload`` screened (unless ``screened``) and decoded, or None (counted)."""
        if not screened and not self._screened(inbound, tx, payload):
            return None
        try:
            return decode(payload)
        except MessageError as exc:
            self._reject(exc.reason)
            return None

    def on_telemetry(self, tx_agent: int, payload: bytes, t: float = 0.0, *,
                     screened: bool = False) -> Telemetry | None:
        """Record the position in a telemetry message from ``telemetry/<tx_agent>`` (at
        time ``t``); held messages it makes routable go to :meth:`take_released`."""
        return self._learn_position(tx_agent, payload, t, Telemetry, Inbound.TELEMETRY,
                                    lambda msg: (msg.position, msg.stage), screened)

    def on_commit(self, tx_agent: int, payload: bytes, t: float = 0.0, *,
                  screened: bool = False) -> Commit | None:
        """Learn from agent ``tx_agent``'s :class:`~netsim.messages.Commit` (on
        ``control/commit/<tx_agent>``, at time ``t``) where it will be in the next stage: row 0
        of the plan. An agent's commit is its telemetry (one message instead of two on the
        stage's critical path); held messages it makes routable go to :meth:`take_released`."""
        return self._learn_position(tx_agent, payload, t, Commit, Inbound.COMMIT,
                                    lambda msg: (msg.plan[0], msg.stage + 1), screened)

    def _learn_position(self, tx_agent: int, payload: bytes, t: float, kind: type, inbound: Inbound,
                        where: Callable[[Any], tuple[np.ndarray, int]], screened: bool) -> Any:
        """Record the position ``where(msg)`` says (position, stage) of a ``kind`` message that
        agent ``tx_agent`` sent in this mission, and release what it makes routable; refusals
        count as ``inbound`` (``<inbound>_dimension`` for a position of another dimension)."""
        reason = str(inbound)
        msg = self._decoded(inbound, tx_agent, payload, screened)
        if msg is None:
            return None
        if not isinstance(msg, kind) or msg.mission != self.mission \
                or msg.sender != tx_agent or not 0 <= tx_agent < self.link.n_agents:
            self._reject(reason)
            return None
        position, stage = where(msg)
        dims = self._dimensions()
        if dims and position.shape[0] not in dims:
            self._reject(f"{reason}_dimension")
            return None
        try:
            self.link.set_position(tx_agent, position, stage)
        except NetsimError:
            self._reject(reason)
            return None
        self._release(t)
        return msg

    def on_stage(self, payload: bytes, t: float, *, screened: bool = False) -> StagePositions | None:
        """A stage starts (the coordinator's :class:`StagePositions` on ``netsim/stage``, at
        time ``t``): record every UAV's position for it, start the mission clock, and release
        the held messages of the stage (see :meth:`take_released`).

        Stages only go forward within one coordinator's run (its positions' ``seq``); a stage
        0 of a run not seen before starts a new mission, and anything else is ``stale_stage``
        (a replay)."""
        msg = self._decoded(Inbound.STAGE, None, payload, screened)
        if msg is None:
            return None
        n = self.link.n_agents
        if not isinstance(msg, StagePositions) or msg.mission != self.mission or msg.sender != COORDINATOR \
                or msg.positions.shape[0] != n:
            self._reject("stage_positions")
            return None
        dims = self._dimensions()
        if dims and msg.positions.shape[1] not in dims:
            self._reject("stage_positions")
            return None
        if self.t0 is not None:
            if msg.seq != self.incarnation:
                if msg.stage != 0 or msg.seq in self._past:
                    self._reject("stale_stage")  # another run's, or a replay of one's
                    return None
                # Another mission on this netsim (parts started by hand): report it as a fresh
                # netsim would, not on top of the one before.
                if self.incarnation is not None:
                    self._past.add(self.incarnation)
                self._start(self.link.fresh())
            elif msg.stage <= self.stage_clock:
                self._reject("stale_stage")  # a replay: stages only go forward
                return None
        self.incarnation = msg.seq
        for i in range(n):
            self.link.set_position(i, msg.positions[i], msg.stage)
        if self.t0 is None:
            self.t0 = t
        self.link.tick(msg.stage, self.mission_time(t))
        self.stage_clock = max(self.stage_clock, msg.stage)
        oldest = self.stage_clock - _WINDOW_STAGES
        self._window = {k: v for k, v in self._window.items() if k[1] >= oldest}
        self._release(t)  # the stage has begun: route with its positions
        return msg

    def on_fault(self, payload: bytes, t: float, *, screened: bool = False) -> str | None:
        """Apply a live :class:`FaultCommand`; returns an error text if it was refused."""
        err = None
        try:
            if not screened and not self._screened(Inbound.FAULT, None, payload):
                raise MessageError("missing or invalid mac", "mac")
            msg = decode(payload)
            if not isinstance(msg, FaultCommand) or msg.mission != self.mission:
                raise MessageError("not a fault command of this mission")
            now = self.mission_time(t)
            # The caller learns from the log (signed with the statistics) what the command met:
            # the stage the radio had got to (a window starting there has already begun), and
            # how many faults a clear ended (none: no fault of that name was in force).
            entry: dict[str, Any] = {"action": msg.action, "argument": msg.argument, "time": now,
                                     "routed_stage": self.link.routed_stage}
            if msg.action == FaultAction.ADD:
                try:
                    spec = json.loads(msg.argument)
                except ValueError as exc:
                    raise FaultError(f"fault command: not JSON: {exc}") from exc
                fault = fault_from_dict(spec, "fault", self.link.n_agents)
                self.link.add_fault(fault, now=now)
            else:
                entry["cleared"] = self.link.clear_faults(msg.argument, now=now)
            self.commands.append(entry)
        except (MessageError, FaultError, NetsimError) as exc:
            err = str(exc)
            self._reject("fault_command")
            self.commands.append({"error": err, "time": self.mission_time(t)})
        return err

    def refused(self) -> Counter[str]:
        """Every refusal so far, by reason (screened ones included)."""
        out = Counter(self.rejected)
        # A copy first (one C call, so atomic under the GIL): the relay's callbacks count
        # screened refusals without the lock a statistics query takes.
        out.update(dict(self.screened))
        return out

    def stats(self) -> dict[str, Any]:
        """The link model's statistics plus ``mission``, ``rejected`` and ``commands``."""
        s = self.link.stats()
        s["mission"] = self.mission
        s["rejected"] = dict(sorted(self.refused().items()))
        s["refused_by_sender"] = {str(i): n for i, n in sorted(dict(self.refused_by_sender).items())}
        s["commands"] = list(self.commands)
        totals: dict[str, int] = {}
        for per in self.kinds.values():
            for kind, n in per.items():
                totals[kind] = totals.get(kind, 0) + n
        s["kinds"] = {"totals": dict(sorted(totals.items())),
                      "per_stage": {str(k): dict(sorted(v.items())) for k, v in sorted(self.kinds.items())}}
        s["authenticated"] = self.keys is not None
        return s
