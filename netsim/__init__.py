"""netsim: the radio layer of coopsearch.

Wire messages (:mod:`netsim.messages`), the Zenoh key layout (:mod:`netsim.keys`), the pure radio
model (:mod:`netsim.linkmodel`, :mod:`netsim.faults`), what the netsim does with traffic
(:mod:`netsim.core`), the transport seam (:mod:`netsim.transport`) with an in-memory
discrete-event implementation (:mod:`netsim.memory`) and a Zenoh one
(:mod:`netsim.zenoh_transport`), and the netsim process (``python -m netsim.relay``,
:mod:`netsim.relay`).

The Zenoh-dependent modules are imported lazily, so that pure users (planners, tests on the
memory network) do not load the Zenoh runtime.
"""

from __future__ import annotations

from typing import Any

from . import keys
from .core import NetsimCore
from .errors import FaultError, MessageError, NetsimError, TransportError
from .faults import (
    FAULT_KINDS,
    BurstLoss,
    Crash,
    Delay,
    DropReason,
    Duplicate,
    Fault,
    FaultSchedule,
    LinkDown,
    Loss,
    Partition,
    Reorder,
    Window,
    fault_from_dict,
)
from .linkmodel import COUNTERS, METRICS, LinkModel, Verdict
from .memory import MemoryNetwork, MemoryTimer, MemoryTransport
from .messages import (
    BROADCAST,
    COORDINATOR,
    MAX_MESSAGE_BYTES,
    MESSAGE_KINDS,
    NETSIM,
    WIRE_VERSION,
    Ack,
    ChainBackward,
    ChainForward,
    Commit,
    FaultCommand,
    Header,
    Hello,
    Keyring,
    LeaderSums,
    LeaderSweep,
    Message,
    Party,
    Restart,
    Shutdown,
    StageStart,
    Telemetry,
    decode,
    encode,
    load_keyring,
    peek_header,
    register,
    sign,
    verify,
)
from .transport import PUBLISHES, RECEIVES, Handler, Node, PeerHandler, Timer, Transport

__all__ = [
    # errors
    "NetsimError", "MessageError", "FaultError", "TransportError",
    # messages
    "WIRE_VERSION", "MAX_MESSAGE_BYTES", "COORDINATOR", "NETSIM", "BROADCAST", "MESSAGE_KINDS",
    "Header", "Message", "StageStart", "Telemetry", "Commit", "ChainForward", "ChainBackward",
    "LeaderSweep", "LeaderSums", "Restart", "Ack", "Hello", "Shutdown", "FaultCommand",
    "encode", "decode", "peek_header", "sign", "verify", "register",
    "Keyring", "Party", "load_keyring",
    # keys
    "keys",
    # radio model
    "LinkModel", "Verdict", "DropReason", "COUNTERS", "METRICS",
    "FaultSchedule", "Fault", "Window", "LinkDown", "Partition", "Loss", "BurstLoss", "Delay",
    "Duplicate", "Reorder", "Crash", "FAULT_KINDS", "fault_from_dict",
    # transports
    "Transport", "Timer", "Handler", "PeerHandler", "Node", "RECEIVES", "PUBLISHES",
    "NetsimCore", "MemoryNetwork", "MemoryTransport", "MemoryTimer",
    "ZenohTransport", "Relay", "router_config", "client_config", "free_tcp_port",
    "query_stats",
]

_LAZY = {
    "ZenohTransport": "zenoh_transport", "router_config": "zenoh_transport",
    "client_config": "zenoh_transport", "free_tcp_port": "zenoh_transport",
    "query_stats": "zenoh_transport", "Relay": "relay",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
