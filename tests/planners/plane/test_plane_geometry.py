"""Distances, sensing, the clipped Voronoi graph, exposure and endpoint attachment."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from planners.plane.kpaths import k_shortest_paths
from planners.plane.sensing import (
    path_length,
    point_polyline_distance,
    point_segment_distance,
    polylines_distance,
    sensed_by_polyline,
)
from planners.plane.voronoi import (
    GOAL,
    START,
    attach_endpoints,
    clipped_voronoi,
    edge_costs,
    edge_exposure,
    voronoi_graph,
)
from planners.plane.world import PlaneWorld, random_world

pytestmark = pytest.mark.unit


def ref_dist(p, a, b):
    # distance via dense parameter sampling plus the end points: an upper bound that is
    # tight to ~1e-6 for these segment sizes
    u = np.linspace(0, 1, 200_001)
    q = a[None] + u[:, None] * (b - a)[None]
    return np.min(np.hypot(q[:, 0] - p[0], q[:, 1] - p[1]))


def test_point_segment_distance_against_dense_sampling():
    rng = np.random.default_rng(0)
    p = rng.uniform(-2, 2, size=(20, 2))
    a = rng.uniform(-2, 2, size=(6, 2))
    b = rng.uniform(-2, 2, size=(6, 2))
    b[0] = a[0]  # degenerate segment
    d = point_segment_distance(p, a, b)
    assert d.shape == (20, 6)
    for i in range(20):
        for j in range(6):
            assert d[i, j] == pytest.approx(ref_dist(p[i], a[j], b[j]), abs=1e-6)


def test_polyline_distances_and_sensing():
    line = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0]])
    pts = np.array([[2.0, 1.0], [5.0, 1.5], [4.0, 3.5], [-1.0, 0.0], [2.0, 0.5]])
    d = point_polyline_distance(pts, line)
    assert d.tolist() == pytest.approx([1.0, 1.0, 0.5, 1.0, 0.5])
    assert sensed_by_polyline(pts, line, 1.0).tolist() == [False, False, True, False, True]
    assert sensed_by_polyline(pts, line, 2.0).tolist() == [True] * 5
    many = polylines_distance(pts, [line, line[::-1], np.array([[0.0, 0.0], [0.0, 1.0]])])
    assert many.shape == (3, 5)
    assert np.allclose(many[0], d) and np.allclose(many[1], d)
    assert np.allclose(many[2], [2.0, math.hypot(5, 0.5), math.hypot(4, 2.5), 1.0, 2.0])
    assert path_length(line) == 7.0


@pytest.mark.parametrize("seed", range(20))
def test_clipped_voronoi_properties(seed):
    w = random_world(seed, n_threats=5 + seed)
    v, e, boundary = clipped_voronoi(w.threats, w.area)
    x0, x1, y0, y1 = w.area
    assert np.all((v[:, 0] >= x0) & (v[:, 0] <= x1) & (v[:, 1] >= y0) & (v[:, 1] <= y1))
    assert np.all(e[:, 0] < e[:, 1]) and len({tuple(r) for r in e}) == len(e)
    th = w.threats
    for (i, j), side in zip(e, boundary):
        for f in (0.25, 0.5, 0.75):
            q = v[i] + f * (v[j] - v[i])
            d = np.sort(np.hypot(*(th - q).T))
            if side:  # on a side of the rectangle
                assert min(abs(q[0] - x0), abs(q[0] - x1), abs(q[1] - y0), abs(q[1] - y1)) < 1e-9
            else:  # equidistant from its two nearest threats: a Voronoi ridge
                assert d[1] - d[0] < 1e-7
    # the sides are covered exactly by the boundary edges
    per = 2 * ((x1 - x0) + (y1 - y0))
    side_len = np.linalg.norm(v[e[boundary, 0]] - v[e[boundary, 1]], axis=1).sum()
    assert side_len == pytest.approx(per, rel=1e-9)
    # every interior point is near the graph: the Voronoi graph is connected
    g = nx.Graph(e.tolist())
    assert nx.is_connected(g)


def test_exposure_and_cost_formula():
    a, b = np.array([[0.0, 0.0]]), np.array([[2.0, 0.0]])
    th = np.array([[1.0, 1.0], [0.0, 2.0]])
    m = 4
    expect = 0.0
    for j in range(m):
        x = 2.0 * (j + 0.5) / m
        expect += sum(1.0 / ((x - tx) ** 2 + ty**2) ** 2 for tx, ty in th) / m
    expect *= 2.0
    assert edge_exposure(a, b, th, m)[0] == pytest.approx(expect, rel=1e-12)
    assert edge_costs([2.0], [expect], 0.25)[0] == pytest.approx(0.75 * 2.0 + 0.25 * expect)
    assert edge_costs([2.0], [expect], 0.0)[0] == 2.0


def test_graph_edge_attributes_and_radius_removal():
    w = random_world(7, threat_radius=0.5, n_threats=25)
    vg = voronoi_graph(w)
    assert vg.blocked.any()
    for i, j, data in vg.graph.edges(data=True):
        p, q = np.array(vg.graph.nodes[i]["pos"]), np.array(vg.graph.nodes[j]["pos"])
        assert data["length"] == pytest.approx(np.linalg.norm(q - p))
        assert data["cost"] == pytest.approx((1 - w.threat_weight) * data["length"] + w.threat_weight * data["exposure"])
        d = point_segment_distance(w.threats, p[None], q[None])[:, 0]
        assert np.all(d > w.threat_radii)
    n_clear = int((~vg.blocked).sum())
    assert vg.graph.number_of_edges() == n_clear


def test_attach_endpoints_does_not_modify_shared_graph():
    w = random_world(2)
    vg = voronoi_graph(w)
    before = (vg.graph.number_of_nodes(), vg.graph.number_of_edges())
    g = attach_endpoints(vg, w, 1)
    assert (vg.graph.number_of_nodes(), vg.graph.number_of_edges()) == before
    assert g.nodes[START]["pos"] == tuple(w.starts[1]) and g.nodes[GOAL]["pos"] == tuple(w.goals[1])
    assert 2 <= g.degree[START] and 2 <= g.degree[GOAL]
    with pytest.raises(IndexError):
        attach_endpoints(vg, w, 3)


def test_k_shortest_paths_on_small_graph():
    g = nx.Graph()
    for n, p in {"s": (0, 0), "a": (1, 1), "b": (1, -1), "t": (2, 0), "c": (5, 5)}.items():
        g.add_node(n, pos=p)
    g.add_edge("s", "a", cost=1.0)
    g.add_edge("a", "t", cost=1.0)
    g.add_edge("s", "b", cost=1.5)
    g.add_edge("b", "t", cost=1.5)
    g.add_edge("a", "b", cost=0.1)
    nodes, lines, costs = k_shortest_paths(g, "s", "t", 10)
    assert nodes == [("s", "a", "t"), ("s", "b", "a", "t"), ("s", "a", "b", "t"), ("s", "b", "t")]
    assert costs.tolist() == pytest.approx([2.0, 2.6, 2.6, 3.0])
    assert lines[0].tolist() == [[0, 0], [1, 1], [2, 0]]
    assert k_shortest_paths(g, "s", "c", 3)[0] == []
    with pytest.raises(ValueError, match="^k: "):
        k_shortest_paths(g, "s", "t", 0)


def test_two_threats_and_collinear_threats_give_paths():
    for threats in ([[3.0, 5.0], [7.0, 5.0]], [[2.0, 5.0], [5.0, 5.0], [8.0, 5.0]]):
        w = PlaneWorld(area=(0, 10, 0, 10), threats=threats, targets=[], starts=[[4.5, 0]], k=5)
        vg = voronoi_graph(w)
        g = attach_endpoints(vg, w, 0)
        assert nx.has_path(g, START, GOAL)
