"""Zenoh endpoints as a user gives them (``tcp/HOST:PORT``): whether one stays on this machine.

A part without the mission key neither signs nor checks messages (``docs/security.md``). On a
loopback endpoint only this machine's processes can reach the router; on any other, whoever
reaches the address can join the mission or speak for a part, so the agent, the netsim and the
coordinator of a hand-started team warn (:func:`no_key_warning`).
"""

from __future__ import annotations

import ipaddress

__all__ = ["LOCAL_PROTOCOLS", "endpoint_host", "is_loopback", "no_key_warning"]

#: Endpoint protocols that never leave this machine.
LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe", "vsock")


def endpoint_host(endpoint: str) -> str | None:
    """The host of ``proto/host:port[?metadata][#config]``, brackets of IPv6 removed; ``None``
    if the endpoint has no host (a local protocol, or not of that form)."""
    proto, sep, address = endpoint.strip().partition("/")
    if not sep or proto in LOCAL_PROTOCOLS:
        return None
    address = address.split("#", 1)[0].split("?", 1)[0]
    if address.startswith("["):
        host, _, _ = address[1:].partition("]")
        return host or None
    host, _, _ = address.rpartition(":")
    return host or None


def is_loopback(endpoint: str) -> bool:
    """Whether only this machine can reach ``endpoint`` (127.0.0.0/8, ``::1``, ``localhost``, a
    Unix socket). ``0.0.0.0`` listens on every interface: not loopback."""
    proto = endpoint.strip().partition("/")[0]
    if proto in LOCAL_PROTOCOLS:
        return True
    host = endpoint_host(endpoint)
    if host is None:
        return False
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def no_key_warning(endpoint: str) -> str | None:
    """What a part without the mission key says about ``endpoint``; ``None`` on loopback."""
    if is_loopback(endpoint):
        return None
    return (f"no mission key, and {endpoint} is not a loopback endpoint: messages are neither signed nor "
            "checked, so anyone who reaches it can join the mission or speak for a part "
            "(give --key-file or $COOPSEARCH_KEY_FILE)")
