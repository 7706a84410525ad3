"""Words for counts in messages and reports: ``1 UAV``, ``2 UAVs``."""

from __future__ import annotations

__all__ = ["counted"]


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and ``noun`` in the number ``n`` asks for.

    >>> counted(1, "UAV"), counted(3, "UAV"), counted(0, "agent"), counted(2, "UAV-stage")
    ('1 UAV', '3 UAVs', '0 agents', '2 UAV-stages')
    """
    return f"{n} {noun if n == 1 else plural or noun + 's'}"
