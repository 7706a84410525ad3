"""Errors raised by the planners.

One small hierarchy: callers catch :class:`PlannerError`; the CLI maps
:class:`ProblemError` to exit status 2 and :class:`InfeasibleError` to exit status 3.
"""

from __future__ import annotations

__all__ = ["PlannerError", "ProblemError", "InfeasibleError"]


class PlannerError(Exception):
    """Base class of every error raised by :mod:`planners`."""


class ProblemError(PlannerError, ValueError):
    """The problem is malformed (wrong shapes, bad parameters, spacing outside the band)."""


class InfeasibleError(PlannerError):
    """The problem is well formed but no joint plan satisfies the constraints.

    Parameters
    ----------
    message : str
        The one-line reason.
    stage : int, optional
        The mission stage at which planning failed (``None`` for a single plan); the
        message then starts with ``"stage K: "``.
    """

    exit_status: int = 3

    def __init__(self, message: str = "", *, stage: int | None = None) -> None:
        self.stage = stage
        text = " ".join(str(message).split())
        super().__init__(f"stage {stage}: {text}" if stage is not None else text)
