"""What the plane world prints: one decoded team return everywhere, infeasibility with what to
relax, and an exported problem written wherever it is asked for."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _cli import one_line_error, run

from coordinator.central.plane import simulate_plane, write_problem
from coordinator.cli.output import format_plane_mission
from coordinator.mission.plane_report import PlaneMissionReport
from coordinator.mission.stage_clock import StageRecord
from planners import InfeasibleError
from scenario import load_scenario
from scenario.errors import ScenarioError
from scenario.problems import parse_problem
from scenario.world import load_plane_world

pytestmark = pytest.mark.unit

EXPLICIT = Path(__file__).resolve().parents[2] / "examples" / "plane_explicit.toml"
#: The explicit example's optimum, decoded as every command prints it.
TEAM_RETURN = "8 targets, 14.850 km"


def _variant(path: Path, *changes: tuple[str, str]) -> Path:
    """The explicit example with each ``(old, new)`` text replaced, written to ``path``."""
    text = EXPLICIT.read_text()
    for old, new in changes:
        assert old in text
        text = text.replace(old, new)
    path.write_text(text)
    return path


def _world(path: Path = EXPLICIT):  # noqa: ANN202 - PlaneWorld
    return load_plane_world(load_scenario(path))


def test_simulate_plan_and_mission_print_one_decoded_team_return(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    exported = tmp_path / "p.json"
    code, simulated, _ = run(capsys, "simulate", EXPLICIT, "--export-problem", exported)
    assert code == 0
    code, planned, _ = run(capsys, "plan", exported)
    assert code == 0
    want = f"team return     {TEAM_RETURN}"
    assert want in simulated.splitlines()
    assert f"team return    {TEAM_RETURN}" in planned.splitlines()
    encoded = str(int(simulate_plane(_world(), "optimal").plan.team_return))
    assert encoded not in simulated and encoded[:4] not in planned
    code, out, _ = run(capsys, "plan", exported, "--json")
    doc = json.loads(out)
    assert (doc["team_targets"], round(doc["total_length_km"], 3)) == (8, 14.85)


def test_a_plane_mission_prints_the_same_team_return() -> None:
    world = _world()
    result = simulate_plane(world, "optimal")
    report = PlaneMissionReport("optimal", "memory", "m", list(result.choices), result, StageRecord(0, 0.0),
                                {}, {}, 0.0, 0.0, plane=world, candidates=result.candidates)
    assert f"team return: decentralised {TEAM_RETURN}; centralised {TEAM_RETURN}" in format_plane_mission(report)


def test_plane_encoding_is_checked() -> None:
    base = {"kind": "candidates", "metric": "lateral", "min_separation": 0, "max_separation": 2,
            "vehicles": [{"candidates": [{"samples": [0, 1], "return": 2.5}]}]}
    assert parse_problem(base, "p.json").encoding == "number"
    with pytest.raises(ScenarioError) as info:
        parse_problem({**base, "encoding": "plane"}, "p.json")
    assert str(info.value).startswith("p.json: vehicles[0].candidates[0].return: 2.5 is not a plane return")
    with pytest.raises(ScenarioError) as info:
        parse_problem({**base, "encoding": "km"}, "p.json")
    assert info.value.key == "encoding"


def test_export_creates_missing_folders(tmp_path: Path) -> None:
    world = _world()
    cands = simulate_plane(world, "optimal").candidates
    out = write_problem(tmp_path / "out" / "deep" / "p.json", world, cands)
    assert json.loads(out.read_text())["encoding"] == "plane"
    (tmp_path / "file").write_text("")
    with pytest.raises(ScenarioError) as info:
        write_problem(tmp_path / "file" / "p.json", world, cands)
    assert info.value.key == "--export-problem" and "is a file, not a folder" in str(info.value)


def test_too_few_candidates_says_raise_k(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # With a band of (0.2, 1.05) km the UAVs' cheapest paths are too far apart somewhere;
    # other candidates are close enough.
    one = _variant(tmp_path / "one.toml", ("max_separation = 2.0", "max_separation = 1.05"), ("k = 10", "k = 1"))
    with pytest.raises(InfeasibleError) as info:
        simulate_plane(_world(one), "optimal")
    msg = str(info.value)
    assert msg.startswith("optimal: no feasible joint plan: none of the 1 x 1 pairs of candidate paths of UAVs 1 "
                          "and 2 stays inside the separation band (0.2, 1.05) km at all 101 samples: "), msg
    assert "raise plane.k (now 1)" in msg and "plane.max_separation" in msg
    code, _, err = run(capsys, "simulate", one, "--algorithm", "best-leader")
    line = one_line_error(err)
    assert code == 3 and "the exact optimum finds no feasible joint plan either" in line and "plane.k" in line
    ten = _variant(tmp_path / "ten.toml", ("max_separation = 2.0", "max_separation = 1.05"))
    assert simulate_plane(_world(ten), "optimal").team_targets == 8


def test_starts_outside_the_band_say_widen_it_or_move_them(tmp_path: Path) -> None:
    world = _world(_variant(tmp_path / "tight.toml", ("max_separation = 2.0", "max_separation = 0.5")))
    with pytest.raises(InfeasibleError) as info:
        simulate_plane(world, "optimal")
    msg = str(info.value)
    assert "UAVs 1 and 2 start 1 km apart, outside the separation band (0.2, 0.5) km" in msg, msg
    assert "plane.max_separation" in msg and "plane.starts" in msg and "plane.k" not in msg


def test_one_uav_plane_world_reads_one_uav() -> None:
    from coordinator.central.plane import format_plane
    from planners.plane.world import random_world

    text = format_plane(simulate_plane(random_world(0, n_vehicles=1), "optimal"))
    assert text.splitlines()[1].startswith("world           1 UAV, 20 threats, 15 targets, "), text
