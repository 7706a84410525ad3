"""Message authentication: HMAC-SHA256 over the canonical encoding, and the signed statistics.

A message's ``mac`` (the envelope's last item) is nil, or a 32-byte HMAC-SHA256 under the
sender's key over the *canonical encoding*: the same bytes with ``mac`` nil. Because it is the
last item, signing replaces the final ``0xc0`` (nil) by ``0xc4 0x20 <32 bytes>``, and
verifying needs no re-encoding. The netsim's statistics reply is signed with the
coordinator's key under a context string of its own (:func:`seal_stats`, :func:`open_stats`).
"""

from __future__ import annotations

import hashlib
import hmac
import json
from collections.abc import Mapping
from typing import Any

from ..errors import MessageError
from .framing import MAC_ITEM, check_size, unpack

__all__ = ["MAC_BYTES", "MAC_OVERHEAD", "sign_canonical", "sign", "resign", "verify", "seal_stats",
           "open_stats"]

MAC_BYTES = 32

_NIL = b"\xc0"
_BIN8_32 = b"\xc4\x20"  # msgpack bin8 header of a 32-byte string: how a mac is always encoded

#: How many bytes signing adds to a canonical encoding.
MAC_OVERHEAD = len(_BIN8_32) + MAC_BYTES - len(_NIL)


def _mac(key: bytes, canonical: bytes) -> bytes:
    return hmac.new(key, canonical, hashlib.sha256).digest()


def sign_canonical(canonical: bytes, key: bytes) -> bytes:
    """The canonical encoding ``canonical`` (its mac nil) signed with ``key``.

    Raises
    ------
    MessageError
        If the key is empty or not bytes.
    """
    if not isinstance(key, (bytes, bytearray)) or not key:
        raise MessageError("sign: key must be non-empty bytes")
    return canonical[:-1] + _BIN8_32 + _mac(bytes(key), canonical)


def sign(msg_bytes: bytes, key: bytes) -> bytes:
    """Return ``msg_bytes`` (an encoding, signed or not) signed with ``key``.

    The MAC is HMAC-SHA256 over the canonical encoding (the bytes with ``mac`` nil).

    Raises
    ------
    MessageError
        If ``msg_bytes`` does not end like an encoding of the codec, or the key is empty.
    """
    if not isinstance(key, (bytes, bytearray)) or not key:
        raise MessageError("sign: key must be non-empty bytes")
    data = bytes(msg_bytes)
    # The structure, not the last bytes, says whether a mac is present: a mac may end in 0xc0.
    mac = unpack(check_size(data))[MAC_ITEM]
    if mac is None and data.endswith(_NIL):
        canonical = data
    elif isinstance(mac, bytes) and data[-MAC_BYTES - 2:-MAC_BYTES] == _BIN8_32:
        canonical = data[:-MAC_BYTES - 2] + _NIL
    else:
        raise MessageError("sign: not an encoded message", "malformed")
    return sign_canonical(canonical, key)


def resign(data: bytes, key: bytes) -> bytes:
    """``data``, a signed encoding (one that :func:`verify` accepted under some key), signed
    with ``key`` instead: the netsim re-signs each delivery for its recipient."""
    return data[:-MAC_BYTES] + _mac(key, data[:-MAC_BYTES - 2] + _NIL)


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
