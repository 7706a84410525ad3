"""The Team seam and the world adapter: one mission loop, one autopilot rule, for both worlds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.worlds import own_world
from coordinator.cli import main
from coordinator.mission import MemoryTeam, TeamSetup, fly
from netsim.transport import Node
from planners.plane.world import random_world
from scenario import load_scenario
from scenario.world import LatticeTeam, PlaneTeam, team_world

ROOT = Path(__file__).resolve().parents[2]


class SilentAgentTeam(MemoryTeam):
    """A memory team whose agent ``silent`` is cut off before the first stage (it never commits)."""

    def __init__(self, silent: int, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.silent = silent

    def await_ready(self, clock, timeout_s: float) -> float:  # noqa: ANN001 - StageClock
        started = super().await_ready(clock, timeout_s)
        assert self.net is not None
        self.net.crash(Node.agent(self.silent))
        return started


@pytest.mark.memory
def test_a_silent_plane_uav_flies_what_its_agent_would() -> None:
    """The coordinator's stand-in for a UAV that never commits is its agent's own contingency:
    in the plane, the cheapest candidate path (not its start held in place)."""
    team = PlaneTeam.of(random_world(4, n_vehicles=3, n_threats=12, n_targets=10, k=8))
    if any(c.k == 0 for c in team.candidates):
        pytest.skip("a UAV has no candidate path in this world")
    flight = fly(SilentAgentTeam(1), TeamSetup(team, 1), "optimal", budget_s=1.0)
    rec = flight.records[0]
    assert rec.missing == [1]
    agent = own_world(team, 1)
    assert np.array_equal(rec.plans[1], agent.straight(team.starts[1]))
    assert np.array_equal(rec.plans[1], team.candidates[1].samples[0])


@pytest.mark.memory
def test_a_silent_lattice_uav_flies_straight_on() -> None:
    team = team_world(load_scenario(ROOT / "examples" / "scenario.toml", stages=4))
    assert isinstance(team, LatticeTeam)
    flight = fly(SilentAgentTeam(2), TeamSetup(team, 4), "optimal", budget_s=1.0)
    start = int(team.starts[2, 0])
    assert [int(x) for x in flight.trajectory[:, 2]] == [start] * 5
    agent = own_world(team, 2)
    for rec in flight.records:
        assert np.array_equal(rec.plans[2], agent.straight(team.starts[2]))


@pytest.mark.unit
def test_the_autopilot_rule_is_the_agents(tmp_path: Path) -> None:
    """Before any plan and after one, the coordinator's rule and the agent's give the same path."""
    for path in (ROOT / "examples" / "scenario.toml", ROOT / "examples" / "plane.toml"):
        team = team_world(load_scenario(path))
        for i in range(team.n_vehicles):
            agent = own_world(team, i)
            first = team.contingency(i)
            assert np.array_equal(first, agent.straight(team.starts[i]))
            assert np.array_equal(team.roll(first, 1), agent.roll(first, 1))


@pytest.mark.memory
def test_an_infeasible_plane_mission_keeps_its_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No feasible centralised plan: the mission still flies (every UAV on its contingency) and
    reports, with no centralised plan to compare."""
    tight = tmp_path / "tight.toml"
    tight.write_text((ROOT / "examples" / "plane.toml").read_text().replace("max_separation = 2.0",
                                                                           "max_separation = 0.25"))
    assert main(["mission", str(tight), "--in-memory", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["world"]["kind"] == "plane" and report["centralised"] is None
    assert report["matches_centralised"] is False
    assert report["contingency"] == [0, 1, 2]
