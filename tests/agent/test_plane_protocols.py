"""The same protocol code on the plane world (Example 2): explicit candidate geometry in
messages, Euclidean separation, one decision per UAV. Fault-free, every protocol must
return exactly the centralised choice over the same candidate sets."""

from __future__ import annotations

import numpy as np
import pytest

from agent.plane_world import PlaneWorld
from coordinator.central.plane import plane_problem
from coordinator.mission import MemoryTeam, SpawnedTeam, TeamSetup, fly
from planners import InfeasibleError, plan_candidates
from planners.plane.world import random_world
from scenario.world import PlaneTeam

PLANNING_KINDS = {"chain_forward", "chain_backward", "leader_sweep", "leader_sums", "restart"}


def _choice(world: PlaneWorld, plan: np.ndarray) -> int:
    hits = np.flatnonzero(np.all(np.isclose(world.samples, plan[None]), axis=(1, 2)))
    assert hits.size >= 1
    return int(hits[0])


@pytest.mark.memory
@pytest.mark.parametrize("algorithm", ["optimal", "best-leader", "best-paths"])
@pytest.mark.parametrize("seed", range(12))
def test_plane_protocols_equal_centralised(algorithm: str, seed: int) -> None:
    pw = random_world(seed, n_vehicles=3, n_threats=15, n_targets=12, k=12)
    team = PlaneTeam.of(pw)
    cands = team.candidates
    if any(c.k == 0 for c in cands):
        pytest.skip("a UAV has no candidate path in this world")
    problem = plane_problem(pw, cands)
    try:
        ref = plan_candidates(problem, algorithm)
    except InfeasibleError:
        ref = None
    if ref is None and algorithm != "optimal":
        try:
            ref = plan_candidates(problem, "optimal")  # the protocols fall back, as simulate does
        except InfeasibleError:
            ref = None
    worlds = [PlaneWorld(c, pw.min_separation, pw.max_separation) for c in cands]
    result = fly(MemoryTeam(algorithm=algorithm), TeamSetup(team, 1, mission="plane"), algorithm, budget_s=1.0)
    rec = result.records[0]
    if ref is None:
        # Nothing feasible: no agent can commit a plan; every one flies its contingency.
        assert all(rec.contingency.values())
        return
    assert not any(rec.contingency.values()), rec.detail
    got = tuple(_choice(worlds[n], rec.plans[n]) for n in range(3))
    assert got == ref.choices
    kinds = result.netsim["kinds"]["per_stage"]["0"]
    fell_back = sum(a["counters"].get("fallback", 0) for a in result.agents)
    if not fell_back:
        per_link = {"optimal": 2, "best-paths": 2, "best-leader": 4}[algorithm]
        assert sum(v for k, v in kinds.items() if k in PLANNING_KINDS) == per_link * 2


@pytest.mark.parametrize("transport", [pytest.param("memory", marks=pytest.mark.memory),
                                       pytest.param("zenoh", marks=pytest.mark.processes)])
def test_plane_mission_matches_centralised(transport: str) -> None:
    """`coopsearch mission PLANE.toml`: agents compute their own candidates; the choices match."""
    import os
    from pathlib import Path

    from coordinator.mission.run import run_mission
    from scenario import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parents[2] / "examples" / "plane.toml")
    report = run_mission(scenario, "best-leader", team=MemoryTeam() if transport == "memory" else SpawnedTeam())
    j = report.to_json()
    assert j["matches_centralised"], j
    assert j["choices"] == j["centralised"]["choices"]
    for pid in [p for p in [j["processes"].get("netsim"), *j["processes"].get("agents", [])] if p]:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
