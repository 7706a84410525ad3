"""The plane world of the paper's Example 2: threats, targets, Voronoi candidate paths.

Modules: :mod:`~planners.plane.world` (scenario), :mod:`~planners.plane.voronoi` (graph
and edge costs), :mod:`~planners.plane.kpaths` (k shortest simple paths),
:mod:`~planners.plane.sensing` (sensor footprint), :mod:`~planners.plane.returns`
(exact lexicographic return) and :mod:`~planners.plane.candidates` (per-UAV candidate
sets for the generic planners).
"""

from planners.plane.candidates import (
    VehicleCandidates,
    sample_polyline,
    sample_polylines,
    team_candidates,
    vehicle_candidates,
)
from planners.plane.returns import LENGTH_BASE, decode_return, encode_return
from planners.plane.world import PlaneWorld, PlaneWorldError, random_world, world_from_mapping

__all__ = [
    "LENGTH_BASE",
    "PlaneWorld",
    "PlaneWorldError",
    "VehicleCandidates",
    "decode_return",
    "encode_return",
    "random_world",
    "sample_polyline",
    "sample_polylines",
    "team_candidates",
    "vehicle_candidates",
    "world_from_mapping",
]
