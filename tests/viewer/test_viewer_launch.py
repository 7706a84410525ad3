"""Starting rerun's viewers: display detection, the web viewer's command and URL, serving a
recording on 127.0.0.1 and stopping it."""

from __future__ import annotations

import socket
import subprocess
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from coordinator.viewer import launch
from coordinator.viewer.errors import ViewerError, ViewerInputError
from coordinator.viewer.launch import (
    LOOPBACK,
    NO_DISPLAY_MESSAGE,
    NO_LIVE_VIEWER_MESSAGE,
    Renderer,
    WebViewer,
    check_port,
    display_available,
    live_sink_available,
    rerun_binary,
    web_command,
    web_viewer_url,
)


@pytest.mark.unit
@pytest.mark.parametrize(("environ", "expected"), [
    ({}, False),
    ({"DISPLAY": ""}, False),
    ({"DISPLAY": ":0"}, True),
    ({"WAYLAND_DISPLAY": "wayland-0"}, True),
    ({"HOME": "/root", "TERM": "xterm"}, False),
])
def test_a_display_is_display_or_wayland_display(environ: dict[str, str], expected: bool) -> None:
    assert display_available(environ) is expected
    assert live_sink_available(environ) is expected


@pytest.mark.unit
def test_the_headless_messages_are_one_line_and_say_what_to_do() -> None:
    for message in (NO_DISPLAY_MESSAGE, NO_LIVE_VIEWER_MESSAGE):
        assert "\n" not in message and "DISPLAY" in message and "--web" in message
    assert NO_LIVE_VIEWER_MESSAGE.startswith("--view") and "{path}" in NO_LIVE_VIEWER_MESSAGE


@pytest.mark.unit
def test_the_url_tells_the_page_where_the_proxy_is() -> None:
    assert web_viewer_url(9090, 9876) == "http://127.0.0.1:9090?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
    url = urllib.parse.urlsplit(web_viewer_url(8000, 8001, renderer=Renderer.WEBGL))
    assert (url.hostname, url.port) == (LOOPBACK, 8000)
    assert urllib.parse.parse_qs(url.query) == {"url": ["rerun+http://127.0.0.1:8001/proxy"], "renderer": ["webgl"]}


@pytest.mark.unit
def test_the_web_command_serves_on_loopback_only_and_opens_no_browser(tmp_path: Path) -> None:
    argv = web_command(tmp_path / "a.rrd", web_port=8000, grpc_port=8001, binary=Path("/bin/rerun"))
    assert argv[:3] == ["/bin/rerun", str(tmp_path / "a.rrd"), "--serve-web"]
    assert argv[argv.index("--bind") + 1] == LOOPBACK
    assert argv[argv.index("--port") + 1] == "8001" and argv[argv.index("--web-viewer-port") + 1] == "8000"
    assert "--web-viewer" not in argv  # that one opens a browser itself


@pytest.mark.unit
def test_a_port_in_use_is_refused() -> None:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        s.listen()
        with pytest.raises(ViewerInputError, match=f"port {s.getsockname()[1]}"):
            check_port(s.getsockname()[1])
    with pytest.raises(ViewerInputError, match="1..65535"):
        check_port(70000)


@pytest.mark.processes
def test_the_binary_is_the_pinned_rerun() -> None:
    out = subprocess.run([str(rerun_binary()), "--version"], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.split()[:2] == ["rerun-cli", "0.46.1"]


def _get(url: str) -> int:
    with urllib.request.urlopen(url, timeout=10) as response:
        return int(response.status)


def _listening(port: int) -> bool:
    try:
        with socket.create_connection((LOOPBACK, port), timeout=1):
            return True
    except OSError:
        return False


@pytest.mark.processes
def test_the_web_viewer_serves_until_stopped(recording: Path) -> None:
    with WebViewer(recording) as viewer:
        assert _get(viewer.url) == 200 and _get(viewer.page_url) == 200
        assert _listening(viewer.grpc_port)
        child = viewer._child
        assert child is not None
        with pytest.raises(OSError):  # bound to 127.0.0.1 only
            socket.create_connection(("127.0.0.2", viewer.web_port), timeout=1).close()
    assert child.proc.returncode is not None
    assert not _listening(viewer.web_port) and not _listening(viewer.grpc_port)


@pytest.mark.processes
def test_a_viewer_that_dies_is_reported_with_its_last_line(recording: Path, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    fake = tmp_path / "rerun"
    fake.write_text("#!/bin/sh\necho 'starting'\necho 'Error: address in use' >&2\nexit 3\n")
    fake.chmod(0o755)
    monkeypatch.setattr(launch, "rerun_binary", lambda: fake)
    with pytest.raises(ViewerError, match=r"exited with status 3: Error: address in use$"):
        with WebViewer(recording):
            pass


def _fake_rerun(tmp_path: Path, status: int) -> Path:
    """A stand-in for the rerun binary that writes its arguments next to itself and exits ``status``."""
    fake = tmp_path / "rerun"
    fake.write_text(f'#!/bin/sh\necho "$@" > "{tmp_path}/argv"\necho "viewer said no" >&2\nexit {status}\n')
    fake.chmod(0o755)
    return fake


@pytest.mark.processes
def test_the_desktop_viewer_opens_the_recording_on_a_display(recording: Path, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(launch, "rerun_binary", lambda: _fake_rerun(tmp_path, 0))
    assert launch.open_desktop(recording, environ={"DISPLAY": ":99"}) == 0
    assert (tmp_path / "argv").read_text().split() == [str(recording)]


@pytest.mark.processes
def test_a_desktop_viewer_that_fails_is_reported(recording: Path, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(launch, "rerun_binary", lambda: _fake_rerun(tmp_path, 1))
    with pytest.raises(ViewerError, match="rerun viewer exited with status 1: viewer said no$") as exc:
        launch.open_desktop(recording, environ={"WAYLAND_DISPLAY": "wayland-0"})
    assert exc.value.exit_status == 1


@pytest.mark.unit
def test_no_display_is_refused_before_anything_starts(recording: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(launch, "rerun_binary", lambda: pytest.fail("the viewer was started"))
    with pytest.raises(ViewerInputError, match="add --web"):
        launch.open_desktop(recording, environ={})
