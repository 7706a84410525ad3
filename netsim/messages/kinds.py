"""The message kinds: the envelope all share, the kind registry, and each kind's fields.

Every message is a frozen dataclass, validated when it is built and when it is decoded: the
envelope, each field by its :mod:`~netsim.messages.schema` spec, then the kind's cross-field
checks. Adding a kind takes a few lines::

    @register
    @dataclass(frozen=True, kw_only=True, eq=False)
    class Ping(Message):
        KIND: ClassVar[str] = "ping"
        nonce: int = spec(Int())

``WIRE_VERSION`` stands for this set of kinds and fields: it changes whenever they do, and a
receiver refuses every other version.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import StrEnum
from typing import Any, ClassVar, NamedTuple

import numpy as np

from ..errors import MessageError, NetsimError
from ..keys import validate_mission
from .schema import MAX_SEQ, Array, Bool, Float, Int, Spec, Str, spec

__all__ = [
    "WIRE_VERSION",
    "MAX_AGENT",
    "COORDINATOR",
    "NETSIM",
    "BROADCAST",
    "HEADER_FIELDS",
    "HEADER_SPECS",
    "PROTOCOL_ALGORITHMS",
    "Header",
    "check_mission",
    "Message",
    "MESSAGE_KINDS",
    "register",
    "StageStart",
    "StagePositions",
    "Telemetry",
    "Commit",
    "ChainForward",
    "ChainBackward",
    "LeaderSweep",
    "LeaderSums",
    "Restart",
    "Beacon",
    "ContingencyUpdate",
    "Rejoin",
    "Ack",
    "Hello",
    "Shutdown",
    "FaultAction",
    "FaultCommand",
]

WIRE_VERSION = 7
MAX_AGENT = 4095

# Addresses besides agent indices (>= 0).
COORDINATOR = -1
NETSIM = -2
BROADCAST = -3

HEADER_FIELDS = ("mission", "sender", "recipient", "stage", "seq", "copy")


class Header(NamedTuple):
    """The envelope of a message, readable without decoding the body
    (:func:`~netsim.messages.codec.peek_header`).

    A NamedTuple rather than a frozen dataclass: it is built for every routed message, and
    tuple construction is several times cheaper.
    """

    version: int
    kind: str
    mission: str
    sender: int
    recipient: int
    stage: int
    seq: int
    copy: int
    mac: bytes | None = None


HEADER_SPECS: dict[str, Spec] = {
    "sender": Int(lo=NETSIM, hi=MAX_AGENT),
    "recipient": Int(lo=BROADCAST, hi=MAX_AGENT),
    "stage": Int(lo=0, hi=MAX_SEQ),
    "seq": Int(lo=0, hi=MAX_SEQ),
    "copy": Int(lo=0, hi=MAX_SEQ),
}


def check_mission(value: object) -> str:
    """``value`` if it is a valid mission name; else a MessageError naming the field."""
    try:
        return validate_mission(value)
    except NetsimError as exc:
        raise MessageError(f"mission: {exc}") from exc


@dataclass(frozen=True, kw_only=True, eq=False)
class Message:
    """Base of every wire message: the envelope fields shared by all kinds.

    Parameters
    ----------
    mission : str
        Mission name (key-expression safe, at most 64 characters).
    sender : int
        Agent index (>= 0), or ``COORDINATOR`` (-1) or ``NETSIM`` (-2).
    recipient : int
        Agent index, ``COORDINATOR``, ``NETSIM`` or ``BROADCAST`` (-3, the default).
    stage : int
        Stage the message belongs to (>= 0).
    seq : int
        Sender's sequence number (>= 0); with (sender, stage) it identifies duplicates.
    copy : int
        Which transmission of the message this is: 0 the first, k its k-th retransmission.
        With (sender, stage, seq) it identifies one transmission, which the netsim routes
        once (a second one is a replay).
    """

    KIND: ClassVar[str] = ""
    _BODY: ClassVar[tuple[tuple[str, Spec], ...]] = ()

    mission: str
    sender: int
    recipient: int = BROADCAST
    stage: int = 0
    seq: int = 0
    copy: int = 0

    def __post_init__(self) -> None:
        if not self.KIND or MESSAGE_KINDS.get(self.KIND) is not type(self):
            raise MessageError(f"{type(self).__name__} is not a registered message kind", "kind")
        set_ = object.__setattr__
        set_(self, "mission", check_mission(self.mission))
        for name, s in HEADER_SPECS.items():
            set_(self, name, s.coerce(getattr(self, name), name))
        dims: dict[str, int] = {}
        for name, s in self._BODY:
            value = s.coerce(getattr(self, name), name)
            if isinstance(s, Array):
                s.check_dims(value, name, dims)
            set_(self, name, value)
        self._check()

    def _check(self) -> None:
        """Cross-field checks of a kind (override); raise MessageError."""

    @classmethod
    def _from_checked(cls, values: dict[str, Any]) -> Message:
        """Build from values each already validated by its spec (what the codec's decode has):
        only the cross-field checks run, not every field's validation a second time (that
        would be a third of a decode)."""
        msg = object.__new__(cls)
        set_ = object.__setattr__
        for name, value in values.items():
            set_(msg, name, value)
        dims: dict[str, int] = {}
        for name, s in cls._BODY:
            if isinstance(s, Array):
                s.check_dims(values[name], name, dims)
        msg._check()
        return msg

    @property
    def header(self) -> Header:
        """The envelope of this message (``mac`` is None: signing is a property of bytes)."""
        return Header(WIRE_VERSION, self.KIND, self.mission, self.sender, self.recipient,
                      self.stage, self.seq, self.copy)

    def retransmission(self) -> Message:
        """This message as its next transmission (``copy`` one higher), fields unchanged."""
        out = object.__new__(type(self))
        out.__dict__.update(self.__dict__)
        object.__setattr__(out, "copy", self.copy + 1)
        return out

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                        and a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]  # arrays are not hashable


MESSAGE_KINDS: dict[str, type[Message]] = {}


def register(cls: type[Message]) -> type[Message]:
    """Class decorator adding a message kind to the registry (``cls.KIND`` must be unique)."""
    kind = cls.__dict__.get("KIND")
    if not isinstance(kind, str) or not kind or kind in MESSAGE_KINDS:
        raise TypeError(f"{cls.__name__}: KIND must be a new non-empty string, got {kind!r}")
    body = []
    for f in fields(cls):
        if f.name in HEADER_FIELDS:
            continue
        s = f.metadata.get("spec")
        if not isinstance(s, Spec):
            raise TypeError(f"{cls.__name__}.{f.name}: declare body fields with spec(...)")
        body.append((f.name, s))
    cls._BODY = tuple(body)
    MESSAGE_KINDS[kind] = cls
    return cls


_PATH = Array("f", shapes=((None, None),), optional=True)  # (L', D) contingency path
_POINT = Array("n", shapes=((None,),), optional=True)
_ATTEMPT = Int(lo=0, hi=1)  # 0: the requested algorithm; 1: the exact-optimum fallback
PROTOCOL_ALGORITHMS = ("optimal", "best-leader", "best-paths")  # StageStart.algorithm


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class StageStart(Message):
    """Coordinator -> agents: begin stage ``stage`` with ``algorithm``; commit within
    ``deadline_s`` seconds of receiving this (a budget, so no clocks need to agree)."""

    KIND: ClassVar[str] = "stage_start"
    deadline_s: float = spec(Float(lo=0.0))
    # The protocol of this stage: every agent runs what the coordinator names.
    algorithm: str = spec(Str(16, choices=PROTOCOL_ALGORITHMS), "optimal")
    # No stage follows: on committing, agents do not probe the next stage's links.
    final: bool = spec(Bool(), False)


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class StagePositions(Message):
    """Coordinator -> netsim only: where every UAV is at the start of ``stage``, row ``n`` for
    agent ``n`` (shape ``(N, D)``), sent just before the stage's :class:`StageStart`.

    It is the netsim's stage clock. Telemetry alone cannot be: the router hands the netsim
    samples of different links in no causal order, so an agent's telemetry can arrive after
    the StageStart its commit triggered. Agents never receive it (they know only their own
    position)."""

    KIND: ClassVar[str] = "stage_positions"
    positions: np.ndarray = spec(Array("f", shapes=((None, None),), nonempty=True))


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Telemetry(Message):
    """Agent -> netsim and coordinator: true position ``(D,)`` after the last executed step."""

    KIND: ClassVar[str] = "telemetry"
    position: np.ndarray = spec(Array("f", shapes=((None,),), nonempty=True))


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Commit(Message):
    """Agent -> coordinator: plan ``(L, D)`` committed for ``stage`` (row 0 = next position)."""

    KIND: ClassVar[str] = "commit"
    plan: np.ndarray = spec(Array("f", shapes=((None, None),), nonempty=True))
    contingency: bool = spec(Bool())
    detail: str = spec(Str(256), "")
    # The agent's view of its links this stage: -1 no neighbour, 0 down, 1 up.
    left_link: int = spec(Int(lo=-1, hi=1), -1)
    right_link: int = spec(Int(lo=-1, hi=1), -1)
    attempt: int = spec(_ATTEMPT, 0)
    # Cumulative counts of input this agent refused, by reason (compact JSON object).
    rejected: str = spec(Str(2048), "")


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class ChainForward(Message):
    """Agent n -> n+1, forward pass of the chain DP.

    ``origin`` (D,) describes an implicit lattice enumeration, ``samples`` (K, S) or (K, S, 2)
    the candidate paths explicitly (at least one of the two is given); ``endpoints`` (K,) or
    (K, D) and ``values`` (K,) (mu, may be -inf for infeasible) are per candidate.
    """

    KIND: ClassVar[str] = "chain_forward"
    origin: np.ndarray | None = spec(_POINT, None)
    samples: np.ndarray | None = spec(
        Array("n", shapes=(("K", None), ("K", None, 2)), optional=True), None)
    endpoints: np.ndarray | None = spec(
        Array("n", shapes=(("K",), ("K", None)), optional=True), None)
    values: np.ndarray = spec(Array("f", shapes=(("K",),), allow_inf=True))
    contingency: np.ndarray | None = spec(_PATH, None)
    attempt: int = spec(_ATTEMPT, 0)

    def _check(self) -> None:
        if self.origin is None and self.samples is None:
            raise MessageError("chain_forward: one of origin, samples is required")


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class ChainBackward(Message):
    """Agent n+1 -> n, backward pass of the chain DP: the index of n's chosen candidate."""

    KIND: ClassVar[str] = "chain_backward"
    choice: int = spec(Int(lo=0))
    contingency: np.ndarray | None = spec(_PATH, None)
    attempt: int = spec(_ATTEMPT, 0)


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class LeaderSweep(Message):
    """One hop of the concurrent best-leader waves, ``direction`` +1 (rightward) or -1."""

    KIND: ClassVar[str] = "leader_sweep"
    direction: int = spec(Int(lo=-1, hi=1, choices=(-1, 1)))
    origin: np.ndarray = spec(Array("n", shapes=((None,),), nonempty=True))
    leaders: np.ndarray = spec(Array("i", shapes=(("B",),), lo=0, hi=MAX_AGENT))
    paths: np.ndarray = spec(Array("n", shapes=(("B", None), ("B", None, 2))))
    sums: np.ndarray = spec(Array("f", shapes=(("B",),), allow_inf=True))
    contingency: np.ndarray | None = spec(_PATH, None)
    attempt: int = spec(_ATTEMPT, 0)


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class LeaderSums(Message):
    """The completed sums of one sweep of best leader, relayed along the segment.

    ``direction`` -1: from the segment's last agent leftwards, the sums of the rightward
    sweep (each wave's leader and the vehicles to its right); +1: from the first agent
    rightwards, the leftward sweep's sums (the vehicles to a leader's left). ``sums`` has
    one entry per agent of the team, ``-inf`` for a wave that died or did not run. A leftward
    relay sent after its sender committed carries the ``contingency`` it flies next (as a
    :class:`ChainBackward` does), which spares a :class:`ContingencyUpdate`.
    """

    KIND: ClassVar[str] = "leader_sums"
    direction: int = spec(Int(lo=-1, hi=1, choices=(-1, 1)))
    sums: np.ndarray = spec(Array("f", shapes=((None,),), nonempty=True, allow_inf=True))
    attempt: int = spec(_ATTEMPT, 0)
    contingency: np.ndarray | None = spec(_PATH, None)


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Restart(Message):
    """Agent n -> n-1: a heuristic found no feasible plan; replan the stage with ``attempt``
    (1 = the exact optimum), relayed hop by hop to agent 0, which starts it."""

    KIND: ClassVar[str] = "restart"
    attempt: int = spec(_ATTEMPT, 1)


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Beacon(Message):
    """Agent -> neighbour: link sensing for ``stage``, and the contingency ``(L, D)`` the
    sender flies if the stage fails. One end of a link opens the handshake (``answers = -1``)
    as soon as it has committed the stage before (or at the start of ``stage``); the other
    answers with its own beacon, ``answers`` = the opener's ``seq``, which acknowledges it.
    The answer is acknowledged with an :class:`Ack` or by the opener's first planning message."""

    KIND: ClassVar[str] = "beacon"
    contingency: np.ndarray = spec(Array("f", shapes=((None, None),), nonempty=True))
    answers: int = spec(Int(lo=-1, hi=MAX_SEQ), -1)


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class ContingencyUpdate(Message):
    """Agent n -> n-1 after committing ``stage``: the contingency ``(L, D)`` it flies from
    stage + 1 on if that stage fails (the left neighbour plans against it across a link
    that goes down). Chain rounds carry it in :class:`ChainBackward` instead."""

    KIND: ClassVar[str] = "contingency_update"
    contingency: np.ndarray = spec(Array("f", shapes=((None, None),), nonempty=True))


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Rejoin(Message):
    """Coordinator -> a restarted agent: where its UAV is at ``stage`` and the contingency
    ``(L, D)`` its autopilot flies in that stage; the agent plans again from the next."""

    KIND: ClassVar[str] = "rejoin"
    position: np.ndarray = spec(Array("f", shapes=((None,),), nonempty=True))
    contingency: np.ndarray = spec(Array("f", shapes=((None, None),), nonempty=True))


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Ack(Message):
    """Acknowledges the sender's message ``acked_seq`` (same stage)."""

    KIND: ClassVar[str] = "ack"
    acked_seq: int = spec(Int(lo=0, hi=MAX_SEQ))


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Hello(Message):
    """Agent -> coordinator on start, and whenever it sees the coordinator (again).

    ``synced`` false: this agent does not know its UAV's state (a restarted process, or one
    that lost its session or missed stages); the coordinator answers with a :class:`Rejoin`."""

    KIND: ClassVar[str] = "hello"
    pid: int = spec(Int(lo=1, hi=2**31 - 1))
    synced: bool = spec(Bool(), True)


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Shutdown(Message):
    """Coordinator -> everyone: stop."""

    KIND: ClassVar[str] = "shutdown"
    reason: str = spec(Str(256), "")


class FaultAction(StrEnum):
    """What a :class:`FaultCommand` asks of the netsim."""

    ADD = "add"  # start the fault in ``argument``
    CLEAR = "clear"  # end the faults named ``argument`` (every fault for "")


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class FaultCommand(Message):
    """Live fault injection, published on ``netsim/fault``.

    ``action="add"``: ``argument`` is one fault as a JSON object with the keys of a ``[[fault]]``
    table of the schedule file (see :mod:`netsim.faults`); without a window it starts now.
    ``action="clear"``: ``argument`` is the ``name`` of faults to end now (empty: end all).
    What the netsim did with each command (applied, how many faults it cleared, or why it refused
    it) is in the ``commands`` log of its signed statistics.
    """

    KIND: ClassVar[str] = "fault_command"
    action: str = spec(Str(8, choices=tuple(a.value for a in FaultAction)))
    argument: str = spec(Str(4096), "")
