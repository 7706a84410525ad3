"""Running ``coopsearch`` in this process, and what every bad input must print: one line."""

from __future__ import annotations

import pytest

from coordinator.cli import main

__all__ = ["run", "one_line_error"]


def run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    """``coopsearch ARGV``: exit status, stdout, stderr."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(err: str) -> str:
    """The one line of ``err`` (no traceback, nothing else)."""
    assert "Traceback" not in err
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, err
    return lines[0]
