"""What a run was asked to record, checked before the run starts (no rerun import here).

``--record FILE.rrd`` writes a recording; ``--view`` streams it live to a spawned viewer as well
(on a machine with no display it says so in one line and records to the file only);
``--record-agents`` adds every agent's own view. A path that cannot be written is refused
before anything flies.
"""

from __future__ import annotations

import argparse
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

from coordinator.viewer.launch import NO_LIVE_VIEWER_MESSAGE, live_sink_available
from scenario import ScenarioError
from scenario.outputs import check_writable

__all__ = ["RecordTarget", "add_record_arguments", "record_target"]


@dataclass(frozen=True)
class RecordTarget:
    """Where a run's recording goes.

    Attributes
    ----------
    path : Path
        The ``.rrd`` file written.
    live : bool
        Also stream to a spawned viewer.
    agents : bool
        Merge every agent's own recording in (missions).
    recording_id : str
        The id every file of this recording carries.
    """

    path: Path
    live: bool = False
    agents: bool = False
    recording_id: str = ""

    @property
    def agents_dir(self) -> Path:
        """Where agents write their own files before the merge."""
        return self.path.with_name(self.path.name + ".agents")


def add_record_arguments(p: argparse.ArgumentParser, *, agents: bool) -> None:
    """``--record``, ``--view`` (and ``--record-agents`` for missions)."""
    p.add_argument("--record", metavar="FILE.rrd", help="write a rerun recording of the run (docs/formats.md)")
    p.add_argument("--view", action="store_true",
                   help="stream the recording live to a rerun viewer (with no display: to the file only)")
    if agents:
        p.add_argument("--record-agents", action="store_true",
                       help="with --record: also record what every agent knows, merged into the one recording")


def record_target(args: argparse.Namespace, default_name: str, *, warn: bool = True) -> RecordTarget | None:
    """The run's :class:`RecordTarget` from its flags, or None when nothing is recorded.

    ``--view`` with no ``--record`` records to ``default_name`` in the working directory.
    """
    agents = bool(getattr(args, "record_agents", False))
    if args.record is None and not args.view:
        if agents:
            raise ScenarioError("--record-agents needs --record FILE.rrd", source="command line", key="--record-agents")
        return None
    path = check_writable(args.record if args.record is not None else default_name, "--record")
    if path.suffix != ".rrd":
        raise ScenarioError(f"a recording is a .rrd file, not {path.name!r}", source="command line", key="--record")
    live = bool(args.view)
    if live and not live_sink_available():
        if warn:
            print(f"coopsearch: {NO_LIVE_VIEWER_MESSAGE.format(path=path)}", file=sys.stderr)
        live = False
    return RecordTarget(path, live=live, agents=agents, recording_id=str(uuid.uuid4()))
