"""Wire messages: the one module that defines what travels between processes.

Every message is a frozen dataclass validated on construction and on decode. On the wire it is
one msgpack array (``WIRE_VERSION = 5``; 2 replaced ``leader_decision`` by ``leader_sums``, 3 added
``final`` to ``stage_start``, 4 added ``stage_positions``, 5 added ``answers`` to ``beacon`` and
``contingency`` to ``leader_sums``)::

    [version, kind, mission, sender, recipient, stage, seq, body, mac]

``body`` is a map ``field name -> value`` holding exactly the kind's fields; numpy arrays travel
as ``{"dtype": "<f8", "shape": [..], "data": b".."}`` (dtypes: ``<i2 <i4 <i8 <f8 |b1``). ``mac``
is nil, or a 32-byte HMAC-SHA256 over the *canonical encoding*, i.e. the same bytes with ``mac``
nil. Because ``mac`` is the last element, signing replaces the final ``0xc0`` (nil) by
``0xc4 0x20 <32 bytes>`` and verification needs no re-encoding (see :func:`sign`, :func:`verify`).

Adding a kind takes a few lines::

    @register
    @dataclass(frozen=True, kw_only=True, eq=False)
    class Ping(Message):
        KIND: ClassVar[str] = "ping"
        nonce: int = spec(Int())

:func:`decode` only ever returns a valid message or raises :class:`~netsim.errors.MessageError`
(with a ``reason`` used for rejection counters).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar, Mapping, NamedTuple

import msgpack
import numpy as np

from .errors import MessageError, NetsimError
from .keys import validate_mission

__all__ = [
    "WIRE_VERSION",
    "PROTOCOL_ALGORITHMS",
    "MAX_MESSAGE_BYTES",
    "MAX_ARRAY_ELEMENTS",
    "Spec",
    "Int",
    "Float",
    "Bool",
    "Str",
    "Array",
    "MAX_AGENT",
    "MAC_BYTES",
    "seal_stats",
    "open_stats",
    "COORDINATOR",
    "NETSIM",
    "BROADCAST",
    "HEADER_FIELDS",
    "Header",
    "Message",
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
    "FaultCommand",
    "MESSAGE_KINDS",
    "register",
    "spec",
    "encode",
    "decode",
    "peek_header",
    "sign",
    "verify",
    "load_key",
]

WIRE_VERSION = 5
MAX_MESSAGE_BYTES = 4 * 1024 * 1024
MAX_AGENT = 4095
MAX_SEQ = 2**63 - 1
MAC_BYTES = 32

COORDINATOR = -1
NETSIM = -2
BROADCAST = -3

HEADER_FIELDS = ("mission", "sender", "recipient", "stage", "seq")

_NIL = b"\xc0"
_BIN8_32 = b"\xc4\x20"  # msgpack bin8 header of a 32-byte string: how a mac is always encoded

# Bounded allocations for hostile input: every container and string in a valid message is small;
# only bin (array data) may be large, and the whole message is capped anyway.
_UNPACK_LIMITS = dict(
    max_str_len=16384,
    max_bin_len=MAX_MESSAGE_BYTES,
    max_array_len=64,
    max_map_len=32,
    max_ext_len=0,
)


# --- field specifications -------------------------------------------------------------------

MAX_ARRAY_ELEMENTS = 1 << 19
MAX_ARRAY_NDIM = 3

# Little-endian only, so the bytes mean the same on every host.
_WIRE_DTYPES: dict[str, np.dtype] = {
    s: np.dtype(s) for s in ("<i2", "<i4", "<i8", "<f8", "|b1")
}
_INT_DTYPES = {np.dtype("<i2"), np.dtype("<i4"), np.dtype("<i8")}
_F8 = np.dtype("<f8")
_I8 = np.dtype("<i8")


class Spec:
    """How one field is validated (:meth:`coerce`) and carried (:meth:`to_wire`,
    :meth:`from_wire`). Every method raises :class:`MessageError` on invalid input."""

    def coerce(self, value: Any, name: str) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def to_wire(self, value: Any) -> Any:
        return value

    def from_wire(self, obj: Any, name: str) -> Any:
        return self.coerce(obj, name)


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


@dataclass(frozen=True)
class Int(Spec):
    """An integer in ``[lo, hi]`` (optionally one of ``choices``); bools are rejected."""

    lo: int = 0
    hi: int = MAX_SEQ
    choices: tuple[int, ...] | None = None

    def coerce(self, value: Any, name: str) -> int:
        if not _is_int(value):
            raise MessageError(f"{name}: expected an int, got {type(value).__name__}")
        v = int(value)
        if not self.lo <= v <= self.hi or (self.choices is not None and v not in self.choices):
            allowed = self.choices if self.choices is not None else f"[{self.lo}, {self.hi}]"
            raise MessageError(f"{name}: {v} is not in {allowed}")
        return v


@dataclass(frozen=True)
class Float(Spec):
    """A float in ``[lo, hi]``; NaN always rejected, infinities unless ``allow_inf``."""

    lo: float = -np.inf
    hi: float = np.inf
    allow_inf: bool = False

    def coerce(self, value: Any, name: str) -> float:
        if not (_is_int(value) or isinstance(value, (float, np.floating))):
            raise MessageError(f"{name}: expected a float, got {type(value).__name__}")
        v = float(value)
        if v != v or (not self.allow_inf and v in (np.inf, -np.inf)):
            raise MessageError(f"{name}: {v} is not finite")
        if not self.lo <= v <= self.hi:
            raise MessageError(f"{name}: {v} is not in [{self.lo}, {self.hi}]")
        return v


@dataclass(frozen=True)
class Bool(Spec):
    """A bool (not an int)."""

    def coerce(self, value: Any, name: str) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            raise MessageError(f"{name}: expected a bool, got {type(value).__name__}")
        return bool(value)


@dataclass(frozen=True)
class Str(Spec):
    """A UTF-8 encodable string of at most ``max_len`` characters (optionally a choice)."""

    max_len: int = 256
    choices: tuple[str, ...] | None = None

    def coerce(self, value: Any, name: str) -> str:
        if not isinstance(value, str):
            raise MessageError(f"{name}: expected a str, got {type(value).__name__}")
        if len(value) > self.max_len:
            raise MessageError(f"{name}: longer than {self.max_len} characters")
        if self.choices is not None and value not in self.choices:
            raise MessageError(f"{name}: {value!r} is not one of {self.choices}")
        try:
            value.encode("utf-8")
        except UnicodeEncodeError as exc:
            raise MessageError(f"{name}: not encodable as UTF-8") from exc
        return value


@dataclass(frozen=True)
class Array(Spec):
    """A numpy array field.

    Parameters
    ----------
    kinds : {"f", "i", "n", "b"}
        float64 only; int16/32/64; numeric (int or float64); bool.
    shapes : tuple of shape patterns
        Allowed shapes, at most one per ndim. A dimension is an int (fixed), None (free) or a
        name: equal names must have equal sizes across the fields of one message.
    optional : bool
        Whether None is allowed.
    nonempty : bool
        Whether the array must have at least one element.
    allow_inf : bool
        Whether float infinities are allowed (NaN never is).
    lo, hi : float, optional
        Bounds on every element.
    """

    kinds: str
    shapes: tuple[tuple[str | int | None, ...], ...]
    optional: bool = False
    nonempty: bool = False
    allow_inf: bool = False
    lo: float | None = None
    hi: float | None = None

    def _target(self, dtype: np.dtype, name: str) -> np.dtype:
        k = dtype.kind
        if k == "b" and self.kinds == "b":
            return np.dtype("|b1")
        if k in "iu" and self.kinds in "in":
            le = dtype.newbyteorder("<")
            if le in _INT_DTYPES:
                return le
            if np.can_cast(dtype, _I8):
                return _I8
        if (k in "iu" and self.kinds == "f") or (k == "f" and self.kinds in "fn"):
            return _F8
        raise MessageError(f"{name}: dtype {dtype} not allowed (kinds {self.kinds!r})")

    def coerce(self, value: Any, name: str) -> np.ndarray | None:
        if value is None:
            if self.optional:
                return None
            raise MessageError(f"{name}: required array is None")
        try:
            arr = value if isinstance(value, np.ndarray) else np.asarray(value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise MessageError(f"{name}: not an array: {exc}") from exc
        target = self._target(arr.dtype, name)
        # Arrays are immutable like the message: copy unless already read-only and canonical
        # (the decode path builds read-only views over the received bytes; no second copy).
        if arr.dtype != target or arr.flags.writeable or not arr.flags.c_contiguous:
            try:
                arr = np.array(arr, dtype=target, order="C", copy=True)
            except (TypeError, ValueError, OverflowError) as exc:
                raise MessageError(f"{name}: cannot convert to {target}: {exc}") from exc
            arr.flags.writeable = False
        self._pattern(arr, name)
        if arr.size > MAX_ARRAY_ELEMENTS:
            raise MessageError(f"{name}: more than {MAX_ARRAY_ELEMENTS} elements")
        if self.nonempty and arr.size == 0:
            raise MessageError(f"{name}: must not be empty")
        if arr.size:
            if target.kind == "f" and not np.isfinite(arr).all():
                if not self.allow_inf or np.isnan(arr).any():
                    raise MessageError(f"{name}: contains NaN or infinity")
            if self.lo is not None and arr.min() < self.lo:
                raise MessageError(f"{name}: element below {self.lo}")
            if self.hi is not None and arr.max() > self.hi:
                raise MessageError(f"{name}: element above {self.hi}")
        return arr

    def _pattern(self, arr: np.ndarray, name: str) -> tuple[str | int | None, ...]:
        for pat in self.shapes:
            if len(pat) == arr.ndim:
                for sym, size in zip(pat, arr.shape):
                    if isinstance(sym, int) and size != sym:
                        raise MessageError(f"{name}: shape {arr.shape} does not match {pat}")
                return pat
        raise MessageError(f"{name}: shape {arr.shape} is not one of {self.shapes}")

    def check_dims(self, arr: np.ndarray | None, name: str, dims: dict[str, int]) -> None:
        """Check named dimensions of ``arr`` against (and record them in) ``dims``."""
        if arr is None:
            return
        for sym, size in zip(self._pattern(arr, name), arr.shape):
            if isinstance(sym, str):
                if dims.setdefault(sym, size) != size:
                    raise MessageError(f"{name}: dimension {sym}={size} does not match "
                                       f"{sym}={dims[sym]} of another field")

    def to_wire(self, value: np.ndarray | None) -> Any:
        if value is None:
            return None
        return {"dtype": value.dtype.str, "shape": list(value.shape), "data": value.tobytes()}

    def from_wire(self, obj: Any, name: str) -> np.ndarray | None:
        if obj is None:
            return self.coerce(None, name)
        if not isinstance(obj, dict) or set(obj) != {"dtype", "shape", "data"}:
            raise MessageError(f"{name}: expected a map with dtype, shape, data", "malformed")
        dtype = _WIRE_DTYPES.get(obj["dtype"]) if isinstance(obj["dtype"], str) else None
        shape, data = obj["shape"], obj["data"]
        if dtype is None:
            raise MessageError(f"{name}: dtype {obj['dtype']!r} not allowed")
        if (not isinstance(shape, list) or not 1 <= len(shape) <= MAX_ARRAY_NDIM
                or not all(type(d) is int and 0 <= d <= MAX_ARRAY_ELEMENTS for d in shape)):
            raise MessageError(f"{name}: invalid shape {shape!r}", "malformed")
        count = 1
        for d in shape:
            count *= d
        if count > MAX_ARRAY_ELEMENTS:
            raise MessageError(f"{name}: more than {MAX_ARRAY_ELEMENTS} elements")
        if not isinstance(data, bytes) or len(data) != count * dtype.itemsize:
            raise MessageError(f"{name}: data size does not match shape {shape} of {dtype}")
        if dtype.kind == "b" and data.translate(None, b"\x00\x01"):
            raise MessageError(f"{name}: bool data other than 0/1")
        if count == 0:
            arr = np.empty(shape, dtype)
            arr.flags.writeable = False
        else:
            arr = np.frombuffer(data, dtype).reshape(shape)  # read-only view
        return self.coerce(arr, name)


def spec(s: Spec, default: Any = MISSING) -> Any:
    """Declare a message body field validated by ``s`` (used as a dataclass field default)."""
    if default is MISSING:
        return field(metadata={"spec": s})
    return field(default=default, metadata={"spec": s})


class Header(NamedTuple):
    """The envelope of a message, readable without decoding the body (:func:`peek_header`).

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
    mac: bytes | None = None


_HEADER_SPECS: dict[str, Spec] = {
    "sender": Int(lo=NETSIM, hi=MAX_AGENT),
    "recipient": Int(lo=BROADCAST, hi=MAX_AGENT),
    "stage": Int(lo=0, hi=MAX_SEQ),
    "seq": Int(lo=0, hi=MAX_SEQ),
}


def _check_mission(value: object) -> str:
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
    """

    KIND: ClassVar[str] = ""
    _BODY: ClassVar[tuple[tuple[str, Spec], ...]] = ()

    mission: str
    sender: int
    recipient: int = BROADCAST
    stage: int = 0
    seq: int = 0

    def __post_init__(self) -> None:
        if not self.KIND or MESSAGE_KINDS.get(self.KIND) is not type(self):
            raise MessageError(f"{type(self).__name__} is not a registered message kind", "kind")
        set_ = object.__setattr__
        set_(self, "mission", _check_mission(self.mission))
        for name, s in _HEADER_SPECS.items():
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
        """Build from values each already validated by its spec (what :func:`decode` has):
        only the cross-field checks run, not every field's validation a second time (it was
        a third of a decode)."""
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
                      self.stage, self.seq)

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


# --- concrete kinds -------------------------------------------------------------------------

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
    """Agent -> coordinator on start."""

    KIND: ClassVar[str] = "hello"
    pid: int = spec(Int(lo=1, hi=2**31 - 1))


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class Shutdown(Message):
    """Coordinator -> everyone: stop."""

    KIND: ClassVar[str] = "shutdown"
    reason: str = spec(Str(256), "")


@register
@dataclass(frozen=True, kw_only=True, eq=False)
class FaultCommand(Message):
    """Live fault injection, published on ``netsim/fault``.

    ``action="add"``: ``argument`` is one fault as a JSON object with the keys of a ``[[fault]]``
    table of the schedule file (see :mod:`netsim.faults`); without a window it starts now.
    ``action="clear"``: ``argument`` is the ``name`` of faults to end now (empty: end all).
    """

    KIND: ClassVar[str] = "fault_command"
    action: str = spec(Str(8, choices=("add", "clear")))
    argument: str = spec(Str(4096), "")


# --- encoding -------------------------------------------------------------------------------


def encode(msg: Message, key: bytes | None = None) -> bytes:
    """Encode ``msg`` to wire bytes, signed with ``key`` if given.

    Raises
    ------
    MessageError
        If ``msg`` is not a registered message or its encoding exceeds ``MAX_MESSAGE_BYTES``.
    """
    if not isinstance(msg, Message) or MESSAGE_KINDS.get(msg.KIND) is not type(msg):
        raise MessageError(f"not a registered message: {type(msg).__name__}", "kind")
    body = {name: s.to_wire(getattr(msg, name)) for name, s in msg._BODY}
    data = msgpack.packb(
        [WIRE_VERSION, msg.KIND, msg.mission, msg.sender, msg.recipient, msg.stage, msg.seq,
         body, None],
        use_bin_type=True,
    )
    if len(data) + (len(_BIN8_32) + MAC_BYTES - 1 if key is not None else 0) > MAX_MESSAGE_BYTES:
        raise MessageError(f"{msg.KIND}: encoding of {len(data)} bytes exceeds "
                           f"MAX_MESSAGE_BYTES={MAX_MESSAGE_BYTES}", "oversize")
    if key is None:
        return data
    if not isinstance(key, (bytes, bytearray)) or not key:
        raise MessageError("sign: key must be non-empty bytes")
    # What sign() does, knowing the mac is nil: no need to unpack what was just packed.
    return data[:-1] + _BIN8_32 + _mac(bytes(key), data)


def _check_size(data: object) -> bytes:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(f"expected bytes, got {type(data).__name__}", "malformed")
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError(f"message of {len(data)} bytes exceeds MAX_MESSAGE_BYTES", "oversize")
    return bytes(data)


_HEADER_RANGES = tuple((name, s.lo, s.hi) for name, s in _HEADER_SPECS.items())  # type: ignore


def _header_from(items: list[Any]) -> Header:
    # Hot path of the relay (every radio message): plain type/range checks, no Spec machinery.
    version, kind, mission = items[0], items[1], items[2]
    if type(version) is not int:
        raise MessageError("version: expected an int", "malformed")
    if version != WIRE_VERSION:
        raise MessageError(f"wire version {version} is not {WIRE_VERSION}", "version")
    if type(kind) is not str or kind not in MESSAGE_KINDS:
        raise MessageError(f"unknown message kind {kind!r}", "kind")
    mission = _check_mission(mission)
    for i, (name, lo, hi) in enumerate(_HEADER_RANGES):
        v = items[3 + i]
        if type(v) is not int or not lo <= v <= hi:
            raise MessageError(f"{name}: {v!r} is not an int in [{lo}, {hi}]")
    mac = items[8]
    if mac is not None and not (type(mac) is bytes and len(mac) == MAC_BYTES):
        raise MessageError("mac: expected nil or 32 bytes", "malformed")
    return Header(version, kind, mission, items[3], items[4], items[5], items[6], mac)


def _unpack(data: bytes) -> list[Any]:
    try:
        items = msgpack.unpackb(data, raw=False, use_list=True, strict_map_key=True,
                                **_UNPACK_LIMITS)
    except Exception as exc:  # msgpack raises a zoo of types on hostile input
        raise MessageError(f"not a msgpack message: {type(exc).__name__}: {exc}",
                           "malformed") from exc
    if type(items) is not list or len(items) != 9:
        raise MessageError("expected a 9-element msgpack array", "malformed")
    return items


def decode(data: bytes, key: bytes | None = None) -> Message:
    """Decode and validate wire bytes.

    Parameters
    ----------
    data : bytes
        One encoded message.
    key : bytes, optional
        If given, the message must carry a valid MAC under this key.

    Returns
    -------
    Message
        A valid message of a registered kind.

    Raises
    ------
    MessageError
        For anything else (its ``reason`` says why).
    """
    data = _check_size(data)
    if key is not None and not verify(data, key):
        raise MessageError("missing or invalid mac", "mac")
    items = _unpack(data)
    header = _header_from(items)
    cls = MESSAGE_KINDS[header.kind]
    body = items[7]
    if not isinstance(body, dict):
        raise MessageError(f"{header.kind}: body must be a map", "malformed")
    names = [name for name, _ in cls._BODY]
    if set(body) != set(names):
        raise MessageError(f"{header.kind}: body fields {sorted(map(str, body))} "
                           f"are not {sorted(names)}", "malformed")
    # from_wire validates each value as construction would (the header: _header_from).
    values = {"mission": header.mission, "sender": header.sender, "recipient": header.recipient,
              "stage": header.stage, "seq": header.seq}
    values.update((name, s.from_wire(body[name], name)) for name, s in cls._BODY)
    try:
        return cls._from_checked(values)
    except MessageError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise MessageError(f"{header.kind}: {exc}") from exc


def peek_header(data: bytes) -> Header:
    """Read and validate only the envelope of ``data``; the body is not validated.

    Cheap (a few microseconds): array data stays raw bytes and no dataclass is built, which
    is what the relay needs to route and count every radio message.

    Raises
    ------
    MessageError
        If the envelope is malformed, of a wrong version or an unknown kind.
    """
    return _header_from(_unpack(_check_size(data)))


def _mac(key: bytes, canonical: bytes) -> bytes:
    return hmac.new(key, canonical, hashlib.sha256).digest()


def sign(msg_bytes: bytes, key: bytes) -> bytes:
    """Return ``msg_bytes`` (an :func:`encode` output, signed or not) signed with ``key``.

    The MAC is HMAC-SHA256 over the canonical encoding (the bytes with ``mac`` nil).

    Raises
    ------
    MessageError
        If ``msg_bytes`` does not end like an encoding of this module, or the key is empty.
    """
    if not isinstance(key, (bytes, bytearray)) or not key:
        raise MessageError("sign: key must be non-empty bytes")
    data = bytes(msg_bytes)
    # The structure, not the last bytes, says whether a mac is present: a mac may end in 0xc0.
    mac = _unpack(_check_size(data))[8]
    if mac is None and data.endswith(_NIL):
        canonical = data
    elif isinstance(mac, bytes) and data[-MAC_BYTES - 2:-MAC_BYTES] == _BIN8_32:
        canonical = data[:-MAC_BYTES - 2] + _NIL
    else:
        raise MessageError("sign: not an encoded message", "malformed")
    return canonical[:-1] + _BIN8_32 + _mac(bytes(key), canonical)


def verify(data: bytes, key: bytes) -> bool:
    """Whether ``data`` carries a valid MAC under ``key`` (constant-time comparison)."""
    if not key or len(data) < MAC_BYTES + 3 or data[-MAC_BYTES - 2:-MAC_BYTES] != _BIN8_32:
        return False
    canonical = bytes(data[:-MAC_BYTES - 2]) + _NIL
    return hmac.compare_digest(_mac(bytes(key), canonical), bytes(data[-MAC_BYTES:]))


#: Domain separation of the statistics MAC from message MACs (same mission key).
_STATS_CONTEXT = b"coopsearch/netsim-stats/v1\0"


def _stats_mac(key: bytes, mission: str, body: str) -> bytes:
    return _mac(bytes(key), _STATS_CONTEXT + mission.encode() + b"\0" + body.encode())


def seal_stats(stats: Mapping[str, Any], mission: str, key: bytes | None) -> bytes:
    """The netsim's reply to ``netsim/stats``: the JSON, signed when there is a mission key.

    Signed form: ``{"body": "<stats JSON>", "mac": "<hex HMAC-SHA256>"}``, the MAC over a
    context string, the mission name and the body, so a reply of one mission cannot be
    replayed as another's nor confused with a message MAC. Unsigned: the stats JSON itself.
    """
    body = json.dumps(stats)
    if not key:
        return body.encode()
    return json.dumps({"body": body, "mac": _stats_mac(key, mission, body).hex()}).encode()


def open_stats(payload: bytes, mission: str, key: bytes | None) -> dict[str, Any]:
    """The statistics in a :func:`seal_stats` reply; with ``key``, only if its MAC verifies.

    Raises
    ------
    MessageError
        If the reply is not JSON, or (with ``key``) not signed with it for ``mission``
        (reason ``"bad_mac"``).
    """
    outer = _json_value(payload)
    if key:
        if not (isinstance(outer, dict) and isinstance(outer.get("body"), str) and isinstance(outer.get("mac"), str)):
            raise MessageError("stats reply is not signed", "bad_mac")
        try:
            got = bytes.fromhex(outer["mac"])
        except ValueError:
            got = b""
        if not hmac.compare_digest(_stats_mac(key, mission, outer["body"]), got):
            raise MessageError("stats reply: MAC does not verify", "bad_mac")
        stats = _json_value(outer["body"])
    elif isinstance(outer, dict) and set(outer) == {"body", "mac"} and isinstance(outer["body"], str):
        stats = _json_value(outer["body"])  # nothing to check it against: take the body as it comes
    else:
        stats = outer
    if not isinstance(stats, dict):
        raise MessageError("stats reply is not a JSON object", "malformed")
    return stats


def _json_value(text: str | bytes) -> Any:
    try:
        return json.loads(text)
    except ValueError as exc:
        raise MessageError(f"stats reply is not JSON: {exc}", "malformed") from exc


def load_key(path: str | os.PathLike[str] | None = None,
             env: Mapping[str, str] | None = None) -> bytes | None:
    """Load the mission's HMAC key, from a file or the environment; None if neither is set.

    Looks at ``path``, else ``$COOPSEARCH_KEY_FILE``, else ``$COOPSEARCH_KEY`` (hex). A key
    file must not be readable by group or others (mode 0600 or stricter) and holds the key as
    hex text. Keys travel this way, never on a command line, where ``ps`` would show them.

    Raises
    ------
    NetsimError
        If the file is missing, too permissive, or the key is not hex of at least 16 bytes.
    """
    env = os.environ if env is None else env
    if path is None and env.get("COOPSEARCH_KEY_FILE"):
        path = env["COOPSEARCH_KEY_FILE"]
    if path is not None:
        try:
            st = os.stat(path)
            if st.st_mode & 0o077:
                raise NetsimError(f"key file {path}: mode {st.st_mode & 0o777:o} is readable by "
                                  "others; chmod 600 it")
            with open(path, encoding="ascii") as fh:
                text = fh.read().strip()
        except OSError as exc:
            raise NetsimError(f"key file {path}: {exc.strerror}") from exc
        except UnicodeDecodeError as exc:
            raise NetsimError(f"key file {path}: not hex text") from exc
    elif env.get("COOPSEARCH_KEY"):
        text = env["COOPSEARCH_KEY"].strip()
    else:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError as exc:
        raise NetsimError("mission key: not hex") from exc
    if len(key) < 16:
        raise NetsimError("mission key: need at least 16 bytes (32 hex digits)")
    return key
