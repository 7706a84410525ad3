"""Recordings (``--record``, ``--record-agents``, ``--view``) read back with rerun's own reader.

What the coordinator recorded must equal what its report says: positions at every stage, link
states, the faults applied; the merged recording holds every agent's own subtree.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from _cli import one_line_error, run
from _rrd import read_recording

from coordinator.mission.analysis import LinkState
from coordinator.recording.lattice import fault_log_line
from coordinator.recording.target import RecordTarget
from coordinator.viewer.launch import NO_LIVE_VIEWER_MESSAGE
from scenario import load_builtin_scenario

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SCENARIO = EXAMPLES / "scenario.toml"
FAULTS = EXAMPLES / "faults.toml"


def _mission(capsys: pytest.CaptureFixture[str], tmp_path: Path, *extra: object, name: str = "m.rrd",
             runtime: str = "memory") -> tuple[Path, dict]:
    rrd = tmp_path / name
    code, out, err = run(capsys, "mission", SCENARIO, "--runtime", runtime, "--record", rrd, "--json", *extra)
    assert code == 0, err
    return rrd, json.loads(out)


def _check_positions(rec, trajectory: list[list[int]]) -> None:
    lateral = rec.by_stage("world/uavs", "lateral")
    assert sorted(lateral) == list(range(len(trajectory)))
    for k, row in enumerate(trajectory):
        assert list(lateral[k]) == row, f"stage {k}"
    rows = rec.by_stage("world/uavs", "row")
    assert all(set(rows[k]) == {k} for k in rows)


@pytest.mark.memory
def test_a_mission_recording_equals_its_report(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rrd, report = _mission(capsys, tmp_path, "--faults", FAULTS, "--stages", 16)
    rec = read_recording(rrd)
    assert [r.application_id for r in rec.recordings] == ["coopsearch"]
    assert rec.blueprints, "the recording opens on its own layout"
    _check_positions(rec, report["trajectory"])

    # Link states: the report's, and cut exactly where the report's segments cut the chain.
    states = rec.by_stage("world/links", "state")
    assert [states[k] for k in range(report["stages"])] == report["link_states"]
    seen = set()
    for seg in report["segments"]:
        cut = {b for (_, b) in seg["segments"][:-1]}
        row = states[seg["stage"]]
        assert {a for a, s in enumerate(row) if s != LinkState.UP} == cut, seg
        seen |= set(row)
    assert LinkState.FAULT in seen, "the schedule's link fault shows as a fault drop"

    # The fault log is the report's faults.applied, entry for entry, at their stages.
    applied = report["faults"]["applied"]
    assert applied
    assert rec.texts("log/faults") == sorted(((e["stage"], fault_log_line(e)) for e in applied), key=lambda t: t[0])

    # Both plans at every stage, the plots, the per-link message counts.
    for entity in ("world/plans", "world/central", "world/trails"):
        rows = rec.rows(entity)
        assert len(rows) >= report["stages"] and all(len(r["LineStrips2D:strips"]) == 4 for r in rows), entity
    # Where the team's state is the centralised run's, the centralised plan from it steps where the run did.
    traj, ref = report["trajectory"], report["centralised"]["trajectory"]
    central = rec.by_stage("world/central", "LineStrips2D:strips")
    same = [k for k in range(report["stages"]) if traj[k] == ref[k]]
    assert same
    for k in same:
        assert [round(strip[1][0] - 0.5) for strip in central[k]] == ref[k + 1], k
    returns = rec.by_stage("plots/return/decentralised", "Scalars:scalars")
    assert [returns[k][0] for k in range(report["stages"])] == pytest.approx(report["stage_returns"])
    central = rec.by_stage("plots/return/centralised", "Scalars:scalars")
    assert [central[k][0] for k in range(report["stages"])] == pytest.approx(report["centralised"]["stage_returns"])
    sent = rec.by_stage("plots/messages", "Scalars:scalars")
    assert [sent[k][0] for k in range(report["stages"])] == [s["sent"] for s in report["messages"]["per_stage"]]
    link_total = sum(r["Scalars:scalars"][0] for a in range(3) for r in rec.rows(f"links/{a}-{a + 1}/messages"))
    assert link_total > 0
    assert rec.static("world/field"), "the field, once"
    assert rec.by_stage("world/uavs", "time"), "missions have the team-clock timeline"


@pytest.mark.memory
def test_a_crash_shows_as_contingency_and_events(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rrd, report = _mission(capsys, tmp_path, "--faults", FAULTS)
    rec = read_recording(rrd)
    marked = {r["stage"] for r in rec.rows("world/contingency") if r.get("Points2D:positions")}
    flown = {k for stages in report["contingency_stages"].values() for k in stages}
    assert marked == flown and flown
    events = [t for _, t in rec.texts("log/events")]
    assert any("crashed" in t for t in events) and any("rejoined" in t for t in events)


@pytest.mark.memory
def test_record_agents_merges_every_agents_view(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rrd, report = _mission(capsys, tmp_path, "--record-agents", "--stages", 6)
    rec = read_recording(rrd)
    assert len(rec.recordings) == 1, "one recording id: the coordinator's and the agents' files merged"
    for n in range(4):
        positions = rec.rows(f"agents/{n}/position")
        assert [r["stage"] for r in positions] == list(range(6))
        assert rec.rows(f"agents/{n}/window") and rec.rows(f"agents/{n}/links")
        assert rec.rows(f"agents/{n}/messages/in")
    # What agent 1 holds for its right neighbour at stage k is what that neighbour flies next.
    held = rec.by_stage("agents/1/neighbours/2", "LineStrips2D:strips")
    plans = rec.by_stage("world/plans", "LineStrips2D:strips")
    assert held and set(held) <= set(plans)
    for k in held:
        # Agent 1 holds, for stage k + 1, what UAV 2 committed at stage k rolled on one stage
        # (a strip of the plans starts at the UAV's position: rows k .. k + L).
        committed = [round(p[0] - 0.5) for p in plans[k][2][2:]]
        assert [round(p[0] - 0.5) for p in held[k][0]][:-1] == committed, k
    _check_positions(rec, report["trajectory"])
    assert not (tmp_path / "m.rrd.agents").exists(), "the agents' files are merged and removed"


@pytest.mark.memory
def test_seeded_recordings_are_equal_run_twice(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    a, _ = _mission(capsys, tmp_path, "--faults", FAULTS, "--seed", 3, name="a.rrd")
    b, _ = _mission(capsys, tmp_path, "--faults", FAULTS, "--seed", 3, name="b.rrd")
    ra, rb = read_recording(a), read_recording(b)
    assert ra.entities == rb.entities
    for entity in ("world/uavs", "world/links", "log/faults", "log/events", "plots/return/decentralised"):
        strip = [{k: v for k, v in r.items() if k != "time"} for r in ra.rows(entity)]
        assert strip == [{k: v for k, v in r.items() if k != "time"} for r in rb.rows(entity)], entity


@pytest.mark.unit
def test_a_simulation_recording_has_the_trajectory(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rrd = tmp_path / "sim.rrd"
    code, out, err = run(capsys, "simulate", SCENARIO, "--record", rrd, "--json", "--algorithm", "best-leader")
    assert code == 0, err
    result = json.loads(out)
    rec = read_recording(rrd)
    _check_positions(rec, result["trajectory"])
    plans = rec.by_stage("world/plans", "LineStrips2D:strips")
    assert [[round(strip[1][0] - 0.5) for strip in plans[k]] for k in range(result["stages"])] == result["trajectory"][1:]
    returns = rec.by_stage("plots/return/centralised", "Scalars:scalars")
    assert [returns[k][0] for k in range(result["stages"])] == pytest.approx(result["stage_returns"])


@pytest.mark.unit
def test_a_plane_simulation_recording_has_the_world_and_paths(capsys: pytest.CaptureFixture[str],
                                                              tmp_path: Path) -> None:
    rrd = tmp_path / "plane.rrd"
    code, out, err = run(capsys, "simulate", EXAMPLES / "plane.toml", "--record", rrd, "--json")
    assert code == 0, err
    result = json.loads(out)
    rec = read_recording(rrd)
    for entity in ("world/threats", "world/targets", "world/graph"):
        assert rec.static(entity), entity
    (row,) = rec.rows("world/plans")
    assert list(row["uav"]) == list(range(len(result["uavs"])))
    assert all(len(strip) > 2 for strip in row["LineStrips2D:strips"])


@pytest.mark.memory
def test_a_plane_mission_recording_has_the_committed_and_centralised_paths(capsys: pytest.CaptureFixture[str],
                                                                           tmp_path: Path) -> None:
    rrd = tmp_path / "plane-mission.rrd"
    code, out, err = run(capsys, "mission", EXAMPLES / "plane.toml", "--runtime", "memory", "--record", rrd, "--json")
    assert code == 0, err
    report = json.loads(out)
    rec = read_recording(rrd)
    assert rec.static("world/graph") and rec.static("world/targets")
    (plans,) = rec.rows("world/plans")
    (central,) = rec.rows("world/central")
    assert list(plans["uav"]) == [n for n, c in enumerate(report["choices"]) if c is not None]
    assert report["matches_centralised"]
    assert plans["LineStrips2D:strips"] == central["LineStrips2D:strips"]


@pytest.mark.unit
def test_record_agents_needs_agents_this_command_starts(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "mission", SCENARIO, "--no-spawn", "--connect", "tcp/127.0.0.1:1", "--record",
                       tmp_path / "x.rrd", "--record-agents")
    assert code == 2 and "--record-agents" in one_line_error(err)


@pytest.mark.unit
@pytest.mark.parametrize(("args", "needle"), [
    (("--record", "/nonexistent-dir/x.rrd"), "no directory"),
    (("--record", "{tmp}/x.txt"), ".rrd file"),
    (("--record", "{tmp}"), "is a directory"),
])
def test_a_bad_recording_path_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path, args: tuple[str, ...],
                                          needle: str) -> None:
    argv = [a.format(tmp=tmp_path) for a in args]
    for command in (("simulate", SCENARIO), ("mission", SCENARIO, "--runtime", "memory")):
        code, out, err = run(capsys, *command, *argv)
        assert code == 2
        assert needle in one_line_error(err)
        assert not out


@pytest.mark.unit
def test_an_unwritable_recording_path_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("root writes anywhere")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    code, _, err = run(capsys, "simulate", SCENARIO, "--record", locked / "x.rrd")
    assert code == 2 and "permission denied" in one_line_error(err)


@pytest.mark.unit
def test_record_agents_needs_record(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "mission", SCENARIO, "--runtime", "memory", "--record-agents")
    assert code == 2 and "--record-agents needs --record" in one_line_error(err)


@pytest.mark.unit
def test_view_without_a_display_says_so_and_records(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rrd = tmp_path / "live.rrd"
    code, _, err = run(capsys, "simulate", SCENARIO, "--view", "--record", rrd, "--json")
    assert code == 0
    assert one_line_error(err) == f"coopsearch: {NO_LIVE_VIEWER_MESSAGE.format(path=rrd)}"
    assert read_recording(rrd).rows("world/uavs")


@pytest.mark.unit
def test_the_recording_layout_names_the_builtin_world(tmp_path: Path) -> None:
    from coordinator.recording.layout import blueprint

    scenario = load_builtin_scenario("example1")
    assert scenario.team is not None
    bp = blueprint(mission=True, agents=scenario.team.n_vehicles)
    assert bp is not None


@pytest.mark.unit
def test_a_recorder_that_fails_says_so_in_one_line(tmp_path: Path) -> None:
    from coordinator.recording.stream import RecordingError
    from coordinator.recording.writer import MissionRecordingProcess

    recorder = MissionRecordingProcess(RecordTarget(tmp_path / "x.rrd", recording_id="t"), "optimal")
    recorder.send("no_such_event")
    with pytest.raises(RecordingError, match=r"cannot record to .*x\.rrd: AttributeError") as caught:
        recorder.close()
    assert "\n" not in str(caught.value)
    recorder.close()  # idempotent


@pytest.mark.unit
def test_an_event_that_cannot_travel_fails_in_the_run(tmp_path: Path) -> None:
    from coordinator.recording.writer import MissionRecordingProcess

    recorder = MissionRecordingProcess(RecordTarget(tmp_path / "y.rrd", recording_id="t"), "optimal")
    with pytest.raises((TypeError, AttributeError)):
        recorder.send("stage", lambda: None)
    with pytest.raises(Exception, match="wrote no file"):
        recorder.close()
