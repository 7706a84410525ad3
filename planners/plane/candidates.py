"""Per-UAV candidate sets of the plane world: the decision set U of paper Example 2.

Each UAV's decision set is its k cheapest simple Voronoi paths (look-ahead L = 1: one
decision is a whole waypoint path).  For the team constraints every path is sampled at S
common time instants under the *uniform front*: every UAV flies its whole path in the
same time at its own constant speed, so instant ``t`` (``t = 0 .. S-1``) is the point at
arc-length fraction ``t / (S - 1)`` of each path (first sample = start, last = goal).

Each candidate's scalar ``return`` encodes the lexicographic objective exactly (see
:mod:`planners.plane.returns`)::

    return = targets_sensed * 2**34 - round(length_km * 1e6)

so maximising the summed return over the team maximises the targets sensed (a target
seen by several UAVs counting for each) and, among equal counts, minimises the total
length in millimetres.  ``decode_return`` inverts it, also for team sums.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planners.plane.kpaths import k_shortest_paths
from planners.plane.returns import decode_return, encode_return
from planners.plane.sensing import path_lengths, sensed_by_polylines
from planners.plane.voronoi import (
    DEFAULT_CONNECT,
    DEFAULT_EXPOSURE_SAMPLES,
    GOAL,
    START,
    VoronoiGraph,
    attach_endpoints,
    voronoi_graph,
)
from planners.plane.world import PlaneWorld

__all__ = [
    "VehicleCandidates",
    "decode_return",
    "encode_return",
    "sample_polyline",
    "sample_polylines",
    "team_candidates",
    "vehicle_candidates",
]

Array = npt.NDArray[np.float64]


def sample_polyline(polyline: npt.ArrayLike, samples: int) -> Array:
    """Points at equal arc-length fractions ``t / (S - 1)``, ``t = 0 .. S-1``.

    Parameters
    ----------
    polyline : array_like, shape (m, 2)
        ``m >= 1`` waypoints.
    samples : int
        ``S >= 2``.

    Returns
    -------
    numpy.ndarray, shape (S, 2)
        First row is the first waypoint, last row the last; consecutive rows are
        ``length / (S - 1)`` apart along the path.  A zero-length path repeats its point.

    Notes
    -----
    O(m + S) (``numpy.interp`` on the cumulative length).  Uniform-front time sampling
    of paper Section 2, Example 2 ("sampling the waypoint path along constant intervals
    in time").
    """
    line = np.asarray(polyline, dtype=np.float64).reshape(-1, 2)
    if samples < 2:
        raise ValueError(f"samples: must be at least 2, got {samples}")
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    total = cum[-1]
    if total <= 0.0:
        return np.repeat(line[:1], samples, axis=0)
    s = total * np.linspace(0.0, 1.0, samples)
    out = np.column_stack([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])])
    out[0], out[-1] = line[0], line[-1]
    return out


def sample_polylines(polylines: Sequence[npt.ArrayLike], samples: int) -> Array:
    """:func:`sample_polyline` of each path, stacked to shape (K, S, 2).

    Notes
    -----
    O(sum_i m_i + K S).
    """
    if not polylines:
        return np.zeros((0, samples, 2))
    return np.stack([sample_polyline(p, samples) for p in polylines])


@dataclass(frozen=True, eq=False)
class VehicleCandidates:
    """The K candidate paths of one UAV (K <= world.k), in non-decreasing graph cost.

    Attributes
    ----------
    vehicle : int
        UAV index n.
    nodes : tuple of tuple
        Graph node sequence of each path (``"start"``, Voronoi vertex ids, ``"goal"``).
    waypoints : tuple of numpy.ndarray, shape (m_i, 2)
        Waypoint polyline of each path, start to goal.
    samples : numpy.ndarray, shape (K, S, 2)
        Position at each common time instant (uniform front).
    sensed : numpy.ndarray of bool, shape (K, M)
        ``sensed[i, j]``: path i comes within ``w / 2`` of target j.
    targets : numpy.ndarray of int64, shape (K,)
        ``sensed.sum(axis=1)``.
    length : numpy.ndarray, shape (K,)
        Path length in km.
    cost : numpy.ndarray, shape (K,)
        Graph cost (length / threat-exposure blend), non-decreasing.
    returns : numpy.ndarray, shape (K,)
        Exact lexicographic return ``targets * 2**34 - round(length * 1e6)``.
    """

    vehicle: int
    nodes: tuple[tuple[Hashable, ...], ...]
    waypoints: tuple[Array, ...]
    samples: Array
    sensed: npt.NDArray[np.bool_]
    targets: npt.NDArray[np.int64]
    length: Array
    cost: Array
    returns: Array

    @property
    def k(self) -> int:
        """Number of candidates K."""
        return len(self.waypoints)


def _freeze(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.setflags(write=False)


def vehicle_candidates(
    world: PlaneWorld,
    vehicle_index: int,
    *,
    graph: VoronoiGraph | None = None,
    n_connect: int = DEFAULT_CONNECT,
    exposure_samples: int = DEFAULT_EXPOSURE_SAMPLES,
) -> VehicleCandidates:
    """Candidate set of one UAV: its ``world.k`` cheapest simple Voronoi paths.

    Parameters
    ----------
    world : PlaneWorld
    vehicle_index : int
        UAV n in ``0 .. N-1``.
    graph : VoronoiGraph, optional
        The shared graph of `world` (built if omitted); pass it to reuse across UAVs.
    n_connect, exposure_samples : int
        See :func:`planners.plane.voronoi.attach_endpoints`.

    Returns
    -------
    VehicleCandidates
        With K <= k candidates (K = 0 if the goal is unreachable without crossing a
        threat radius).

    Raises
    ------
    ValueError
        Message starting ``"length:"`` if a path exceeds the exact-encoding cap
        ``2**34 / N`` mm (5 726 km for N = 3).

    Notes
    -----
    O(Yen + K (m S + M m)): dominated by the k-shortest-paths search.  Paper Section 2,
    Example 2.
    """
    vg = graph if graph is not None else voronoi_graph(world, exposure_samples=exposure_samples)
    g = attach_endpoints(vg, world, vehicle_index, n_connect=n_connect, exposure_samples=exposure_samples)
    nodes, lines, cost = k_shortest_paths(g, START, GOAL, world.k)
    samples = sample_polylines(lines, world.samples)
    if lines:
        sensed = sensed_by_polylines(world.targets, lines, world.sensor_width)
    else:
        sensed = np.zeros((0, world.n_targets), dtype=bool)
    targets = sensed.sum(axis=1).astype(np.int64)
    length = path_lengths(lines)
    returns = encode_return(targets, length, team_size=world.n_vehicles)
    for line in lines:
        line.setflags(write=False)
    _freeze(samples, sensed, targets, length, cost, returns)
    return VehicleCandidates(
        vehicle=int(vehicle_index),
        nodes=tuple(nodes),
        waypoints=tuple(lines),
        samples=samples,
        sensed=sensed,
        targets=targets,
        length=length,
        cost=cost,
        returns=returns,
    )


def team_candidates(
    world: PlaneWorld,
    *,
    n_connect: int = DEFAULT_CONNECT,
    exposure_samples: int = DEFAULT_EXPOSURE_SAMPLES,
) -> list[VehicleCandidates]:
    """Candidate sets of every UAV, sharing one Voronoi graph.

    Returns
    -------
    list of VehicleCandidates
        Element n belongs to UAV n.

    Notes
    -----
    One Voronoi construction plus N per-UAV searches.  Paper Section 2, Example 2.
    """
    vg = voronoi_graph(world, exposure_samples=exposure_samples)
    return [
        vehicle_candidates(world, n, graph=vg, n_connect=n_connect, exposure_samples=exposure_samples)
        for n in range(world.n_vehicles)
    ]
