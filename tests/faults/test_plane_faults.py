"""A plane mission under a radio fault schedule: flown, reported, and not claimed safe.

The netsim applies the schedule as in a lattice mission; the report lists what it applied and
says that the no-violation argument of ``docs/faults.md`` covers lattice missions only.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _cli import run
from _faults_common import write_faults

pytestmark = pytest.mark.memory

PLANE = Path(__file__).resolve().parents[2] / "examples" / "plane.toml"


def test_a_plane_mission_takes_a_fault_schedule_and_says_it_is_not_covered(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    faults = write_faults(tmp_path / "faults.toml", [{"kind": "link_down", "a": 0, "b": 1, "name": "cut"},
                                                     {"kind": "reorder", "p": 0.5, "max_delay_s": 0.001}])
    code, out, err = run(capsys, "mission", PLANE, "--in-memory", "--faults", faults, "--json")
    assert code == 0, err
    j = json.loads(out)
    f = j["faults"]
    assert f["schedule"] == str(faults)
    assert [(e["name"], e["event"]) for e in f["applied"]] == [("cut", "start"), ("", "start")]
    assert f["effects"][0]["dropped"] > 0 and j["messages"]["totals"]["dropped_fault"] == f["effects"][0]["dropped"]
    assert f["covered_by_safety_argument"] is False and "lattice missions only" in f["note"]
    assert j["choices"] != j["centralised"]["choices"]  # UAVs 0 and 1 chose without each other

    code, out, err = run(capsys, "mission", PLANE, "--in-memory", "--faults", faults)
    assert code == 0, err
    assert "faults: 2 radio fault events, 0 process events; the no-violation argument of docs/faults.md covers " \
           "lattice missions only" in out
    code, out, _ = run(capsys, "mission", PLANE, "--in-memory")
    assert code == 0 and "faults:" not in out  # nothing to say without faults
