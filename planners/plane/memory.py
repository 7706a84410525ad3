"""What planning a plane world needs in memory, before it starts (see :mod:`planners.memory`).

The arrays grow with the threats ``T`` (the Voronoi graph's exposure and clearance checks,
every edge against every threat), the targets ``M`` (every target against every segment of a
UAV's ``k`` paths), ``k`` and the samples ``S`` (each candidate's samples, each link's ``k x k``
pair check) and the team ``N`` (the brute force's partial plans, up to ``k^N``). The clipped
Voronoi graph of ``T`` threats has at most ``2T + 2`` vertices and ``3T + 1`` edges, and a
simple path at most a segment per vertex: the bound takes every path that long.
"""

from __future__ import annotations

from planners.memory import PLAN_OVERHEAD, Tally, chain_plan_bytes, dense_pairs_bytes
from planners.plane.voronoi import DEFAULT_CONNECT, DEFAULT_EXPOSURE_SAMPLES
from planners.plane.world import PlaneWorld

__all__ = ["plane_plan_bytes", "plane_agent_bytes"]

_F = 8
#: A graph node's or edge's Python objects (networkx dictionaries and their attributes).
_GRAPH_ITEM = 1024
#: Heuristics that fall back to the optimum when they find nothing.
_HEURISTICS = ("best-leader", "best-paths")


def _graph_size(world: PlaneWorld) -> tuple[int, int, int]:
    """``(T, V, E)``: threats and the bounds on the graph's vertices and edges."""
    t = int(world.threats.shape[0])
    return t, 2 * t + 2, 3 * t + 1


def _distances(points: int, segments: int) -> int:
    """Peak of :func:`~planners.plane.sensing.point_segment_distance` and the test on its result."""
    return 65 * points * segments


def _graph(t: Tally, world: PlaneWorld) -> None:
    """The shared Voronoi graph: Qhull on the reflected threats, clearance and exposure of every edge."""
    threats, v, e = _graph_size(world)
    m = DEFAULT_EXPOSURE_SAMPLES
    t.spike(200 * 5 * threats + _distances(threats, e))
    t.spike(40 * e * m * threats + 16 * e * m)
    t.hold(_GRAPH_ITEM * (v + e) + _F * 4 * e)


def _vehicle(t: Tally, world: PlaneWorld) -> None:
    """One UAV's candidates: its graph (a copy with start and goal), its ``k`` paths, their samples
    and what they sense; the graph copy and the search's paths go, the candidates stay."""
    threats, v, e = _graph_size(world)
    k, s, targets = int(world.k), int(world.samples), int(world.n_targets)
    nodes = v + 2
    segments = k * (nodes - 1)
    copy = _GRAPH_ITEM * (nodes + e + 2 * (DEFAULT_CONNECT + 2))
    search = k * nodes * (_F * nodes + 100)  # candidate paths the k-shortest-paths search keeps
    t.spike(copy + _distances(threats, v) + search)
    t.spike(copy + 4 * 16 * segments + 32 * k * s + _distances(targets, segments) + 8 * (targets + 1) * k)
    t.hold(16 * k * s + k * targets + 6 * _F * k + 16 * segments)


def _algorithm(world: PlaneWorld, algorithm: str) -> int:
    if algorithm == "brute-force":
        return 0  # its partial plans depend on which pairs are feasible: checked on the built problem
    n, k, s = int(world.n_vehicles), int(world.k), int(world.samples)
    cells = k * k
    sizes, nnz = [k] * n, [cells] * (n - 1)
    names = [algorithm, "optimal"] if algorithm in _HEURISTICS else [algorithm]
    # Every path of a UAV ends at its goal: one endpoint label a set.
    return max(chain_plan_bytes(a, sizes, nnz, samples=s, dims=2, metric="euclidean", labels=[1] * n) for a in names)


def plane_plan_bytes(world: PlaneWorld, algorithm: str) -> int:
    """Peak bytes of planning ``world`` centrally (``simulate``): graph, every UAV's candidates, the
    feasible pairs of every link, then ``algorithm`` (and the optimum a heuristic falls back to).

    Not the brute force's partial plans: how many there are depends on which pairs turn out
    feasible, so :func:`planners.memory.problem_plan_bytes` counts them on the built problem.
    """
    t = Tally()
    _graph(t, world)
    n, k, s = int(world.n_vehicles), int(world.k), int(world.samples)
    for _ in range(n):
        _vehicle(t, world)
    kept, peak = dense_pairs_bytes(k, k, samples=s, dims=2, metric="euclidean")
    for _ in range(n - 1):
        t.spike(peak)
        t.hold(kept)
    t.spike(_algorithm(world, algorithm))
    return t.peak + PLAN_OVERHEAD


def plane_agent_bytes(world: PlaneWorld) -> int:
    """Peak bytes of one UAV's planning in a distributed plane mission: the graph, its own candidates,
    its neighbours' samples from messages and the pairs with each, and a protocol's round."""
    t = Tally()
    _graph(t, world)
    _vehicle(t, world)
    n, k, s = int(world.n_vehicles), int(world.k), int(world.samples)
    t.hold(2 * 4 * 16 * k * s)  # a neighbour's samples on either side, in messages and decoded
    kept, peak = dense_pairs_bytes(k, k, samples=s, dims=2, metric="euclidean")
    t.spike(peak)
    t.hold(2 * kept)
    sizes = [k] * min(n, 2)
    t.spike(max(chain_plan_bytes(a, sizes, [k * k] * (len(sizes) - 1), samples=s, dims=2, metric="euclidean",
                                 labels=[1] * len(sizes)) for a in ("optimal", "best-leader", "best-paths")))
    return t.peak + PLAN_OVERHEAD
