"""What ``mission`` prints for a user: returns as ``simulate`` prints them, counts in the right
number, and a warning when the deadline, not the team, decided the flight."""

from __future__ import annotations

from pathlib import Path

import pytest
from _cli import run

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "scenario.toml"


def _value(text: str, label: str) -> str:
    """The first word after ``label`` on the line that starts with it."""
    line = next(ln for ln in text.splitlines() if ln.startswith(label))
    return line[len(label):].split()[0]


@pytest.mark.memory
def test_mission_and_simulate_print_returns_alike(capsys: pytest.CaptureFixture[str]) -> None:
    code, simulated, _ = run(capsys, "simulate", SCENARIO, "--stages", "3")
    assert code == 0
    code, flown, _ = run(capsys, "mission", SCENARIO, "--in-memory", "--stages", "3")
    assert code == 0
    ret = _value(simulated, "team return")
    assert ret == "11.078125"  # the exact sum (returns are multiples of 1/64)
    assert _value(flown, "decentralised") == ret and _value(flown, "centralised") == ret


@pytest.mark.memory
def test_a_fault_between_non_neighbours_is_one_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    faults = tmp_path / "f.toml"
    faults.write_text('[[fault]]\nkind = "link_down"\na = 0\nb = 2\n\n[[fault]]\nkind = "link_down"\na = 1\nb = 2\n')
    code, out, err = run(capsys, "mission", SCENARIO, "--in-memory", "--stages", "1", "--faults", faults)
    assert code == 0 and out.startswith("mission ")
    assert err.splitlines() == [f"coopsearch: warning: {faults}: fault[0]: link_down between agents 0 and 2 has no "
                                "effect: they are not neighbours, and only neighbours (agents n and n + 1) exchange "
                                "messages"]
