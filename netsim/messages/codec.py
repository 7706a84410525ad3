"""The codec: messages to wire bytes and back, and an envelope read without the body.

On the wire a message is the ten-item envelope of :mod:`~netsim.messages.framing`, its
``body`` a map ``field name -> value`` holding exactly the kind's fields, each in its spec's
wire form (:mod:`~netsim.messages.schema`), and its ``mac`` nil or the HMAC of
:mod:`~netsim.messages.mac`. :func:`decode` only ever returns a valid message or raises
:class:`~netsim.errors.MessageError` (with a ``reason`` used for rejection counters).
"""

from __future__ import annotations

from typing import Any

import msgpack

from ..errors import MessageError
from .framing import BODY_ITEM, MAC_ITEM, MAX_MESSAGE_BYTES, check_size, unpack
from .kinds import HEADER_SPECS, MESSAGE_KINDS, WIRE_VERSION, Header, Message, check_mission
from .mac import MAC_BYTES, MAC_OVERHEAD, sign_canonical, verify

__all__ = ["encode", "decode", "peek_header"]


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
         msg.copy, body, None],
        use_bin_type=True,
    )
    if len(data) + (MAC_OVERHEAD if key is not None else 0) > MAX_MESSAGE_BYTES:
        raise MessageError(f"{msg.KIND}: encoding of {len(data)} bytes exceeds "
                           f"MAX_MESSAGE_BYTES={MAX_MESSAGE_BYTES}", "oversize")
    if key is None:
        return data
    # What sign() does, knowing the mac is nil: no need to unpack what was just packed.
    return sign_canonical(data, key)


_HEADER_RANGES = tuple((name, s.lo, s.hi) for name, s in HEADER_SPECS.items())  # type: ignore


def _header_from(items: list[Any]) -> Header:
    # Hot path of the relay (every radio message): plain type/range checks, no Spec machinery.
    version, kind, mission = items[0], items[1], items[2]
    if type(version) is not int:
        raise MessageError("version: expected an int", "malformed")
    if version != WIRE_VERSION:
        raise MessageError(f"wire version {version} is not {WIRE_VERSION}", "version")
    if type(kind) is not str or kind not in MESSAGE_KINDS:
        raise MessageError(f"unknown message kind {kind!r}", "kind")
    mission = check_mission(mission)
    for i, (name, lo, hi) in enumerate(_HEADER_RANGES):
        v = items[3 + i]
        if type(v) is not int or not lo <= v <= hi:
            raise MessageError(f"{name}: {v!r} is not an int in [{lo}, {hi}]")
    mac = items[MAC_ITEM]
    if mac is not None and not (type(mac) is bytes and len(mac) == MAC_BYTES):
        raise MessageError("mac: expected nil or 32 bytes", "malformed")
    return Header(version, kind, mission, items[3], items[4], items[5], items[6], items[7], mac)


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
    data = check_size(data)
    if key is not None and not verify(data, key):
        raise MessageError("missing or invalid mac", "mac")
    items = unpack(data)
    header = _header_from(items)
    cls = MESSAGE_KINDS[header.kind]
    body = items[BODY_ITEM]
    if not isinstance(body, dict):
        raise MessageError(f"{header.kind}: body must be a map", "malformed")
    names = [name for name, _ in cls._BODY]
    if set(body) != set(names):
        raise MessageError(f"{header.kind}: body fields {sorted(map(str, body))} "
                           f"are not {sorted(names)}", "malformed")
    # from_wire validates each value as construction would (the header: _header_from).
    values = {"mission": header.mission, "sender": header.sender, "recipient": header.recipient,
              "stage": header.stage, "seq": header.seq, "copy": header.copy}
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
    return _header_from(unpack(check_size(data)))
