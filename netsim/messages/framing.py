"""The outer layer of every wire message: its size cap and hostile-input-safe unpacking.

A message is one msgpack array of ten items::

    [version, kind, mission, sender, recipient, stage, seq, copy, body, mac]

Both the codec (:mod:`~netsim.messages.codec`) and the MAC (:mod:`~netsim.messages.mac`)
take encodings apart, so the unpacking is here, below both.
"""

from __future__ import annotations

from typing import Any

import msgpack

from ..errors import MessageError

__all__ = ["MAX_MESSAGE_BYTES", "ITEMS", "BODY_ITEM", "MAC_ITEM", "check_size", "unpack"]

MAX_MESSAGE_BYTES = 4 * 1024 * 1024
ITEMS = 10  # of the envelope array
BODY_ITEM, MAC_ITEM = 8, 9  # positions of the body and the mac in it

# Bounded allocations for hostile input: every container and string in a valid message is small;
# only bin (array data) may be large, and the whole message is capped anyway.
_UNPACK_LIMITS = dict(
    max_str_len=16384,
    max_bin_len=MAX_MESSAGE_BYTES,
    max_array_len=64,
    max_map_len=32,
    max_ext_len=0,
)


def check_size(data: object) -> bytes:
    """``data`` as bytes if it is a bytes-like object of at most ``MAX_MESSAGE_BYTES``."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(f"expected bytes, got {type(data).__name__}", "malformed")
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError(f"message of {len(data)} bytes exceeds MAX_MESSAGE_BYTES", "oversize")
    return bytes(data)


def unpack(data: bytes) -> list[Any]:
    """The envelope items of ``data``, unpacked within bounded allocations (not validated)."""
    try:
        items = msgpack.unpackb(data, raw=False, use_list=True, strict_map_key=True,
                                **_UNPACK_LIMITS)
    except Exception as exc:  # msgpack raises a zoo of types on hostile input
        raise MessageError(f"not a msgpack message: {type(exc).__name__}: {exc}",
                           "malformed") from exc
    if type(items) is not list or len(items) != ITEMS:
        raise MessageError(f"expected a {ITEMS}-element msgpack array", "malformed")
    return items
