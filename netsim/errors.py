"""The netsim error hierarchy.

Every error that leaves the :mod:`netsim` package is a :class:`NetsimError`. Lower-level
exceptions (msgpack, numpy, zenoh, OS) are translated at the module boundary with
``raise ... from exc`` so that callers catch one family and still see the cause.
"""

from __future__ import annotations

__all__ = ["NetsimError", "MessageError", "FaultError", "TransportError"]


class NetsimError(Exception):
    """Base class of every error raised by :mod:`netsim`."""


class MessageError(NetsimError, ValueError):
    """A wire message is malformed, invalid, oversized, unauthenticated or of a wrong version.

    Parameters
    ----------
    message : str
        Human-readable description.
    reason : str, optional
        A short machine-readable category used for rejection counters, one of
        ``"malformed"``, ``"oversize"``, ``"version"``, ``"kind"``, ``"invalid"``, ``"mac"``.
    """

    def __init__(self, message: str, reason: str = "invalid") -> None:
        super().__init__(message)
        self.reason = reason


class FaultError(NetsimError, ValueError):
    """A fault specification (schedule file or live command) is invalid."""


class TransportError(NetsimError, RuntimeError):
    """A transport cannot be opened, is misused (wrong role or channel) or has failed."""
