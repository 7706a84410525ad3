"""A small progress bar, and a live status line, on stderr, shown only on an interactive terminal.

Never drawn when output is machine-readable (``--json``) or stderr is not a TTY (pipes,
CI logs, tests), so it can never corrupt parsed output.
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import TextIO

__all__ = ["Progress", "StatusLine"]


class Progress:
    """``label [#######.......]  12/40`` redrawn in place on ``stream``.

    Parameters
    ----------
    total : int
        Number of steps.
    label : str
        Shown before the bar.
    stream : TextIO, optional
        Default ``sys.stderr``.
    enabled : bool, optional
        Force on or off; by default on exactly when ``stream`` is a TTY.
    min_interval_s : float
        Redraws are throttled to at most one per interval (the last step always draws).

    Examples
    --------
    >>> with Progress(3, "simulate", enabled=False) as bar:
    ...     for _ in range(3):
    ...         bar.advance()
    """

    WIDTH = 30

    def __init__(
        self,
        total: int,
        label: str = "",
        *,
        stream: TextIO | None = None,
        enabled: bool | None = None,
        min_interval_s: float = 0.1,
    ) -> None:
        self.total = max(int(total), 1)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.done = 0
        self._min_interval = min_interval_s
        self._last_draw = float("-inf")
        self._drawn = False

    def advance(self, steps: int = 1, note: str = "") -> None:
        """Count ``steps`` more done and redraw (throttled)."""
        self.done = min(self.done + steps, self.total)
        if not self.enabled:
            return
        now = time.monotonic()
        if self.done < self.total and now - self._last_draw < self._min_interval:
            return
        self._last_draw = now
        filled = self.WIDTH * self.done // self.total
        bar = "#" * filled + "." * (self.WIDTH - filled)
        width = len(str(self.total))
        text = f"\r{self.label} [{bar}] {self.done:>{width}}/{self.total} {note}"
        self.stream.write(text.ljust(self.WIDTH + len(self.label) + 2 * width + 24))
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """Erase the bar so the next output starts on a clean line."""
        if self.enabled and self._drawn:
            self.stream.write("\r\x1b[2K")
            self.stream.flush()
            self._drawn = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class StatusLine:
    """One line of text redrawn in place on ``stream``: what a command is waiting for.

    Parameters
    ----------
    stream : TextIO, optional
        Default ``sys.stderr``.
    enabled : bool, optional
        Force on or off; by default on exactly when ``stream`` is a TTY.
    min_interval_s : float
        Redraws of changed text are throttled to at most one per interval.

    Examples
    --------
    >>> line = StatusLine(enabled=False)
    >>> line.show("waiting for agents 1, 4 to come up")
    >>> line.close()
    """

    def __init__(self, *, stream: TextIO | None = None, enabled: bool | None = None,
                 min_interval_s: float = 0.2) -> None:
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self._min_interval = min_interval_s
        self._last_draw = float("-inf")
        self._text = ""

    def show(self, text: str) -> None:
        """Show ``text`` in place of the line before (throttled)."""
        if not self.enabled or text == self._text:
            return
        now = time.monotonic()
        if now - self._last_draw < self._min_interval:
            return
        self._last_draw, self._text = now, text
        self.stream.write("\r\x1b[2K" + text)
        self.stream.flush()

    def close(self) -> None:
        """Erase the line so the next output starts on a clean line."""
        if self.enabled and self._text:
            self.stream.write("\r\x1b[2K")
            self.stream.flush()
            self._text = ""
