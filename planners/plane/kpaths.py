"""k shortest loopless paths (Yen) through a UAV's Voronoi graph.

The paper (Section 2, Example 2) uses Eppstein's k-best paths algorithm; Eppstein's
returns walks, which on an undirected Voronoi graph are mostly back-and-forth repeats of
the best path, so loopless (simple) paths are used instead, via networkx's
``shortest_simple_paths`` (Yen's algorithm with bidirectional Dijkstra spur searches).
"""

from __future__ import annotations

from collections.abc import Hashable
from itertools import islice

import networkx as nx
import numpy as np
import numpy.typing as npt

__all__ = ["k_shortest_paths", "path_cost", "path_polyline"]


def path_cost(graph: nx.Graph, nodes: tuple[Hashable, ...], weight: str = "cost") -> float:
    """Sum of the `weight` attribute along consecutive nodes of a path.

    Notes
    -----
    O(len(nodes)).  Summed left to right.
    """
    return float(sum(graph.edges[u, v][weight] for u, v in zip(nodes[:-1], nodes[1:])))


def path_polyline(graph: nx.Graph, nodes: tuple[Hashable, ...]) -> npt.NDArray[np.float64]:
    """Waypoints (node attribute ``pos``) of a path, shape (len(nodes), 2).

    Notes
    -----
    O(len(nodes)).
    """
    return np.array([graph.nodes[n]["pos"] for n in nodes], dtype=np.float64).reshape(-1, 2)


def k_shortest_paths(
    graph: nx.Graph,
    source: Hashable,
    target: Hashable,
    k: int,
    weight: str = "cost",
) -> tuple[list[tuple[Hashable, ...]], list[npt.NDArray[np.float64]], npt.NDArray[np.float64]]:
    """The k cheapest simple paths from `source` to `target`, in non-decreasing cost.

    Parameters
    ----------
    graph : networkx.Graph
        Undirected, non-negative edge attribute `weight`, node attribute ``pos``.
    source, target : hashable
        Distinct nodes of `graph`.
    k : int
        Maximum number of paths, ``k >= 1``.
    weight : str
        Edge attribute to minimise.

    Returns
    -------
    nodes : list of tuple
        Node sequences, no node repeated.  Fewer than `k` if fewer simple paths exist
        (empty if `target` is unreachable).
    polylines : list of numpy.ndarray, shape (m_i, 2)
        Waypoints of each path.
    costs : numpy.ndarray, shape (K,)
        Path costs recomputed by :func:`path_cost`; ties broken stably after a final
        stable sort that removes last-ulp inversions between Yen's and our summation
        order.

    Notes
    -----
    Yen's algorithm: O(k V (E + V log V)) in the worst case.  Paper Section 2, Example 2
    (decision set of k candidate waypoint paths, k = 50 in the paper).
    """
    if k < 1:
        raise ValueError(f"k: must be at least 1, got {k}")
    try:
        found = [tuple(p) for p in islice(nx.shortest_simple_paths(graph, source, target, weight=weight), k)]
    except nx.NetworkXNoPath:
        found = []
    costs = np.array([path_cost(graph, p, weight) for p in found], dtype=np.float64)
    order = np.argsort(costs, kind="stable")
    found = [found[i] for i in order]
    return found, [path_polyline(graph, p) for p in found], costs[order]
