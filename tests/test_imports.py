"""What each process imports at start-up: a lattice mission's processes never load the plane's
geometry stack (scipy, networkx), which costs about a second of CPU in every process."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.processes

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("scipy", "networkx", "matplotlib")


@pytest.mark.parametrize("module", ["agent.main", "netsim.relay", "coordinator.cli", "coordinator.mission"])
def test_a_process_entry_point_imports_nothing_heavy(module: str) -> None:
    code = f"import sys, {module}; print(' '.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == ""
