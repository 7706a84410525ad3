"""Merge the agents' own recordings into the coordinator's, with rerun's own tool.

Every file carries the same recording id, so ``rerun rrd merge`` makes them one recording: the
coordinator's entities plus one ``agents/N`` subtree per agent.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from coordinator.viewer.errors import ViewerError
from coordinator.viewer.launch import rerun_binary

from .stream import RecordingError

__all__ = ["merge_recordings"]


def merge_recordings(into: Path, parts: list[Path], *, timeout_s: float = 120.0) -> None:
    """Merge ``parts`` into the recording ``into`` (replaced atomically when done)."""
    if not parts:
        return
    merged = into.with_name(into.name + ".merging")
    try:
        binary = rerun_binary()
    except ViewerError as exc:
        raise RecordingError(f"cannot merge the agents' recordings: {exc}") from exc
    try:
        # A crashed agent's file ends without a footer: merge what it holds.
        command = [str(binary), "rrd", "merge", "--continue-on-error", str(into), *map(str, parts),
                   "-o", str(merged)]
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise RecordingError(f"cannot merge the agents' recordings into {into}: {exc}") from exc
    if done.returncode != 0 or not merged.is_file():
        tail = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[-1]
        merged.unlink(missing_ok=True)
        raise RecordingError(f"cannot merge the agents' recordings into {into}: {tail}")
    merged.replace(into)
    for part in parts:
        part.unlink(missing_ok=True)
    if parts:
        shutil.rmtree(parts[0].parent, ignore_errors=True)
