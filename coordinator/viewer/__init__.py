"""Viewing recordings: check an ``.rrd`` file's rerun version, show it in rerun's desktop
viewer or serve it to rerun's web viewer on 127.0.0.1.

:mod:`~coordinator.viewer.rrd_file` reads the header, :mod:`~coordinator.viewer.launch`
runs the viewer. Nothing here imports the rerun SDK: the viewer is the ``rerun`` binary it ships.
"""

from __future__ import annotations

from coordinator.viewer.errors import ViewerError, ViewerInputError
from coordinator.viewer.launch import (
    NO_DISPLAY_MESSAGE,
    NO_LIVE_VIEWER_MESSAGE,
    Renderer,
    WebViewer,
    display_available,
    live_sink_available,
    open_desktop,
    serve_web,
    web_viewer_url,
)
from coordinator.viewer.rrd_file import (
    HeaderProblem,
    RerunVersion,
    RrdHeader,
    RrdHeaderError,
    check_recording,
    parse_header,
    read_header,
    viewer_version,
)

__all__ = [
    "ViewerError",
    "ViewerInputError",
    "NO_DISPLAY_MESSAGE",
    "NO_LIVE_VIEWER_MESSAGE",
    "Renderer",
    "WebViewer",
    "display_available",
    "live_sink_available",
    "open_desktop",
    "serve_web",
    "web_viewer_url",
    "HeaderProblem",
    "RerunVersion",
    "RrdHeader",
    "RrdHeaderError",
    "check_recording",
    "parse_header",
    "read_header",
    "viewer_version",
]
