"""A container's health check: ``python -m netsim.health``.

A coopsearch container runs one process (the netsim or an agent) in its own network
namespace, so the namespace's TCP table is that process's: healthy while it listens (the
netsim's router) or holds an established connection (an agent's or coordinator's session to
the router). Exit 0 when healthy, 1 otherwise, as Docker's HEALTHCHECK expects.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable

__all__ = ["TcpState", "tcp_states", "healthy", "main"]


class TcpState:
    """The kernel's codes in ``/proc/net/tcp``'s ``st`` column that count as healthy."""

    ESTABLISHED = "01"
    LISTEN = "0A"


def tcp_states(lines: Iterable[str]) -> set[str]:
    """The ``st`` codes in the lines of a ``/proc/net/tcp`` table (header skipped)."""
    states = set()
    for line in lines:
        fields = line.split()
        if len(fields) > 3 and fields[0].endswith(":"):
            states.add(fields[3].upper())
    return states


def healthy(states: set[str]) -> bool:
    """Whether a process with sockets in ``states`` is serving or connected."""
    return bool(states & {TcpState.ESTABLISHED, TcpState.LISTEN})


def main() -> int:
    states: set[str] = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(table, encoding="ascii") as fh:
                states |= tcp_states(fh)
        except OSError:
            continue
    return 0 if healthy(states) else 1


if __name__ == "__main__":
    sys.exit(main())
