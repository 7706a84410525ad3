"""Wire messages: what travels between the processes of a mission.

One job per module:

* :mod:`~netsim.messages.schema`: field specifications, what a valid value is and its wire
  form (numpy arrays as raw little-endian bytes);
* :mod:`~netsim.messages.kinds`: the envelope, the message kinds and their registry;
* :mod:`~netsim.messages.framing`: the size cap and safe unpacking of an encoding;
* :mod:`~netsim.messages.codec`: :func:`encode`, :func:`decode`, :func:`peek_header`;
* :mod:`~netsim.messages.mac`: HMAC signing and verifying, the signed statistics reply;
* :mod:`~netsim.messages.keyring`: each party's keys, and where they come from.

On the wire a message is one msgpack array ``[version, kind, mission, sender, recipient,
stage, seq, copy, body, mac]``. Everything public is importable from this package, e.g.
``from netsim.messages import Commit, decode``.
"""

from __future__ import annotations

from ..errors import MessageError  # noqa: F401  (here too, as before: receivers catch it)
from .codec import decode, encode, peek_header
from .framing import MAX_MESSAGE_BYTES
from .keyring import KEY_FORMAT, Keyring, Party, draw_secret, load_keyring, party_file, write_party_files
from .kinds import (
                    BROADCAST,
                    COORDINATOR,
                    HEADER_FIELDS,
                    MAX_AGENT,
                    MESSAGE_KINDS,
                    NETSIM,
                    PROTOCOL_ALGORITHMS,
                    WIRE_VERSION,
                    Ack,
                    Beacon,
                    ChainBackward,
                    ChainForward,
                    Commit,
                    ContingencyUpdate,
                    FaultAction,
                    FaultCommand,
                    Header,
                    Hello,
                    LeaderSums,
                    LeaderSweep,
                    Message,
                    Rejoin,
                    Restart,
                    Shutdown,
                    StagePositions,
                    StageStart,
                    Telemetry,
                    register,
)
from .mac import MAC_BYTES, open_stats, resign, seal_stats, sign, verify
from .schema import MAX_ARRAY_ELEMENTS, MAX_SEQ, Array, Bool, Float, Int, Spec, Str, spec

__all__ = [
    "MAX_SEQ",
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
    "FaultAction",
    "FaultCommand",
    "MESSAGE_KINDS",
    "register",
    "spec",
    "encode",
    "decode",
    "peek_header",
    "sign",
    "resign",
    "verify",
    "KEY_FORMAT",
    "Keyring",
    "Party",
    "draw_secret",
    "load_keyring",
    "party_file",
    "write_party_files",
]
