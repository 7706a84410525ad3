"""Showing a recording: rerun's desktop viewer, or its web viewer served on 127.0.0.1.

Both run the ``rerun`` binary that ships inside the pinned rerun-sdk (not the ``rerun``
script next to ``sys.executable``, which is a Python wrapper around it: stopping the wrapper
would leave the binary running). The child gets its own session, so a Ctrl-C at the terminal
reaches coopsearch only, which then stops the child and waits for it.

The web viewer is two servers of one ``rerun --serve-web`` process, both bound to 127.0.0.1:
an HTTP server of the viewer's page (``--web-viewer-port``) and a gRPC proxy that streams the
recording to it (``--port``). The page is told where the proxy is by its ``url`` query::

    http://127.0.0.1:WEB_PORT?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3AGRPC_PORT%2Fproxy

(``&renderer=webgl`` may follow). :class:`WebViewer` waits until both servers answer.

Live viewing during a run (the recorder's ``--view``) needs a desktop viewer, hence a
display: :func:`live_sink_available` and :data:`NO_LIVE_VIEWER_MESSAGE` are for that check.
"""

from __future__ import annotations

import enum
import importlib.util
import os
import re
import socket
import subprocess
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
import webbrowser
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, NoReturn, TextIO

from coordinator.viewer.errors import ViewerError, ViewerInputError
from coordinator.viewer.rrd_file import check_recording

__all__ = [
    "LOOPBACK",
    "Renderer",
    "NO_DISPLAY_MESSAGE",
    "NO_LIVE_VIEWER_MESSAGE",
    "display_available",
    "live_sink_available",
    "rerun_binary",
    "free_port",
    "check_port",
    "web_viewer_url",
    "desktop_command",
    "web_command",
    "WebViewer",
    "open_desktop",
    "serve_web",
]

#: The only address the web viewer listens on.
LOOPBACK = "127.0.0.1"

#: Why ``coopsearch view FILE`` cannot open a window, and what to do instead.
NO_DISPLAY_MESSAGE = ("no display for the desktop viewer (neither DISPLAY nor WAYLAND_DISPLAY is set): "
                      "add --web to serve it to a browser")

#: Why a run's ``--view`` cannot show it live on this machine, and what to do instead.
NO_LIVE_VIEWER_MESSAGE = ("--view needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set): recording to {path} "
                          "only; coopsearch view {path} --web shows it")

#: Environment variables that name a display a desktop window can open on.
DISPLAY_VARIABLES = ("DISPLAY", "WAYLAND_DISPLAY")

#: How long a child gets to exit after SIGTERM before it is killed.
STOP_TIMEOUT_S = 5.0
#: How long the web viewer gets to answer after it starts.
READY_TIMEOUT_S = 30.0
#: Pause between two readiness probes.
PROBE_INTERVAL_S = 0.05

_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


class Renderer(enum.Enum):
    """The web viewer's graphics backend (its ``renderer`` query); rerun picks one when unset."""

    WEBGPU = "webgpu"
    WEBGL = "webgl"


def display_available(environ: Mapping[str, str] | None = None) -> bool:
    """Whether a desktop window can open: ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set (non-empty)."""
    env = os.environ if environ is None else environ
    return any(env.get(name) for name in DISPLAY_VARIABLES)


def live_sink_available(environ: Mapping[str, str] | None = None) -> bool:
    """Whether a run can show itself live in a desktop viewer (else: :data:`NO_LIVE_VIEWER_MESSAGE`)."""
    return display_available(environ)


def rerun_binary() -> Path:
    """The ``rerun`` executable of the installed rerun-sdk.

    Raises
    ------
    ViewerError
        rerun-sdk is not installed, or its package has no binary.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or not spec.submodule_search_locations:
        raise ViewerError("rerun-sdk is not installed (pip install -e .)")
    binary = Path(next(iter(spec.submodule_search_locations))) / ("rerun.exe" if os.name == "nt" else "rerun")
    if not binary.is_file():
        raise ViewerError(f"rerun-sdk has no viewer binary at {binary}")
    return binary


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port that nothing listens on at ``host`` now (the OS's pick)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def check_port(port: int, host: str = LOOPBACK) -> int:
    """``port``, if a server can listen on it at ``host``.

    Raises
    ------
    ViewerInputError
        Out of range, or in use.
    """
    if not 1 <= port <= 65535:
        raise ViewerInputError(f"port {port}: expected 1..65535")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise ViewerInputError(f"port {port} on {host}: {exc.strerror or exc}") from exc
    return port


def web_viewer_url(web_port: int, grpc_port: int, *, renderer: Renderer | None = None, host: str = LOOPBACK) -> str:
    """The address to open: the viewer's page, told where the recording's proxy is."""
    proxy = f"rerun+http://{host}:{grpc_port}/proxy"
    query = {"url": proxy} | ({"renderer": renderer.value} if renderer else {})
    return f"http://{host}:{web_port}?{urllib.parse.urlencode(query, quote_via=urllib.parse.quote, safe='')}"


def desktop_command(path: str | Path, binary: Path | None = None) -> list[str]:
    """The command that opens ``path`` in a desktop viewer window."""
    return [str(binary or rerun_binary()), str(path)]


def web_command(path: str | Path, *, web_port: int, grpc_port: int, binary: Path | None = None) -> list[str]:
    """The command that serves ``path`` to the web viewer on 127.0.0.1 (and opens no browser)."""
    return [str(binary or rerun_binary()), str(path), "--serve-web", "--bind", LOOPBACK,
            "--port", str(grpc_port), "--web-viewer-port", str(web_port), "--hide-welcome-screen"]


class _Child:
    """A rerun process in its own session, its output in a temporary file (read when it fails)."""

    def __init__(self, argv: Sequence[str]) -> None:
        self._log: IO[bytes] = tempfile.TemporaryFile()
        try:
            self.proc = subprocess.Popen(list(argv), stdin=subprocess.DEVNULL, stdout=self._log,
                                         stderr=subprocess.STDOUT, start_new_session=True)
        except OSError as exc:
            self._log.close()
            raise ViewerError(f"cannot start {argv[0]}: {exc.strerror or exc}") from exc

    def last_line(self) -> str:
        """The child's last line of output without colour codes ("" if none)."""
        self._log.seek(0)
        lines = [_ANSI.sub("", line).strip() for line in self._log.read().decode(errors="replace").splitlines()]
        return next((line for line in reversed(lines) if line), "")

    def failure(self, what: str) -> ViewerError:
        """The error of a child that ended on its own."""
        line = self.last_line()
        return ViewerError(f"{what} exited with status {self.proc.returncode}" + (f": {line}" if line else ""))

    def stop(self) -> None:
        """Terminate the child (kill it if it lingers) and wait for it."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


def _http_ok(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=1.0) as response:
            return bool(response.status == 200)
    except (urllib.error.URLError, OSError):
        return False


def _listening(port: int, host: str = LOOPBACK) -> bool:
    try:
        with socket.create_connection((host, port), timeout=1.0):
            return True
    except OSError:
        return False


class WebViewer:
    """``rerun --serve-web`` of one recording, as a context manager.

    Entering starts the process and returns once the page answers HTTP 200 and the gRPC
    proxy accepts connections (or raises :class:`ViewerError`, the child stopped); leaving
    stops it. The recording itself is not checked here (see :func:`serve_web`).

    Parameters
    ----------
    path : str or Path
        The recording.
    port : int, optional
        The page's port (default: a free one). The proxy always gets a free one.
    renderer : Renderer, optional
        Put into :attr:`url`; rerun picks one when unset.
    ready_timeout_s : float
        How long to wait for both servers to answer.
    """

    def __init__(self, path: str | Path, *, port: int | None = None, renderer: Renderer | None = None,
                 ready_timeout_s: float = READY_TIMEOUT_S) -> None:
        self.path = Path(path)
        self.web_port = free_port() if port is None else check_port(port)
        self.grpc_port = free_port()
        while self.grpc_port == self.web_port:
            self.grpc_port = free_port()
        self.url = web_viewer_url(self.web_port, self.grpc_port, renderer=renderer)
        self.ready_timeout_s = ready_timeout_s
        self._child: _Child | None = None

    @property
    def page_url(self) -> str:
        """The page without the query (what answers HTTP)."""
        return f"http://{LOOPBACK}:{self.web_port}/"

    def __enter__(self) -> WebViewer:
        self._child = _Child(web_command(self.path, web_port=self.web_port, grpc_port=self.grpc_port))
        try:
            self._wait_ready(self._child)
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def _wait_ready(self, child: _Child) -> None:
        deadline = time.monotonic() + self.ready_timeout_s
        while True:
            if child.proc.poll() is not None:
                raise child.failure("the web viewer")
            if _listening(self.grpc_port) and _http_ok(self.page_url):
                return
            if time.monotonic() >= deadline:
                raise ViewerError(f"the web viewer did not answer on {self.page_url} within {self.ready_timeout_s:g} s")
            time.sleep(PROBE_INTERVAL_S)

    def wait(self) -> NoReturn:
        """Block while it serves.

        Raises
        ------
        ViewerError
            It stopped on its own.
        """
        if self._child is None:
            raise RuntimeError("WebViewer.wait() outside its with block")
        self._child.proc.wait()
        raise self._child.failure("the web viewer")

    def stop(self) -> None:
        """Stop serving (idempotent)."""
        if self._child is not None:
            self._child.stop()
            self._child = None


def open_desktop(path: str | Path, *, environ: Mapping[str, str] | None = None) -> int:
    """Show the recording at ``path`` in rerun's desktop viewer; return 0 once its window closes.

    Raises
    ------
    ViewerInputError
        A bad recording (see :func:`~coordinator.viewer.rrd_file.check_recording`), or no
        display (:data:`NO_DISPLAY_MESSAGE`).
    ViewerError
        The viewer failed.
    """
    check_recording(path)
    if not display_available(environ):
        raise ViewerInputError(NO_DISPLAY_MESSAGE)
    child = _Child(desktop_command(path))
    try:
        if child.proc.wait() != 0:
            raise child.failure("the rerun viewer")
    finally:
        child.stop()
    return 0


def serve_web(path: str | Path, *, port: int | None = None, open_browser: bool = True,
              renderer: Renderer | None = None, out: TextIO | None = None,
              environ: Mapping[str, str] | None = None) -> int:
    """Serve the recording at ``path`` to rerun's web viewer on 127.0.0.1 until interrupted.

    Prints one line with the URL to open once it answers, and opens it in a browser when
    ``open_browser`` and there is a display. Ctrl-C (``KeyboardInterrupt``, propagated) stops
    the server first.

    Raises
    ------
    ViewerInputError
        A bad recording, or ``port`` in use.
    ViewerError
        The viewer did not start, or stopped on its own.
    """
    check_recording(path)
    with WebViewer(path, port=port, renderer=renderer) as viewer:
        print(f"coopsearch: serving {path} at {viewer.url} (Ctrl-C stops)", file=out, flush=True)
        if open_browser and display_available(environ):
            webbrowser.open(viewer.url)
        viewer.wait()
