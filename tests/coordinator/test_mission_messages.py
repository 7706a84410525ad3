"""What ``mission`` prints for a user: returns as ``simulate`` prints them, counts in the right
number, and a warning when the deadline, not the team, decided the flight."""

from __future__ import annotations

from pathlib import Path

import pytest
from _cli import run

from coordinator.mission.analysis import deadline_misses, deadline_warning
from coordinator.mission.stage_clock import StageRecord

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


def _record(stage: int, *, detail: dict[int, str] | None = None, links: dict[int, tuple[int, int]] | None = None,
            missing: list[int] | None = None, events: list[str] | None = None) -> StageRecord:
    detail = detail or {}
    return StageRecord(stage, 0.0, detail=detail, contingency={n: "contingency" in d for n, d in detail.items()},
                       links=links or {0: (-1, 1), 1: (1, 1), 2: (1, -1)}, missing=missing or [], events=events or [])


@pytest.mark.unit
def test_what_ran_out_of_time_is_told_apart_from_faults() -> None:
    down = {0: (-1, 0), 1: (0, 1), 2: (1, -1)}  # link 0-1 judged down by both ends
    lost = {"per_stage_link": {"1": {"0->1": {"sent": 3, "dropped_fault": 3}}}}
    records = [
        _record(0, detail={0: "contingency (deadline)", 1: "optimal: candidate 4", 2: "isolated: contingency"}),
        _record(1, links=down),  # nothing lost on the link: its handshake was too slow
        _record(2, missing=[2]),
    ]
    misses = deadline_misses(records, 3, {})
    assert [(m.stage, m.late, m.slow_links, m.missing) for m in misses] == [(0, [0], [], []), (1, [], [0], []),
                                                                             (2, [], [], [2])]
    assert [m.stage for m in deadline_misses(records, 3, lost)] == [0, 2]  # a fault cut link 0-1 at stage 1
    crashed = [*records[:2], _record(2, missing=[2], events=["agent 2 crashed"])]
    assert [m.stage for m in deadline_misses(crashed, 3, {})] == [0, 1]  # a commit missing after a crash
    assert deadline_warning(records, 3, {}, 0.5) == (
        "--deadline 0.5 s is too short: in 3 of 3 stages (0-2) planning or a link handshake had not finished in "
        "time (1 UAV-stage flew the contingency at the deadline, 1 link judged down with no message lost, 1 commit "
        "missing); raise --deadline")
    assert deadline_warning([_record(0, detail={0: "optimal: candidate 1"})], 3, {}, 5.0) is None


@pytest.mark.memory
def test_a_deadline_too_short_to_plan_is_one_warning(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "mission", SCENARIO, "--in-memory", "--stages", "2", "--deadline", "0.001")
    assert code == 0 and out.startswith("mission ")
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("coopsearch: warning: --deadline 0.001 s is too short: in 2 of 2 "
                                                   "stages (0-1) "), err
    assert lines[0].endswith("; raise --deadline")


@pytest.mark.memory
def test_one_uav_is_one_uav(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "field.csv").write_text((ROOT / "examples" / "field.csv").read_text())
    one = tmp_path / "one.toml"
    one.write_text('[team]\npositions = [3]\nmin_separation = 1\nmax_separation = 5\n'
                   '[lattice]\nlookahead = 2\nfield = "field.csv"\n[mission]\nstages = 1\n')
    code, out, _ = run(capsys, "mission", one, "--in-memory")
    assert code == 0 and out.splitlines()[0].endswith(", 1 stage, 1 UAV"), out
    assert "1 UAVs" not in out and "1 stages" not in out
    faults = tmp_path / "f.toml"
    faults.write_text('[[fault]]\nkind = "crash"\nagent = 1\n')
    code, _, err = run(capsys, "mission", one, "--in-memory", "--faults", faults)
    assert code == 2 and err.rstrip().endswith("fault[0]: agent index 1 out of range for 1 agent"), err
