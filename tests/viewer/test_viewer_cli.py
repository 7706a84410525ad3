"""``coopsearch view``: one line and exit status 2 for every bad input, and ``--web`` serving
a recording until Ctrl-C."""

from __future__ import annotations

import os
import re
import selectors
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from _cli import one_line_error, run

from coordinator.viewer.launch import NO_DISPLAY_MESSAGE

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def headless(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.mark.unit
def test_view_without_a_display_and_without_web_says_use_web(recording: Path, headless: None,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "view", recording)
    assert code == 2 and out == ""
    assert one_line_error(err) == f"coopsearch: error: {NO_DISPLAY_MESSAGE}"


@pytest.mark.unit
@pytest.mark.parametrize("argv", [
    ["view"],
    ["view", "a.rrd", "b.rrd"],
    ["view", "{rec}", "--port", "0", "--web"],
    ["view", "{rec}", "--port", "http", "--web"],
    ["view", "{rec}", "--port", "9090"],
    ["view", "{rec}", "--no-browser"],
    ["view", "{rec}", "--web", "--bogus"],
])
def test_view_refuses_a_bad_command_line_in_one_line(recording: Path, headless: None, argv: list[str],
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, *(a.format(rec=recording) for a in argv))
    assert code == 2 and out == ""
    assert one_line_error(err).startswith("coopsearch")


def _read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """The child's first line of stdout, waiting at most ``timeout_s``."""
    assert proc.stdout is not None
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None and time.monotonic() < deadline:
            if sel.select(timeout=max(0.0, deadline - time.monotonic())):
                return proc.stdout.readline()
    raise AssertionError(f"no line from coopsearch view within {timeout_s} s (status {proc.poll()})")


@pytest.mark.processes
def test_view_web_serves_the_url_it_prints_until_ctrl_c(recording: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "view", str(recording), "--web", "--no-browser"],
                            cwd=ROOT, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = _read_line(proc, timeout_s=60)
        m = re.fullmatch(r"coopsearch: serving (.+) at (http://127\.0\.0\.1:(\d+)\?url=\S+) \(Ctrl-C stops\)\n", line)
        assert m is not None, line
        assert m.group(1) == str(recording)
        with urllib.request.urlopen(m.group(2), timeout=10) as response:
            assert response.status == 200 and b"Rerun" in response.read()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130
    assert one_line_error(err) == "coopsearch: interrupted"
    with pytest.raises(OSError):  # the server went with it
        urllib.request.urlopen(f"http://127.0.0.1:{m.group(3)}/", timeout=5)
