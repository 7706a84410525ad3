"""The files a run writes (recordings, reports, figures), checked before the run starts, so a
mission never flies only to find that what it made cannot be kept."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import ScenarioError

__all__ = ["check_writable"]


def check_writable(path: str | os.PathLike[str], flag: str) -> Path:
    """Refuse (exit 2) an output file that cannot be written, before the run."""
    p = Path(path)
    if p.is_dir():
        raise ScenarioError(f"{p} is a directory, not a file", source="command line", key=flag)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ScenarioError(f"cannot write {p}: no directory {parent}", source="command line", key=flag)
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ScenarioError(f"cannot write {p}: permission denied", source="command line", key=flag)
    return p
