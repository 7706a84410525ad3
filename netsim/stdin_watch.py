"""Die with the parent: run a callback once this process's stdin is closed (``--watch-stdin``).

A spawned netsim or agent holds a pipe from its parent on stdin; when the parent dies, the
pipe closes and the child shuts down cleanly instead of outliving the mission.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable

__all__ = ["watch_stdin"]


def watch_stdin(on_close: Callable[[], None]) -> threading.Thread:
    """Start a daemon thread that calls ``on_close()`` once stdin reaches EOF (or fails)."""

    def watch() -> None:
        # os.read, not sys.stdin.buffer: a daemon thread blocked inside the buffered reader
        # holds its lock at interpreter exit and the process aborts (SIGABRT).
        try:
            while os.read(sys.stdin.fileno(), 4096):
                pass
        finally:
            on_close()

    thread = threading.Thread(target=watch, name="stdin-watch", daemon=True)
    thread.start()
    return thread
