"""The viewer's errors: :class:`ViewerError` (exit status 1) and :class:`ViewerInputError` (2).

The CLI turns both into one line on stderr and the class's exit status, like every
:class:`~coordinator.errors.CoordinatorError`.
"""

from __future__ import annotations

from coordinator.errors import CoordinatorError

__all__ = ["ViewerError", "ViewerInputError"]


class ViewerError(CoordinatorError):
    """The viewer could not start, or stopped on its own (exit status 1)."""

    exit_status: int = 1


class ViewerInputError(ViewerError):
    """Bad input for the viewer: no such recording, not a recording, another rerun's
    recording, no display, a port in use (exit status 2)."""

    exit_status: int = 2
