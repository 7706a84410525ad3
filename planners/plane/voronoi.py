"""Voronoi graph of the threats, clipped to the area, with threat-weighted edge costs.

Construction (paper Section 2, Example 2: "A Voronoi graph is constructed from the threat
and vehicle locations"):

1. **Clipping by reflection.**  The threats are reflected across the four sides of the
   rectangle and ``scipy.spatial.Voronoi`` is run on the ``5 T`` points.  For any point x
   of the rectangle a reflected threat is never closer than its original, so inside the
   rectangle the cells of the original threats are exactly their Voronoi cells clipped to
   the rectangle, and the ridge between a threat and its own reflection is the part of the
   rectangle's side bounding that cell.  Hence

   * finite ridges between two threats become graph edges, already ending on the sides
     (the infinite ridges of the unclipped diagram are thereby *extended* to the side
     they reach, never dropped);
   * the sides of the rectangle, split at those ends, become *boundary edges*.  They
     keep the graph connected (every clipped component reaches a side) even when the
     threats are few or collinear (two threats already give a graph).

   Coincident vertices (degenerate, co-circular inputs) are merged within
   :data:`MERGE_TOLERANCE`, zero-length ridges dropped.
2. **Edge cost** (after Beard, McLain et al., IEEE T-RA 2002, Voronoi path planning)::

       cost = (1 - lambda) * L + lambda * E,
       E    = L * (1 / m) * sum_{j=1..m} sum_{i=1..T} 1 / d_ij**4,

   with ``L`` the edge length (km), ``d_ij`` the distance (km) from the j-th of ``m``
   sample points (midpoints of ``m`` equal pieces: fractions ``(j - 1/2) / m``; ``m = 3``
   gives the 1/6, 1/2, 5/6 points) to threat i, ``lambda = world.threat_weight``
   (default 0.5) and ``m = DEFAULT_EXPOSURE_SAMPLES = 5``.  Distances are in km, so one
   threat at 1 km costs per km as much as the length term.  Measured on 20 seeded
   :func:`~planners.plane.world.random_world` scenarios (20 threats in 10 km x 10 km) the
   ratio ``E / L`` has median 1.3 on interior edges (10th-90th percentile 0.2-26) and 0.2
   on the sides, so with ``lambda = 0.5`` both terms matter.  ``d**2`` is floored at
   ``1e-12`` km^2.
3. **Threat radii.**  An edge whose segment comes within a threat's radius
   (``distance <= radius``) is removed; for a point threat (radius 0) only an edge
   through the threat itself is.
4. **Start and goal** of a UAV (on the bottom and top sides) are attached per UAV by
   :func:`attach_endpoints` to a copy of the shared graph, so one Voronoi diagram serves
   the whole team.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

import networkx as nx
import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import QhullError, Voronoi, cKDTree

from planners.plane.sensing import point_segment_distance
from planners.plane.world import EDGE_TOLERANCE, PlaneWorld

__all__ = [
    "DEFAULT_CONNECT",
    "DEFAULT_EXPOSURE_SAMPLES",
    "GOAL",
    "MERGE_TOLERANCE",
    "START",
    "VoronoiGraph",
    "attach_endpoints",
    "clipped_voronoi",
    "edge_costs",
    "edge_exposure",
    "segment_clear",
    "voronoi_graph",
]

Array = npt.NDArray[np.float64]

#: Sample points per edge for the exposure integral (midpoint rule).
DEFAULT_EXPOSURE_SAMPLES: int = 5
#: Nearest clear Voronoi vertices joined to a start or goal (besides its side edge).
DEFAULT_CONNECT: int = 3
#: Vertices closer than this (km) are merged.
MERGE_TOLERANCE: float = 1e-9
#: Node labels of the UAV's start and goal in the per-UAV graph.
START: str = "start"
GOAL: str = "goal"

_D2_FLOOR = 1e-12


def clipped_voronoi(
    threats: npt.ArrayLike, area: tuple[float, float, float, float]
) -> tuple[Array, npt.NDArray[np.int64], npt.NDArray[np.bool_]]:
    """Voronoi diagram of the threats clipped to the rectangle, as a planar graph.

    Parameters
    ----------
    threats : array_like, shape (T, 2)
        Distinct points inside the area, ``T >= 2``.
    area : tuple of float
        ``(x_min, x_max, y_min, y_max)``.

    Returns
    -------
    vertices : numpy.ndarray, shape (V, 2)
        Inside the closed rectangle.
    edges : numpy.ndarray of int64, shape (E, 2)
        Vertex index pairs ``i < j``, no duplicates, no zero-length edges.
    boundary : numpy.ndarray of bool, shape (E,)
        True for edges lying on a side of the rectangle.

    Notes
    -----
    O(T log T) (Qhull on ``5 T`` points).  See the module docstring for the reflection
    construction.  Paper Section 2, Example 2.
    """
    p = np.asarray(threats, dtype=np.float64).reshape(-1, 2)
    t = p.shape[0]
    x0, x1, y0, y1 = (float(v) for v in area)
    pts = np.vstack(
        [
            p,
            np.column_stack([2 * x0 - p[:, 0], p[:, 1]]),
            np.column_stack([2 * x1 - p[:, 0], p[:, 1]]),
            np.column_stack([p[:, 0], 2 * y0 - p[:, 1]]),
            np.column_stack([p[:, 0], 2 * y1 - p[:, 1]]),
        ]
    )
    try:
        vor = Voronoi(pts)
    except QhullError:  # pragma: no cover - degenerate input; joggle and retry
        vor = Voronoi(pts, qhull_options="QJ")
    rp = np.asarray(vor.ridge_points, dtype=np.int64)
    rv = np.asarray(vor.ridge_vertices, dtype=np.int64)
    inner = (rp[:, 0] < t) & (rp[:, 1] < t)
    lo, hi = rp.min(axis=1), rp.max(axis=1)
    side = (lo < t) & (hi >= t) & (hi % t == lo)
    keep = (inner | side) & (rv.min(axis=1) >= 0)
    rv, side = rv[keep], side[keep]

    used, inverse = np.unique(rv.ravel(), return_inverse=True)
    verts = vor.vertices[used]
    verts = np.column_stack([np.clip(verts[:, 0], x0, x1), np.clip(verts[:, 1], y0, y1)])
    pairs = inverse.reshape(-1, 2)

    # Merge coincident vertices (degenerate co-circular sites).
    close = np.array(sorted(cKDTree(verts).query_pairs(MERGE_TOLERANCE)), dtype=np.int64).reshape(-1, 2)
    n = verts.shape[0]
    adj = coo_matrix((np.ones(close.shape[0]), (close[:, 0], close[:, 1])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    first = np.full(label.max() + 1, -1, dtype=np.int64)
    for i in range(n - 1, -1, -1):
        first[label[i]] = i
    verts = verts[first]
    pairs = label[pairs]

    nonzero = pairs[:, 0] != pairs[:, 1]
    pairs, side = np.sort(pairs[nonzero], axis=1), side[nonzero]
    pairs, idx = np.unique(pairs, axis=0, return_index=True)
    side = side[idx]
    return verts, pairs.astype(np.int64), side


def edge_exposure(
    a: npt.ArrayLike, b: npt.ArrayLike, threats: npt.ArrayLike, samples: int = DEFAULT_EXPOSURE_SAMPLES
) -> Array:
    """Threat exposure of straight segments: ``L * mean_j sum_i 1 / d_ij**4``.

    Parameters
    ----------
    a, b : array_like, shape (E, 2)
        Segment end points.
    threats : array_like, shape (T, 2)
    samples : int
        ``m``, sample points per segment at fractions ``(j - 1/2) / m``.

    Returns
    -------
    numpy.ndarray, shape (E,)

    Notes
    -----
    O(E m T), one vectorised pass.  Formula of the module docstring (after Beard, McLain
    et al., IEEE T-RA 2002); paper Section 2, Example 2.
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    th = np.asarray(threats, dtype=np.float64).reshape(-1, 2)
    frac = (np.arange(samples) + 0.5) / samples
    pts = a[:, None, :] + frac[None, :, None] * (b - a)[:, None, :]  # (E, m, 2)
    diff = pts[:, :, None, :] - th[None, None, :, :]
    d2 = np.maximum(np.einsum("emtk,emtk->emt", diff, diff), _D2_FLOOR)
    rate = (1.0 / (d2 * d2)).sum(axis=2).mean(axis=1)
    return np.linalg.norm(b - a, axis=1) * rate


def edge_costs(length: npt.ArrayLike, exposure: npt.ArrayLike, threat_weight: float) -> Array:
    """``(1 - lambda) * length + lambda * exposure``.

    Notes
    -----
    O(E).  Module docstring, item 2.
    """
    lam = float(threat_weight)
    return (1.0 - lam) * np.asarray(length, dtype=np.float64) + lam * np.asarray(exposure, dtype=np.float64)


def segment_clear(
    a: npt.ArrayLike, b: npt.ArrayLike, threats: npt.ArrayLike, radii: npt.ArrayLike
) -> npt.NDArray[np.bool_]:
    """True for segments whose distance to every threat exceeds that threat's radius.

    Parameters
    ----------
    a, b : array_like, shape (E, 2)
    threats : array_like, shape (T, 2)
    radii : array_like, shape (T,)

    Returns
    -------
    numpy.ndarray of bool, shape (E,)

    Notes
    -----
    O(E T).  Module docstring, item 3.
    """
    d = point_segment_distance(threats, a, b)  # (T, E)
    r = np.asarray(radii, dtype=np.float64).reshape(-1, 1)
    return np.all(d > r, axis=0)


@dataclass(frozen=True, eq=False)
class VoronoiGraph:
    """The team's shared Voronoi graph (no start or goal attached).

    Attributes
    ----------
    graph : networkx.Graph
        Nodes ``0 .. V-1`` with attribute ``pos`` (tuple); edges with ``length``,
        ``exposure``, ``cost`` and ``boundary`` (bool).  Edges within a threat radius are
        absent.  Treat as read-only; :func:`attach_endpoints` works on a copy.
    positions : numpy.ndarray, shape (V, 2)
        Vertex positions (read-only).
    edges : numpy.ndarray of int64, shape (E, 2)
        All clipped Voronoi edges, including removed ones (for plotting).
    blocked : numpy.ndarray of bool, shape (E,)
        True for edges removed because they come within a threat radius.
    """

    graph: nx.Graph
    positions: Array
    edges: npt.NDArray[np.int64]
    blocked: npt.NDArray[np.bool_]


def _edge_attributes(a: Array, b: Array, world: PlaneWorld, samples: int) -> tuple[Array, Array, Array]:
    length = np.linalg.norm(b - a, axis=1)
    exposure = edge_exposure(a, b, world.threats, samples)
    return length, exposure, edge_costs(length, exposure, world.threat_weight)


def voronoi_graph(world: PlaneWorld, *, exposure_samples: int = DEFAULT_EXPOSURE_SAMPLES) -> VoronoiGraph:
    """Build the clipped, threat-weighted Voronoi graph of a world's threats.

    Parameters
    ----------
    world : PlaneWorld
    exposure_samples : int
        ``m`` of the exposure formula.

    Returns
    -------
    VoronoiGraph

    Notes
    -----
    O(T log T + E (m + 1) T) with E = O(T) edges.  Build once per world and share it
    across UAVs.  Paper Section 2, Example 2.
    """
    verts, edges, boundary = clipped_voronoi(world.threats, world.area)
    a, b = verts[edges[:, 0]], verts[edges[:, 1]]
    clear = segment_clear(a, b, world.threats, world.threat_radii)
    length, exposure, cost = _edge_attributes(a, b, world, exposure_samples)
    g = nx.Graph()
    g.add_nodes_from((i, {"pos": (float(x), float(y))}) for i, (x, y) in enumerate(verts))
    g.add_edges_from(
        (
            int(i),
            int(j),
            {"length": float(length[e]), "exposure": float(exposure[e]), "cost": float(cost[e]),
             "boundary": bool(boundary[e])},
        )
        for e, (i, j) in enumerate(edges)
        if clear[e]
    )
    verts.setflags(write=False)
    return VoronoiGraph(graph=g, positions=verts, edges=edges, blocked=~clear)


def _attach(
    g: nx.Graph,
    vg: VoronoiGraph,
    world: PlaneWorld,
    label: str,
    point: Array,
    n_connect: int,
    samples: int,
) -> None:
    pos = vg.positions
    d = np.linalg.norm(pos - point, axis=1)
    coincident = np.flatnonzero(d <= MERGE_TOLERANCE)
    line_y = point[1]
    neighbours: set[Hashable] = set()
    if coincident.size:
        # The point is a Voronoi vertex: it takes over that vertex's edges.
        v = int(coincident[0])
        if v in g:
            neighbours.update(g.neighbors(v))
            g.remove_node(v)
    else:
        # Split the side edge the point lies on.
        for i, j, data in list(g.edges(data=True)):
            if not data["boundary"]:
                continue
            (xi, yi), (xj, yj) = g.nodes[i]["pos"], g.nodes[j]["pos"]
            if abs(yi - line_y) > EDGE_TOLERANCE or abs(yj - line_y) > EDGE_TOLERANCE:
                continue
            if min(xi, xj) - EDGE_TOLERANCE <= point[0] <= max(xi, xj) + EDGE_TOLERANCE:
                g.remove_edge(i, j)
                neighbours.update((i, j))
    # The nearest vertices off the point's side, whose connection clears every threat.
    off_side = np.abs(pos[:, 1] - line_y) > EDGE_TOLERANCE
    present = np.array([i in g for i in range(pos.shape[0])], dtype=bool)
    order = np.flatnonzero(off_side & present)
    order = order[np.argsort(d[order], kind="stable")]
    if order.size:
        starts = np.repeat(point[None, :], order.size, axis=0)
        ok = segment_clear(starts, pos[order], world.threats, world.threat_radii)
        neighbours.update(int(v) for v in order[ok][:n_connect])
    nb = sorted(neighbours, key=str)
    g.add_node(label, pos=(float(point[0]), float(point[1])))
    if not nb:
        return
    a = np.repeat(point[None, :], len(nb), axis=0)
    b = np.array([g.nodes[v]["pos"] for v in nb], dtype=np.float64)
    clear = segment_clear(a, b, world.threats, world.threat_radii)
    length, exposure, cost = _edge_attributes(a, b, world, samples)
    for e, node in enumerate(nb):
        if clear[e]:
            g.add_edge(label, node, length=float(length[e]), exposure=float(exposure[e]),
                       cost=float(cost[e]), boundary=False)


def attach_endpoints(
    vg: VoronoiGraph,
    world: PlaneWorld,
    vehicle_index: int,
    *,
    n_connect: int = DEFAULT_CONNECT,
    exposure_samples: int = DEFAULT_EXPOSURE_SAMPLES,
) -> nx.Graph:
    """A copy of the shared graph with one UAV's start and goal attached.

    The start (node :data:`START`) is joined to

    * the two ends of the side edge it lies on (that edge is replaced by the two halves),
      or, if it coincides with a Voronoi vertex, to that vertex's neighbours (the vertex is
      replaced by the start);
    * the `n_connect` nearest vertices not on its own side whose straight connection
      clears every threat radius.

    The goal (node :data:`GOAL`) likewise.  New edges get the same cost formula.

    Parameters
    ----------
    vg : VoronoiGraph
        From :func:`voronoi_graph` for the same world; not modified.
    world : PlaneWorld
    vehicle_index : int
        UAV index ``n`` in ``0 .. N-1``.
    n_connect : int
    exposure_samples : int

    Returns
    -------
    networkx.Graph

    Notes
    -----
    O(V + E + V T) per UAV (graph copy, distances, clearance).  Paper Section 2,
    Example 2 ("constructed from the threat and vehicle locations").
    """
    if not 0 <= vehicle_index < world.n_vehicles:
        raise IndexError(f"vehicle_index: {vehicle_index} not in 0..{world.n_vehicles - 1}")
    g = vg.graph.copy()
    start = np.asarray(world.starts[vehicle_index], dtype=np.float64)
    goal = np.asarray(world.goals[vehicle_index], dtype=np.float64)
    _attach(g, vg, world, START, start, n_connect, exposure_samples)
    _attach(g, vg, world, GOAL, goal, n_connect, exposure_samples)
    return g
