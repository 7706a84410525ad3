"""SIGTERM handled as Ctrl-C is, while a command runs that must clean up after itself.

By default SIGTERM ends a Python process at once: no ``finally`` runs, so a mission would leave
its temporary files behind and write no report. Inside :func:`sigterm_interrupts` it raises
:class:`Terminated`, a :class:`KeyboardInterrupt`, so the command stops exactly as on Ctrl-C:
the team is closed, the stages flown so far are reported, and the exit status is 130.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["Terminated", "sigterm_interrupts"]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interrupt."""


@contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` (once: a second SIGTERM during the
    clean-up is ignored, so the clean-up finishes). Outside the main thread, where Python
    cannot install handlers, nothing changes."""

    def terminate(signum: int, frame: FrameType | None) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Terminated()

    try:
        previous = signal.signal(signal.SIGTERM, terminate)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
