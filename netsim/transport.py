"""The transport seam: how protocol runners reach the network, whatever carries it.

A protocol runner (in ``agent/`` or ``coordinator/``) talks to the world only through a
:class:`Transport`. Two implementations exist: :class:`netsim.memory.MemoryTransport` (virtual
time, in-process, deterministic) and :class:`netsim.zenoh_transport.ZenohTransport` (real
processes). The contract that lets sans-I/O state machines run unchanged on both:

* **Inbound is push-style and serial.** The ``handler(channel, payload)`` given at construction
  is called for every inbound message, and ``peer_handler(role, id, alive)`` for liveliness
  changes, *one call at a time, never concurrently*, on the thread that drives the transport
  (``MemoryNetwork.run_*`` or ``ZenohTransport.poll/run``; an agent's ``ZenohTransport`` runs
  the message handler on Zenoh's callback thread instead, under the lock that serialises the
  rest). Timer callbacks are called the same way. So runner state needs no locks.
* **Time and timers come from the transport**: ``now()`` (seconds, virtual or monotonic) and
  ``call_later(delay, fn)`` returning a handle with ``cancel()``.
* **Outbound never blocks on the protocol**: ``send_radio(dst, payload)`` goes to the netsim,
  which may drop, delay or duplicate it; ``publish(channel, payload)`` reaches the subscribers of
  a state/control channel reliably and in order.

Channels by role (inbound = what the handler receives; outbound = what ``publish`` accepts):

============  ============================  ===========================
role          inbound channels              publish channels
============  ============================  ===========================
agent         ``radio``, ``stage``          ``telemetry``, ``commit``, ``hello``
coordinator   ``commit``, ``hello``         ``stage``, ``fault``, ``clock``
============  ============================  ===========================

``fault`` and ``clock`` (:class:`~netsim.messages.StagePositions`) go to the netsim only;
``telemetry`` (sent on start and rejoin) too. The netsim also reads every ``commit``: row 0
of the plan is where that UAV will be next stage (so a commit needs no telemetry beside it).

Payloads are encoded :mod:`netsim.messages`; the transport peeks at radio headers (sender and
recipient must match) but never decodes bodies: validation is the receiver's job. What the
netsim does with the traffic is :class:`netsim.core.NetsimCore`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .errors import MessageError, TransportError
from .messages import Header, peek_header

__all__ = [
    "Handler",
    "PeerHandler",
    "Node",
    "Timer",
    "Transport",
    "RECEIVES",
    "PUBLISHES",
    "check_radio",
    "check_publish",
    "check_delay",
]

Handler = Callable[[str, bytes], None]
PeerHandler = Callable[[str, int, bool], None]

RECEIVES: dict[str, tuple[str, ...]] = {
    "agent": ("radio", "stage"),
    # Not telemetry: the netsim uses it, the coordinator trusts commits (decoding 7 to 32
    # positions a stage only to drop them cost it a third of its CPU).
    # The live fault commands too: the netsim applies their radio side, the coordinator kills
    # and restarts the agents of a crash.
    "coordinator": ("commit", "hello", "fault"),
}
PUBLISHES: dict[str, tuple[str, ...]] = {
    "agent": ("telemetry", "commit", "hello"),
    "coordinator": ("stage", "fault", "clock"),
}


@dataclass(frozen=True)
class Node:
    """Identity of a process on the mission bus: ``role`` ("agent" or "coordinator") and id."""

    role: str
    id: int

    def __post_init__(self) -> None:
        if self.role not in RECEIVES:
            raise TransportError(f"invalid role {self.role!r}: expected one of {list(RECEIVES)}")
        if isinstance(self.id, bool) or not isinstance(self.id, int) or self.id < 0:
            raise TransportError(f"invalid node id {self.id!r}: expected an int >= 0")

    @classmethod
    def agent(cls, index: int) -> Node:
        """The node of agent ``index``."""
        return cls("agent", index)

    @classmethod
    def coordinator(cls, index: int = 0) -> Node:
        """The coordinator node."""
        return cls("coordinator", index)


@runtime_checkable
class Timer(Protocol):
    """Handle of a scheduled callback."""

    def cancel(self) -> None:
        """Prevent the callback from running (no effect if it already ran)."""


@runtime_checkable
class Transport(Protocol):
    """The one seam between protocol runners and the network (see the module docstring)."""

    node: Node
    mission: str

    def send_radio(self, dst: int, payload: bytes) -> None:
        """Send an encoded message to agent ``dst`` (or ``BROADCAST``), always via the netsim."""

    def publish(self, channel: str, payload: bytes) -> None:
        """Publish an encoded message on a state/control channel of this node's role."""

    def now(self) -> float:
        """Current time in seconds (virtual for the memory network)."""

    def call_later(self, delay: float, fn: Callable[[], None]) -> Timer:
        """Call ``fn()`` after ``delay`` seconds, serially with the handlers."""

    def close(self) -> None:
        """Leave the network (idempotent); no handler or timer runs afterwards."""


def check_radio(node: Node, mission: str, dst: int, payload: bytes) -> Header:
    """Validate an outbound radio message; return its header.

    Raises
    ------
    TransportError
        If ``node`` is not an agent, or the payload's header does not name this mission, this
        node as sender and ``dst`` as recipient. Catching such bugs at the sender beats a
        silent drop at the netsim.
    """
    if node.role != "agent":
        raise TransportError(f"{node.role} {node.id} has no radio")
    try:
        h = peek_header(payload)
    except MessageError as exc:
        raise TransportError(f"send_radio: invalid payload: {exc}") from exc
    if h.mission != mission or h.sender != node.id or h.recipient != dst:
        raise TransportError(
            f"send_radio: header (mission={h.mission!r}, sender={h.sender}, "
            f"recipient={h.recipient}) does not match ({mission!r}, {node.id}, {dst})")
    return h


def check_publish(node: Node, channel: str) -> None:
    """Raise TransportError unless ``node``'s role may publish on ``channel``."""
    if channel not in PUBLISHES[node.role]:
        raise TransportError(f"{node.role} cannot publish on {channel!r} "
                             f"(allowed: {', '.join(PUBLISHES[node.role])})")


def check_delay(delay: float) -> float:
    """Return ``delay`` as a float; raise TransportError unless finite and >= 0."""
    if not isinstance(delay, (int, float)) or not math.isfinite(delay) or delay < 0:
        raise TransportError(f"delay must be a finite number >= 0, got {delay!r}")
    return float(delay)
