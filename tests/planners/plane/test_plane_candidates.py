"""Candidate sets of the plane world on seeded scenarios, checked by independent brute force."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from planners.plane.candidates import sample_polyline, team_candidates, vehicle_candidates
from planners.plane.returns import LENGTH_BASE, decode_return
from planners.plane.voronoi import voronoi_graph
from planners.plane.world import PlaneWorld, random_world

pytestmark = pytest.mark.unit

SEEDS = list(range(24))
RADIUS_SEEDS = list(range(100, 108))


# ---- independent reference geometry (scalar, loop-based) -------------------------------------

def brute_seg_dist(p, a, b) -> float:
    px, py = float(p[0]), float(p[1])
    ax, ay = float(a[0]), float(a[1])
    bx, by = float(b[0]), float(b[1])
    dx, dy = bx - ax, by - ay
    l2 = dx * dx + dy * dy
    if l2 == 0.0:
        return math.hypot(px - ax, py - ay)
    u = ((px - ax) * dx + (py - ay) * dy) / l2
    u = min(1.0, max(0.0, u))
    return math.hypot(px - (ax + u * dx), py - (ay + u * dy))


def brute_poly_dist(p, line) -> float:
    return min(brute_seg_dist(p, line[i], line[i + 1]) for i in range(len(line) - 1))


def brute_points_at(line, targets):
    """Points at increasing arc lengths along the polyline, walking it once segment by segment."""
    out, i, walked = [], 0, 0.0
    segs = [math.hypot(line[j + 1][0] - line[j][0], line[j + 1][1] - line[j][1]) for j in range(len(line) - 1)]
    for s in targets:
        while i < len(segs) - 1 and walked + segs[i] < s:
            walked += segs[i]
            i += 1
        a, b = line[i], line[i + 1]
        f = 0.0 if segs[i] == 0 else min(1.0, max(0.0, (s - walked) / segs[i]))
        out.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
    return out


def brute_length(line) -> float:
    return sum(math.hypot(line[i + 1][0] - line[i][0], line[i + 1][1] - line[i][1]) for i in range(len(line) - 1))


def brute_cost(line, threats, lam, m=5) -> float:
    total = 0.0
    for i in range(len(line) - 1):
        a, b = line[i], line[i + 1]
        seg = math.hypot(b[0] - a[0], b[1] - a[1])
        rate = 0.0
        for j in range(m):
            f = (j + 0.5) / m
            x, y = a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])
            rate += sum(1.0 / max((x - tx) ** 2 + (y - ty) ** 2, 1e-12) ** 2 for tx, ty in threats)
        total += (1 - lam) * seg + lam * seg * rate / m
    return total


@cache
def world_and_candidates(seed: int, radius: float = 0.0, lam: float = 0.5):
    w = random_world(seed, threat_radius=radius, n_threats=15 + seed % 16, n_targets=10 + seed % 11,
                     threat_weight=lam)
    return w, team_candidates(w)


def all_cases():
    # point threats; threats with radius; radius with lambda = 0 (pure length, so the
    # radius is the only thing keeping paths off the threats)
    return ([(s, 0.0, 0.5) for s in SEEDS] + [(s, 0.35, 0.5) for s in RADIUS_SEEDS]
            + [(s, 0.5, 0.0) for s in RADIUS_SEEDS[:4]])


# ---- paths -----------------------------------------------------------------------------------

@pytest.mark.parametrize("seed,radius,lam", all_cases())
def test_candidates_are_simple_paths_inside_area_avoiding_threats(seed, radius, lam):
    w, team = world_and_candidates(seed, radius, lam)
    x0, x1, y0, y1 = w.area
    assert len(team) == w.n_vehicles
    for n, vc in enumerate(team):
        assert 1 <= vc.k <= w.k
        seen = set()
        for line, nodes in zip(vc.waypoints, vc.nodes):
            assert line.ndim == 2 and line.shape[1] == 2 and line.shape[0] == len(nodes) >= 2
            assert len(set(nodes)) == len(nodes), "repeated graph node"
            pts = {(round(float(x), 9), round(float(y), 9)) for x, y in line}
            assert len(pts) == len(line), "repeated waypoint position"
            assert tuple(line[0]) == tuple(w.starts[n]) and tuple(line[-1]) == tuple(w.goals[n])
            assert np.all(line[:, 0] >= x0 - 1e-9) and np.all(line[:, 0] <= x1 + 1e-9)
            assert np.all(line[:, 1] >= y0 - 1e-9) and np.all(line[:, 1] <= y1 + 1e-9)
            for i in range(len(line) - 1):
                for t, r in zip(w.threats, w.threat_radii):
                    assert brute_seg_dist(t, line[i], line[i + 1]) > r
            key = tuple(nodes)
            assert key not in seen, "duplicate candidate"
            seen.add(key)


@pytest.mark.parametrize("seed,radius,lam", all_cases())
def test_costs_non_decreasing_and_match_formula(seed, radius, lam):
    w, team = world_and_candidates(seed, radius, lam)
    for vc in team:
        assert np.all(np.diff(vc.cost) >= 0)
        for line, c in zip(vc.waypoints, vc.cost):
            assert c == pytest.approx(brute_cost(line.tolist(), w.threats.tolist(), w.threat_weight), rel=1e-9)


@pytest.mark.parametrize("seed,radius,lam", all_cases())
def test_sensing_matches_brute_force(seed, radius, lam):
    w, team = world_and_candidates(seed, radius, lam)
    half = w.sensor_width / 2
    for vc in team:
        assert vc.sensed.shape == (vc.k, w.n_targets) and vc.sensed.dtype == bool
        for i, line in enumerate(vc.waypoints):
            lst = line.tolist()
            expect = [brute_poly_dist(t, lst) <= half for t in w.targets.tolist()]
            assert vc.sensed[i].tolist() == expect
            assert vc.targets[i] == sum(expect)
            assert vc.length[i] == pytest.approx(brute_length(lst), rel=1e-12)


@pytest.mark.parametrize("seed,radius,lam", all_cases())
def test_samples_uniform_front(seed, radius, lam):
    w, team = world_and_candidates(seed, radius, lam)
    s = w.samples
    for n, vc in enumerate(team):
        assert vc.samples.shape == (vc.k, s, 2)
        assert np.array_equal(vc.samples[:, 0], np.repeat(w.starts[n][None], vc.k, axis=0))
        assert np.array_equal(vc.samples[:, -1], np.repeat(w.goals[n][None], vc.k, axis=0))
        for i, line in enumerate(vc.waypoints):
            lst = line.tolist()
            total = brute_length(lst)
            ref = np.array(brute_points_at(lst, [total * t / (s - 1) for t in range(s)]))
            assert np.max(np.abs(vc.samples[i] - ref)) < 1e-9


@pytest.mark.parametrize("seed,radius,lam", all_cases())
def test_returns_encode_targets_then_length(seed, radius, lam):
    w, team = world_and_candidates(seed, radius, lam)
    for vc in team:
        t, length = decode_return(vc.returns)
        assert np.array_equal(t, vc.targets)
        assert np.allclose(length, vc.length, atol=5e-7)
        assert np.all(vc.returns == vc.targets * float(LENGTH_BASE) - np.rint(vc.length * 1e6))
    total = sum(float(vc.returns[0]) for vc in team)
    tt, tl = decode_return(total)
    assert tt == sum(int(vc.targets[0]) for vc in team)
    assert tl == pytest.approx(sum(float(vc.length[0]) for vc in team), abs=2e-6)


def test_arrays_read_only():
    _, team = world_and_candidates(0)
    with pytest.raises(ValueError):
        team[0].samples[0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        team[0].returns[0] = 1.0


def test_smaller_k_is_a_prefix_by_cost():
    w, team = world_and_candidates(3)
    small = PlaneWorld(**{**_fields(w), "k": 7})
    sub = vehicle_candidates(small, 1)
    assert sub.k == 7
    assert np.allclose(sub.cost, team[1].cost[:7])


def _fields(w: PlaneWorld) -> dict:
    return {f: getattr(w, f) for f in ("area", "threats", "targets", "starts", "threat_radii", "goals",
                                      "sensor_width", "min_separation", "max_separation", "k",
                                      "threat_weight", "samples")}


def test_fewer_paths_than_k_returns_all_that_exist():
    w = PlaneWorld(area=(0, 10, 0, 10), threats=[[3, 5], [7, 5]], targets=[[5, 5]],
                   starts=[[4, 0], [5.5, 0]], k=10_000)
    team = team_candidates(w)
    for vc in team:
        assert 1 <= vc.k < 10_000
        assert len(set(vc.nodes)) == vc.k
        assert np.all(np.diff(vc.cost) >= 0)


def test_unreachable_goal_gives_empty_candidate_set():
    # Two wide threat discs close the line y = 5 from side to side.
    w = PlaneWorld(area=(0, 10, 0, 10), threats=[[2, 5], [8, 5]], threat_radii=[5.5, 5.5],
                   targets=[[1, 1], [9, 9]], starts=[[5, 0]], samples=11)
    vc = vehicle_candidates(w, 0)
    assert vc.k == 0
    assert vc.samples.shape == (0, 11, 2)
    assert vc.sensed.shape == (0, 2)
    assert vc.returns.shape == vc.length.shape == vc.cost.shape == vc.targets.shape == (0,)


def test_start_on_voronoi_vertex():
    # The bisector x = 5 of the two threats meets the bottom edge at the middle start.
    w = PlaneWorld(area=(0, 10, 0, 10), threats=[[4, 5], [6, 5]], targets=[[5, 5.3]],
                   starts=[[4, 0], [5, 0], [6, 0]])
    team = team_candidates(w)
    best = team[1].waypoints[0]
    assert best.tolist() == [[5.0, 0.0], [5.0, 10.0]]
    assert team[1].targets[0] == 1
    for vc in team:
        for line in vc.waypoints:
            pts = {(round(float(x), 9), round(float(y), 9)) for x, y in line}
            assert len(pts) == len(line)


def test_degenerate_grid_of_threats():
    threats = [[x, y] for x in (2.5, 5, 7.5) for y in (2.5, 5, 7.5)]
    w = PlaneWorld(area=(0, 10, 0, 10), threats=threats, targets=[[3.75, 5]], starts=[[4, 0], [5, 0], [6, 0]])
    vg = voronoi_graph(w)
    pos = vg.positions
    assert len({(round(x, 6), round(y, 6)) for x, y in pos}) == len(pos)  # merged duplicates
    team = team_candidates(w)
    assert all(vc.k == w.k for vc in team)


def test_sample_polyline_basic():
    line = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 1.0]])
    out = sample_polyline(line, 5)
    assert out.tolist() == [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [3.0, 1.0]]
    with pytest.raises(ValueError, match="^samples:"):
        sample_polyline(line, 1)


def test_paper_setting_gives_every_uav_k_candidates():
    """Paper setting (3 UAVs, k = 50, 20 threats): every UAV gets its k candidates. (How long
    generation takes: make bench, section plane.)"""
    for seed in range(10):
        w = random_world(1000 + seed)
        team = team_candidates(w)
        assert [vc.k for vc in team] == [50, 50, 50]
