"""One agent's own recording: what that UAV knows, stage by stage (``--record-agents``).

Each agent writes its own rerun file under the recording id of the coordinator's recording, in
the subtree ``agents/N``; the coordinator merges the files into its own after the mission, so a
viewer shows the team's map and each agent's view side by side. The agent records, at each
commit (the timeline ``stage``):

* ``agents/N/window`` — the field it sensed (lattice: rows ``k+1 .. k+L`` within its reach), an
  image placed where it lies on the team's field image;
* ``agents/N/position``, ``agents/N/plan`` — where its UAV is and what it committed;
* ``agents/N/neighbours/P`` — the contingency it holds for neighbour ``P`` (what it believes
  ``P`` flies next);
* ``agents/N/links`` — its verdict on its left and right links, and ``agents/N/log`` a line
  per stage (committed or flew its contingency, and why);
* ``agents/N/messages/in`` and ``…/out`` — radio messages received and sent in the stage.

Recording is an observer of :class:`~agent.runner.AgentRunner`: the protocol never sees it.
rerun is imported only when a recorder is made.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .links import LinkStatus

if TYPE_CHECKING:
    from scenario.world import TeamWorld

    from .protocol import AgentProtocol, Committed

__all__ = ["AGENTS_ROOT", "AgentRecorder", "agent_record_path", "agent_recorder", "field_image"]

#: The subtree of the agents' own views in a merged recording.
AGENTS_ROOT = "agents"

_VERDICT = {LinkStatus.NONE: "none", LinkStatus.DOWN: "down", LinkStatus.UP: "up"}


def agent_record_path(directory: str | os.PathLike[str], index: int, pid: int) -> Path:
    """The file agent ``index`` (incarnation ``pid``) records into: one per process, so a
    restarted agent adds a file instead of overwriting its earlier self's."""
    return Path(directory) / f"agent-{index}-{pid}.rrd"


def agent_recorder(world: TeamWorld, directory: str | os.PathLike[str] | None, recording_id: str | None,
                   index: int, pid: int) -> AgentRecorder | None:
    """Agent ``index``'s recorder for ``world`` when its team records agents (``directory`` set)."""
    if directory is None or recording_id is None:
        return None
    field = getattr(world, "lattice_field", None)
    x_min = None if field is None else int(field.x_min)
    scale = None if field is None else float(np.max(np.abs(field.rows)) or 1.0)
    return AgentRecorder(agent_record_path(directory, index, pid), recording_id, index, x_min, scale)


class AgentRecorder:
    """Record one agent's knowledge into ``path`` under ``recording_id``.

    Parameters
    ----------
    path : path
        The agent's own ``.rrd`` file.
    recording_id : str
        The coordinator's recording id (files of one id merge into one recording).
    index : int
    field_x_min : int or None
        Lateral position of the team field's column 0 (lattice), to place what this agent
        sensed on the team's map; None in the plane.
    field_scale : float or None
        The team field's largest magnitude, so the sensed window is shaded as the team's map.
    """

    def __init__(self, path: str | os.PathLike[str], recording_id: str, index: int,
                 field_x_min: int | None = None, field_scale: float | None = None) -> None:
        import rerun as rr

        self._rr = rr
        self.index = index
        self.root = f"{AGENTS_ROOT}/{index}"
        self.field_x_min = field_x_min
        self.field_scale = field_scale
        self._position: np.ndarray | None = None
        self.stream = rr.RecordingStream("coopsearch", recording_id=recording_id, send_properties=False,
                                         batcher_config=rr.ChunkBatcherConfig(flush_tick=1.0))
        self.stream.set_log_time_enabled(False)
        self.stream.save(str(path))
        self._in: Counter[int] = Counter()
        self._out: Counter[int] = Counter()

    # -- observer hooks (called by the runner) -----------------------------------------

    def stage_began(self, protocol: AgentProtocol) -> None:
        """A stage started: remember where the UAV is (its commit moves it on)."""
        self._position = np.asarray(protocol.position, dtype=np.float64).reshape(-1).copy()

    def message_in(self, stage: int) -> None:
        self._in[stage] += 1

    def message_out(self, stage: int) -> None:
        self._out[stage] += 1

    def committed(self, protocol: AgentProtocol, out: Committed) -> None:
        """Log what the agent knows at its commit of ``out.stage``."""
        rr, s, k = self._rr, self.stream, out.stage
        s.reset_time()  # rerun's time context is per thread: an in-memory team shares it
        s.set_time("stage", sequence=k)
        plan = np.asarray(out.plan, dtype=np.float64).reshape(len(out.plan), -1)
        before = self._position if self._position is not None else plan[0]
        s.log(f"{self.root}/position", rr.Points2D(self._points(before[None, :], k), radii=0.35))
        s.log(f"{self.root}/plan", rr.LineStrips2D([self._points(np.vstack([before, plan]), k)], radii=0.08))
        window = self._window(protocol, k, before)
        if window is not None:
            image, col = window
            s.log(f"{self.root}/window", rr.Image(image), rr.Transform3D(translation=[col, k + 1, 0]))
        for peer in sorted(protocol.links.alive):
            known = protocol.links.known(peer)
            if known is not None and known.stage == k + 1:
                path = np.asarray(known.path, dtype=np.float64).reshape(len(known.path), -1)
                s.log(f"{self.root}/neighbours/{peer}", rr.LineStrips2D([self._points(path, k + 1)], radii=0.06))
        left, right = _VERDICT[LinkStatus(out.left_link)], _VERDICT[LinkStatus(out.right_link)]
        s.log(f"{self.root}/links", rr.AnyValues(left=left, right=right))
        what = f"flew its contingency ({out.detail})" if out.contingency else "committed its plan"
        s.log(f"{self.root}/log", rr.TextLog(f"stage {k}: left link {left}, right link {right}; {what}",
                                             level="WARN" if out.contingency else "INFO"))
        s.log(f"{self.root}/messages/in", rr.Scalars(float(self._in.pop(k, 0))))
        s.log(f"{self.root}/messages/out", rr.Scalars(float(self._out.pop(k, 0))))
        s.flush(timeout_sec=0)  # started, not awaited: a killed agent loses at most this stage

    def close(self) -> None:
        """Write everything out (the coordinator merges the file afterwards)."""
        self.stream.flush()
        self.stream.disconnect()

    # -- helpers ------------------------------------------------------------------------

    def _points(self, positions: np.ndarray, first_row: int) -> np.ndarray:
        """Positions of rows ``first_row, first_row + 1, …`` in the recording's coordinates."""
        p = np.asarray(positions, dtype=np.float64)
        if self.field_x_min is None:
            return p.reshape(-1, p.shape[-1])[:, :2]
        x = p.reshape(p.shape[0], -1)[:, 0]
        rows = first_row + np.arange(x.shape[0], dtype=np.float64)
        return np.stack([x - self.field_x_min + 0.5, rows + 0.5], axis=1)

    def _window(self, protocol: AgentProtocol, stage: int, position: np.ndarray) -> tuple[np.ndarray, int] | None:
        """The sensed window as an image, and the team-field column it starts at."""
        sensor: Any = getattr(protocol.world, "sensor", None)
        if sensor is None or self.field_x_min is None:
            return None
        window = sensor.window(stage, int(round(float(position[0]))))
        return field_image(window.rows, self.field_scale), int(window.x_min - self.field_x_min)


def field_image(rows: np.ndarray, scale: float | None = None) -> np.ndarray:
    """A lattice field as an RGB image: opportunities blue, hazards red, zero near white (the
    figures' diverging map).

    The shade is a value's magnitude against ``scale`` (default: the largest magnitude in
    ``rows``), so the two kinds stay distinct whatever their size; an agent's window uses the
    team field's scale, so it matches the team's map.
    """
    values = np.asarray(rows, dtype=np.float64)
    top = float(np.max(np.abs(values))) if scale is None and values.size else (scale or 0.0)
    t = np.clip(values / (top or 1.0), -1.0, 1.0)[..., None]
    white = np.array([247.0, 247.0, 247.0])
    blue = np.array([33.0, 102.0, 172.0])
    red = np.array([178.0, 24.0, 43.0])
    rgb = np.where(t >= 0, white + (blue - white) * t, white + (red - white) * (-t))
    return np.rint(rgb).astype(np.uint8)
