"""coordinator.central.plane: the plane world (paper Example 2) planned end to end.

The references here are written from the issue and the paper, not from the code under
test: feasibility is re-derived from the waypoints with a plain arc-length walk and
``math.hypot``, sensing with a plain point-to-segment distance, and the optimum of small
candidate problems by ``itertools.product`` enumeration.
"""

from __future__ import annotations

import itertools
import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from coordinator.central.plane import export_problem, format_plane, simulate_plane, write_problem
from planners import CandidateSet, InfeasibleError, explicit_problem, plan_candidates
from planners import InfeasibleError as PlannerInfeasible
from planners.chain_dp import brute_force, chain_dp
from planners.plane.candidates import team_candidates
from planners.plane.returns import LENGTH_BASE
from planners.plane.world import random_world
from scenario import load_scenario
from scenario.errors import ScenarioError
from scenario.plane import plane_world_from_table
from scenario.problems import load_problem, parse_problem, solve
from scenario.world import load_plane_world

pytestmark = pytest.mark.unit

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: Seeded paper-setting scenarios with a feasible plan (32: best leader != optimum).
FEASIBLE_SEEDS = (32, 0, 14, 5)
#: A seeded scenario without any feasible joint plan.
INFEASIBLE_SEED = 4


# --------------------------------------------------------------------------- references


def enumerate_best(sets, lo, hi, metric):
    """(value, choices) by full enumeration; tie: smallest (c_N, ..., c_1); None if infeasible."""

    def sep_ok(a, b):
        if metric == "lateral":
            return all(lo < float(y) - float(x) < hi for x, y in zip(a, b))
        return all(lo < math.hypot(*(np.asarray(q) - np.asarray(p))) < hi for p, q in zip(a, b))

    best = None
    for combo in itertools.product(*(range(len(s[1])) for s in sets)):
        rets = [sets[n][1][c] for n, c in enumerate(combo)]
        if any(r == -math.inf for r in rets):
            continue
        if not all(sep_ok(sets[n][0][combo[n]], sets[n + 1][0][combo[n + 1]]) for n in range(len(sets) - 1)):
            continue
        total = 0.0
        for r in rets:
            total = total + r
        key = (total, tuple(-c for c in reversed(combo)))
        if best is None or key > best[0]:
            best = (key, combo)
    return None if best is None else (best[0][0], tuple(best[1]))


def resample(waypoints, samples):
    """Points at arc-length fractions t/(S-1) by walking the segments (no numpy.interp)."""
    pts = [tuple(map(float, p)) for p in waypoints]
    seg = [math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts, pts[1:])]
    total = sum(seg)
    out = []
    i, walked = 0, 0.0
    for t in range(samples):
        s = total * t / (samples - 1)
        while i < len(seg) - 1 and walked + seg[i] < s:
            walked += seg[i]
            i += 1
        if not seg or seg[i] == 0.0:
            out.append(pts[min(i + 1, len(pts) - 1)] if seg else pts[0])
            continue
        f = min(max((s - walked) / seg[i], 0.0), 1.0)
        a, b = pts[i], pts[i + 1]
        out.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
    return out


def point_polyline_distance(p, waypoints):
    best = math.inf
    pts = [tuple(map(float, q)) for q in waypoints]
    for a, b in zip(pts, pts[1:]):
        dx, dy = b[0] - a[0], b[1] - a[1]
        ll = dx * dx + dy * dy
        f = 0.0 if ll == 0 else min(max(((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / ll, 0.0), 1.0)
        best = min(best, math.hypot(p[0] - a[0] - f * dx, p[1] - a[1] - f * dy))
    return best


def decoded_targets(team_return: float) -> int:
    return math.ceil(team_return / LENGTH_BASE)


# --------------------------------------------------------------------------- generic planners


def _random_sets(rng, metric):
    n = int(rng.integers(1, 5))
    s = int(rng.integers(1, 4))
    sets = []
    for v in range(n):
        k = int(rng.integers(1, 7))
        if metric == "lateral":
            samples = v * 1.0 + rng.uniform(-0.9, 0.9, size=(k, s))
        else:
            base = np.array([v * 1.0, 0.0])
            samples = base + rng.uniform(-0.9, 0.9, size=(k, s, 2))
        returns = rng.integers(0, 4, size=k).astype(np.float64)  # small integers: many ties
        returns[rng.random(k) < 0.15] = -np.inf
        sets.append((samples, returns))
    return sets


@pytest.mark.parametrize("metric", ["lateral", "euclidean"])
def test_chain_dp_equals_brute_force_and_enumeration(metric):
    rng = np.random.default_rng(20240 + len(metric))
    feasible = infeasible = 0
    for _ in range(300):
        raw = _random_sets(rng, metric)
        sets = [CandidateSet(s, r, np.zeros(r.shape[0], dtype=np.int64)) for s, r in raw]
        problem = explicit_problem(sets, 0.2, 2.0, metric)
        ref = enumerate_best(raw, 0.2, 2.0, metric)
        if ref is None:
            infeasible += 1
            with pytest.raises(PlannerInfeasible):
                chain_dp(problem)
            with pytest.raises(PlannerInfeasible):
                brute_force(problem)
            continue
        feasible += 1
        dp, bf = chain_dp(problem), brute_force(problem)
        assert dp.value == bf.value == ref[0]
        assert dp.choices == bf.choices == ref[1]
        for algorithm in ("best-leader", "best-paths"):
            try:
                h = plan_candidates(problem, algorithm)
            except PlannerInfeasible:
                continue
            assert h.team_return <= dp.value
    assert feasible > 50 and infeasible > 10  # both branches exercised


# --------------------------------------------------------------------------- seeded plane worlds


@pytest.fixture(scope="module")
def seeded():
    """seed -> (world, candidates, {algorithm: PlaneResult or None})."""
    out = {}
    for seed in FEASIBLE_SEEDS:
        world = random_world(seed)
        cands = team_candidates(world)
        results = {}
        for algorithm in ("optimal", "brute-force", "best-leader"):
            try:
                results[algorithm] = simulate_plane(world, algorithm, candidates=cands, fallback=False)
            except InfeasibleError:
                results[algorithm] = None
        out[seed] = (world, cands, results)
    return out


@pytest.mark.parametrize("seed", FEASIBLE_SEEDS)
def test_chosen_plan_feasible_at_every_sample(seeded, seed):
    world, _, results = seeded[seed]
    for algorithm, res in results.items():
        if res is None:
            continue
        ours = [resample(u.waypoints, world.samples) for u in res.uavs]
        for n, u in enumerate(res.uavs):
            # the planner's samples are the uniform-front samples of the chosen path
            stored = res.candidates[n].samples[u.choice]
            assert np.allclose(stored, np.array(ours[n]), atol=1e-9, rtol=0)
            assert tuple(stored[0]) == tuple(world.starts[n]) and tuple(stored[-1]) == tuple(world.goals[n])
        for n in range(world.n_vehicles - 1):
            a, b = res.candidates[n].samples[res.uavs[n].choice], res.candidates[n + 1].samples[res.uavs[n + 1].choice]
            for t in range(world.samples):
                d = math.hypot(b[t][0] - a[t][0], b[t][1] - a[t][1])
                assert world.min_separation < d < world.max_separation, (algorithm, n, t, d)


@pytest.mark.parametrize("seed", FEASIBLE_SEEDS)
def test_optimal_matches_brute_force_and_beats_best_leader(seeded, seed):
    world, cands, results = seeded[seed]
    opt, bf, bl = results["optimal"], results["brute-force"], results["best-leader"]
    assert opt is not None and bf is not None
    assert bf.plan.team_return == opt.plan.team_return
    assert bf.choices == opt.choices
    if bl is not None:
        assert bl.plan.team_return <= opt.plan.team_return
        assert decoded_targets(bl.plan.team_return) <= decoded_targets(opt.plan.team_return)
        assert bl.team_targets <= opt.team_targets
    # the chain DP optimum equals an independent enumeration of the 50^3 combinations
    s = [c.samples for c in cands]
    r = [c.returns for c in cands]
    lo, hi = world.min_separation, world.max_separation
    links = []
    for n in range(world.n_vehicles - 1):
        d = np.linalg.norm(s[n][:, None, :, :] - s[n + 1][None, :, :, :], axis=-1)
        links.append(((d > lo) & (d < hi)).all(axis=-1))
    total = (r[0][:, None, None] + r[1][None, :, None]) + r[2][None, None, :]
    total = np.where(links[0][:, :, None] & links[1][None, :, :], total, -np.inf)
    assert total.max() == opt.plan.team_return
    assert total[opt.choices] == opt.plan.team_return


@pytest.mark.parametrize("seed", FEASIBLE_SEEDS)
def test_sensing_and_totals_match_direct_check(seeded, seed):
    world, _, results = seeded[seed]
    res = results["optimal"]
    half = world.sensor_width / 2
    union: set[int] = set()
    team = 0
    length = 0.0
    for u in res.uavs:
        dist = [point_polyline_distance(tuple(p), u.waypoints) for p in world.targets]
        direct = {j for j, d in enumerate(dist) if d <= half}
        borderline = {j for j, d in enumerate(dist) if abs(d - half) < 1e-9}
        assert direct ^ set(u.targets) <= borderline
        union |= set(u.targets)
        team += len(u.targets)
        seg = np.diff(np.asarray(u.waypoints), axis=0)
        assert math.isclose(u.length_km, float(np.hypot(seg[:, 0], seg[:, 1]).sum()), rel_tol=1e-12)
        length += u.length_km
    assert res.team_targets == team == decoded_targets(res.plan.team_return)
    assert res.distinct_targets == len(union)
    assert math.isclose(res.total_length_km, length, rel_tol=1e-12)
    # the encoded team return is targets * 2**34 - total length in mm (rounded per UAV)
    mm = sum(round(u.length_km * 1e6) for u in res.uavs)
    assert res.plan.team_return == team * LENGTH_BASE - mm


@pytest.mark.parametrize("seed", FEASIBLE_SEEDS[:2])
def test_exported_problem_resolves_to_same_plan(seeded, seed, tmp_path):
    world, cands, results = seeded[seed]
    data = export_problem(world, cands)
    assert list(data) == ["kind", "encoding", "metric", "min_separation", "max_separation", "vehicles"]
    assert data["kind"] == "candidates" and data["metric"] == "euclidean"
    assert len(data["vehicles"]) == world.n_vehicles
    first = data["vehicles"][0]["candidates"][0]
    assert set(first) == {"samples", "return"} and len(first["samples"]) == world.samples
    path = write_problem(tmp_path / "p.json", world, cands)
    problem = load_problem(path)
    again = parse_problem(json.loads(json.dumps(data)), "mem")
    for algorithm in ("optimal", "brute-force", "best-leader"):
        want = results[algorithm]
        for p in (problem, again):
            if want is None:
                with pytest.raises(InfeasibleError):
                    solve(p, algorithm)
                continue
            plan = solve(p, algorithm)
            assert plan.team_return == want.plan.team_return
            assert tuple(plan.choices) == want.choices


def test_infeasible_scenario_and_fallback():
    world = random_world(INFEASIBLE_SEED)
    cands = team_candidates(world)
    for algorithm in ("optimal", "brute-force", "best-leader"):
        with pytest.raises(InfeasibleError) as err:
            simulate_plane(world, algorithm, candidates=cands)
        assert err.value.exit_status == 3 and "\n" not in str(err.value)
    # a scenario where best leader fails but a plan exists: the fallback is recorded
    world = random_world(2)
    with pytest.raises(InfeasibleError):
        simulate_plane(world, "best-leader", fallback=False)
    res = simulate_plane(world, "best-leader")
    opt = simulate_plane(world, "optimal", candidates=res.candidates)
    assert res.plan.fallback == "optimal" and res.algorithm == "best-leader"
    assert res.plan.team_return == opt.plan.team_return


def test_unknown_algorithm_is_a_scenario_error():
    with pytest.raises(ScenarioError) as err:
        simulate_plane(random_world(0), "nope")
    assert err.value.key == "algorithm"


def test_report_and_json(seeded):
    world, _, results = seeded[FEASIBLE_SEEDS[0]]
    res = results["optimal"]
    doc = json.loads(json.dumps(res.to_json(), allow_nan=False))
    assert doc["choices"] == list(res.choices)
    assert doc["team_targets"] == res.team_targets
    assert [u["targets"] for u in doc["uavs"]] == [list(u.targets) for u in res.uavs]
    assert set(doc["timings_s"]) == {"candidates", "problem", "plan", "total"}
    text = format_plane(res)
    assert "team" in text and f"{res.team_targets}" in text
    assert text.count("waypoints:") == world.n_vehicles


@pytest.mark.parametrize("name", ["plane.toml", "plane_explicit.toml"])
def test_examples_load_and_plan(name):
    scenario = load_scenario(EXAMPLES / name)
    assert scenario.world == "plane"
    world = load_plane_world(scenario)
    res = simulate_plane(world, "optimal")
    assert res.team_targets > 0 and len(res.uavs) == world.n_vehicles
    # the same plan when planned again (planning times, paper setting: make bench, section plane)
    again = simulate_plane(load_plane_world(scenario), "optimal")
    assert (again.choices, again.team_targets, again.plan.team_return) == (
        res.choices, res.team_targets, res.plan.team_return)


# --------------------------------------------------------------------------- bad input


EXPLICIT = {
    "area": [0.0, 6.0, 0.0, 6.0],
    "threats": [[1.5, 2.0], [4.5, 1.8], [3.0, 3.2]],
    "targets": [[2.2, 1.0], [3.0, 2.1]],
    "starts": [[2.5, 0.0], [3.5, 0.0]],
    "k": 5,
}


def _bad(**change):
    data = dict(EXPLICIT)
    for k, v in change.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    return data


@pytest.mark.parametrize(
    ("data", "key"),
    [
        (_bad(targets=[[2.0, 1.0], [7.0, 1.0]]), "plane.targets"),
        (_bad(starts=[[2.5, 0.0], [6.5, 0.0]]), "plane.starts"),
        (_bad(starts=[[2.5, 0.0], [3.5, -1.0]]), "plane.starts"),
        (_bad(threats=[[1.0, 1.0]]), "plane.threats"),
        (_bad(k=0), "plane.k"),
        (_bad(k=2.5), "plane.k"),
        (_bad(area=None), "plane.area"),
        (_bad(sensor_width=-1.0), "plane.sensor_width"),
        (_bad(max_separation=0.1), "plane.max_separation"),
        (_bad(speed=3.0), "plane.speed"),
        (_bad(random={"seed": 1}), "plane.area"),
        ({"random": {"seed": 1, "n_threats": 1}}, "plane.random.n_threats"),
        ({"random": {"seed": 1, "n_vehicles": 20}}, "plane.random.n_vehicles"),
        ({"random": {"seed": -1}}, "plane.random.seed"),
        ({"random": {}}, "plane.random.seed"),
        ({"random": {"seed": 1, "colour": 2}}, "plane.random.colour"),
        ({"random": {"seed": 1}, "k": 0}, "plane.k"),
        ({"random": 3}, "plane.random"),
    ],
)
def test_bad_plane_table_names_the_key(data, key):
    with pytest.raises(ScenarioError) as err:
        plane_world_from_table(data, "s.toml")
    e = err.value
    assert e.key == key, str(e)
    assert e.exit_status == 2
    assert "\n" not in str(e) and str(e).startswith(f"s.toml: {key}: ")


def test_bad_plane_file_through_the_scenario_loader(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(
        textwrap.dedent(
            """
            [plane]
            area = [0.0, 6.0, 0.0, 6.0]
            threats = [[1.5, 2.0], [4.5, 1.8]]
            targets = [[2.2, 1.0], [3.0, 9.0]]
            starts = [[2.5, 0.0], [3.5, 0.0]]
            """
        )
    )
    with pytest.raises(ScenarioError) as err:
        load_plane_world(load_scenario(path))
    assert err.value.key == "plane.targets"
    assert str(err.value).startswith(f"{path}: plane.targets: target 1")


def test_lattice_scenario_is_refused():
    scenario = load_scenario(EXAMPLES / "scenario.toml") if (EXAMPLES / "scenario.toml").exists() else None
    if scenario is None:
        pytest.skip("no lattice example")
    with pytest.raises(ScenarioError):
        load_plane_world(scenario)
