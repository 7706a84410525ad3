"""In-process harness for the security tests: a fake transport, a small lattice team, and
hypothesis strategies for hostile-but-authentic messages.

The fake transport implements the seam of :mod:`netsim.transport` (push-style handler,
``now``/``call_later``, ``send_radio``/``publish`` with the same outbound checks as the real
transports) with a manual clock, so one agent's runner can be driven message by message and
every exception surfaces in the test instead of in a worker thread.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hypothesis import strategies as st

from agent.protocol import AgentProtocol
from agent.runner import RADIO_KINDS, AgentRunner
from agent.sensor import LatticeSensor
from agent.world import LatticeWorld
from netsim import messages as m
from netsim.transport import Node, check_delay, check_publish, check_radio
from planners import LatticeSpec

__all__ = [
    "KEY",
    "WRONG_KEY",
    "one_key",
    "MISSION",
    "FakeTimer",
    "FakeTransport",
    "Team",
    "make_agent",
    "body_for",
    "hostile_message",
    "mutate_bytes",
    "total",
    "SPEC",
    "POSITIONS",
    "AGENT_INBOUND_KINDS",
]

KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))
MISSION = "sec"


def one_key(party: m.Party, n: int, agent: int | None = None, key: bytes = KEY) -> m.Keyring:
    """A keyring of ``party`` in which every key is ``key``: for tests of what an authentic
    message does to its receiver, where which key signed it does not matter (the keys' own
    separation is tested apart)."""
    every = dict.fromkeys(range(n), key)
    if party is m.Party.AGENT:
        assert agent is not None
        return m.Keyring(party, n, agent, agents={agent: key}, deliveries={agent: key}, control=key)
    return m.Keyring(party, n, agents=every, deliveries=every, control=key, coordinator=key,
                     netsim=key if party is m.Party.NETSIM else None)


def total(counter: Any) -> int:
    """Sum of a Counter / dict of counts."""
    return int(sum(counter.values()))


# --- fake transport ------------------------------------------------------------------------


class FakeTimer:
    """Handle of a :class:`FakeTransport` timer."""

    __slots__ = ("fn", "cancelled")

    def __init__(self, fn: Callable[[], None]) -> None:
        self.fn = fn
        self.cancelled = False

    def cancel(self) -> None:
        """Prevent the callback from running."""
        self.cancelled = True


class FakeTransport:
    """A manual-clock transport for one node; records what the node sends.

    Outbound radio and publications pass the same checks as the real transports
    (:func:`check_radio`, :func:`check_publish`), so a runner that would be refused by Zenoh
    or the memory network is refused here too.
    """

    def __init__(self, mission: str, node: Node) -> None:
        self.mission = mission
        self.node = node
        self.t = 0.0
        self._timers: list[tuple[float, int, FakeTimer]] = []
        self._seq = itertools.count()
        self.radio: list[tuple[int, bytes]] = []
        self.published: list[tuple[str, bytes]] = []

    def now(self) -> float:
        """The manual clock."""
        return self.t

    def call_later(self, delay: float, fn: Callable[[], None]) -> FakeTimer:
        """Schedule ``fn`` ``delay`` seconds from now (run by :meth:`advance`)."""
        timer = FakeTimer(fn)
        heapq.heappush(self._timers, (self.t + check_delay(delay), next(self._seq), timer))
        return timer

    def send_radio(self, dst: int, payload: bytes) -> None:
        """Record one radio message (after the seam's sender checks)."""
        check_radio(self.node, self.mission, dst, payload)
        self.radio.append((dst, payload))

    def publish(self, channel: str, payload: bytes) -> None:
        """Record one publication (after the seam's role checks)."""
        check_publish(self.node, channel)
        self.published.append((channel, payload))

    def advance(self, to: float, max_calls: int = 100_000) -> int:
        """Move the clock to ``to``, running every due timer in order; returns the count."""
        n = 0
        while self._timers and self._timers[0][0] <= to:
            at, _, timer = heapq.heappop(self._timers)
            self.t = max(self.t, at)
            if not timer.cancelled:
                timer.fn()
                n += 1
                if n >= max_calls:
                    raise AssertionError("timer storm: more than max_calls timers")
        self.t = max(self.t, to)
        return n

    def close(self) -> None:
        """Nothing to release."""


# --- a small lattice team ------------------------------------------------------------------

SPEC = LatticeSpec(controls=(-1, 0, 1), lookahead=2, min_separation=1, max_separation=4)
POSITIONS = (2, 5, 8)
STAGES = 6


def _field(seed: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.round(rng.normal(size=(STAGES + SPEC.lookahead + 2, 14)) * 8) / 8


@dataclass
class Team:
    """One agent under test (index 1 of a team of 3, so it has two neighbours)."""

    runner: AgentRunner
    transport: FakeTransport
    index: int = 1
    n: int = len(POSITIONS)
    seq: Any = field(default_factory=lambda: itertools.count(10_000))

    @property
    def protocol(self) -> AgentProtocol:
        return self.runner.protocol

    def signed(self, msg: m.Message, key: bytes = KEY) -> bytes:
        return m.encode(msg, key)

    def stage_start(self, stage: int, algorithm: str = "optimal", deadline_s: float = 1.0) -> None:
        """Deliver an authentic StageStart."""
        self.runner.handle("stage", self.signed(m.StageStart(
            mission=MISSION, sender=m.COORDINATOR, stage=stage, deadline_s=deadline_s,
            algorithm=algorithm)))

    def beacons_of(self, stage: int) -> dict[int, int]:
        """Our beacon's seq per neighbour in ``stage`` (from what we sent)."""
        out = {}
        for dst, payload in self.transport.radio:
            h = m.peek_header(payload)
            if h.kind == "beacon" and h.stage == stage:
                out[dst] = h.seq
        return out

    def links_up(self, stage: int) -> None:
        """Deliver authentic beacons and acks from both neighbours: both links come up."""
        mine = self.beacons_of(stage)
        for peer in (self.index - 1, self.index + 1):
            x = float(POSITIONS[peer])
            self.runner.handle("radio", self.signed(m.Beacon(
                mission=MISSION, sender=peer, recipient=self.index, stage=stage, seq=next(self.seq),
                contingency=np.full((SPEC.lookahead, 1), x))))
            if peer in mine:
                self.runner.handle("radio", self.signed(m.Ack(
                    mission=MISSION, sender=peer, recipient=self.index, stage=stage,
                    seq=next(self.seq), acked_seq=mine[peer])))


def make_agent(index: int = 1, key: bytes | None = KEY) -> Team:
    """A runner for agent ``index`` of the 3-UAV test team on a :class:`FakeTransport`."""
    world = LatticeWorld(SPEC, LatticeSensor(_field(), 0, SPEC))
    proto = AgentProtocol(index=index, n_agents=len(POSITIONS), algorithm="optimal", world=world,
                          position=np.array([float(POSITIONS[index])]), mission=MISSION)
    runner = AgentRunner(proto, keys=None if key is None else one_key(m.Party.AGENT, len(POSITIONS), index, key))
    tr = FakeTransport(MISSION, Node.agent(index))
    runner.bind(tr)
    runner.hello()
    return Team(runner, tr, index=index)


# --- hostile but well-formed messages ------------------------------------------------------

# Sizes around what the test team uses (L = 2, |U| = 3: 9 candidates), plus empty and odd ones.
_SIZES = st.sampled_from([0, 1, 2, 3, 4, 8, 9, 10])


def _element(dtype: np.dtype, spec: m.Array) -> st.SearchStrategy:
    lo = -math.inf if spec.lo is None else spec.lo
    hi = math.inf if spec.hi is None else spec.hi
    if dtype.kind == "b":
        return st.booleans()
    if dtype.kind == "i":
        info = np.iinfo(dtype)
        a, b = int(max(info.min, lo)), int(min(info.max, hi))
        plausible = st.integers(max(a, -4), min(b, 16)) if max(a, -4) <= min(b, 16) else st.nothing()
        return st.one_of(plausible, st.integers(a, b))
    plausible = st.floats(max(lo, -4.0), min(hi, 16.0)) if max(lo, -4.0) <= min(hi, 16.0) else st.nothing()
    wild = st.floats(min_value=None if lo == -math.inf else lo, max_value=None if hi == math.inf else hi,
                     allow_nan=False, allow_infinity=spec.allow_inf)
    return st.one_of(plausible, wild) if not spec.allow_inf else st.one_of(
        plausible, wild, st.just(-math.inf))


@st.composite
def _array(draw: Any, spec: m.Array, dims: dict[str, int]) -> np.ndarray | None:
    if spec.optional and draw(st.integers(0, 3)) == 0:
        return None
    pattern = draw(st.sampled_from(spec.shapes))
    shape = []
    for sym in pattern:
        if isinstance(sym, int):
            shape.append(sym)
        elif isinstance(sym, str):
            shape.append(dims.setdefault(sym, draw(_SIZES)))
        else:
            shape.append(draw(_SIZES))
    if spec.nonempty:
        shape = [max(1, s) for s in shape]
    dtype = np.dtype({"f": "<f8", "i": "<i8", "n": draw(st.sampled_from(["<i8", "<f8"])), "b": "|b1"}[spec.kinds])
    n = int(np.prod(shape)) if shape else 1
    values = draw(st.lists(_element(dtype, spec), min_size=n, max_size=n))
    return np.array(values, dtype=dtype).reshape(shape)


def body_for(draw: Any, cls: type[m.Message]) -> dict[str, Any]:
    """Field values for ``cls`` that pass its specs (and may still be nonsense to a receiver)."""
    dims: dict[str, int] = {}
    body: dict[str, Any] = {}
    for name, s in cls._BODY:
        if isinstance(s, m.Int):
            body[name] = draw(st.sampled_from(s.choices) if s.choices else st.one_of(
                st.integers(max(s.lo, -1), min(s.hi, 12)), st.integers(s.lo, s.hi)))
        elif isinstance(s, m.Float):
            hi = None if s.hi == math.inf else s.hi
            lo = None if s.lo == -math.inf else s.lo
            body[name] = draw(st.one_of(st.floats(0.0, 2.0), st.floats(lo, hi, allow_nan=False,
                                                                          allow_infinity=s.allow_inf)))
        elif isinstance(s, m.Bool):
            body[name] = draw(st.booleans())
        elif isinstance(s, m.Str):
            body[name] = draw(st.sampled_from(s.choices) if s.choices else st.text(max_size=20))
        elif isinstance(s, m.Array):
            body[name] = draw(_array(s, dims))
        else:  # pragma: no cover - a new Spec type
            raise TypeError(s)
    return body


@st.composite
def hostile_message(draw: Any, kinds: frozenset[str] | set[str] | None = None, *,
                    recipient: int | None = None, senders: tuple[int, ...] = (-2, -1, 0, 1, 2, 3),
                    stages: tuple[int, ...] = (0, 1, 2)) -> m.Message | None:
    """A valid message of one of ``kinds`` with a plausible envelope and hostile contents.

    Returns None when the drawn fields violate a kind's cross-field checks (the message
    cannot even be built, so it cannot be sent either).
    """
    kind = draw(st.sampled_from(sorted(kinds or m.MESSAGE_KINDS)))
    cls = m.MESSAGE_KINDS[kind]
    header = dict(
        mission=draw(st.sampled_from([MISSION, MISSION, MISSION, "other"])),
        sender=draw(st.sampled_from(senders)),
        recipient=recipient if recipient is not None else draw(st.sampled_from((-3, -1, 0, 1, 2))),
        stage=draw(st.one_of(st.sampled_from(stages), st.sampled_from((100, m.MAX_SEQ)),
                             st.integers(0, m.MAX_SEQ))),
        seq=draw(st.one_of(st.integers(0, 50), st.integers(0, m.MAX_SEQ))),
    )
    try:
        return cls(**header, **body_for(draw, cls))
    except m.MessageError:
        return None


@st.composite
def mutate_bytes(draw: Any, data: bytes) -> bytes:
    """``data`` with a few byte-level mutations (flip, set, cut, insert, delete)."""
    buf = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "cut", "insert", "delete"]))
        i = draw(st.integers(0, max(0, len(buf) - 1)))
        if op == "flip" and buf:
            buf[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and buf:
            buf[i] = draw(st.integers(0, 255))
        elif op == "cut":
            del buf[i:]
        elif op == "insert":
            buf[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del buf[i:i + draw(st.integers(1, 8))]
    return bytes(buf)


AGENT_INBOUND_KINDS = frozenset(RADIO_KINDS | {"stage_start", "shutdown", "rejoin"})
