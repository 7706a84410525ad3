"""The viewer tests' recording: one written by rerun's SDK (see :mod:`_recording`)."""

from __future__ import annotations

from pathlib import Path

import pytest
from _recording import write_recording


@pytest.fixture(scope="session")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small ``.rrd`` recording of this coopsearch's rerun version."""
    return write_recording(tmp_path_factory.mktemp("recording") / "run.rrd")
