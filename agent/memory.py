"""What one UAV's planning needs in memory (an agent process checks it before it joins a mission).

An agent plans only its own part of a distributed stage, but any stage may be the optimal
fallback, so its estimate is that of the largest protocol: on the lattice its full candidate
set and the feasible pairs with its left neighbour, whatever spacing the team flies.
"""

from __future__ import annotations

from planners import LatticeSpec
from planners.memory import Pairs, lattice_agent_bytes
from scenario.memory import MemoryNeed
from scenario.world import LatticeTeam, PlaneTeam, TeamWorld

__all__ = ["agent_need", "lattice_team", "plane_team", "LATTICE_REDUCE", "PLANE_REDUCE"]

LATTICE_REDUCE = "the look-ahead or the number of UAVs"
PLANE_REDUCE = "k, samples, the threats or targets, or the number of UAVs"


def _uavs(n: int) -> str:
    return f"{n} UAV{'s' if n != 1 else ''}"


def lattice_team(spec: LatticeSpec, n_vehicles: int) -> str:
    """``"3 UAVs at look-ahead 8 (5^8 = 390,625 paths a UAV)"``."""
    return (f"{_uavs(n_vehicles)} at look-ahead {spec.lookahead} "
            f"({len(spec.controls)}^{spec.lookahead} = {spec.n_paths:,} paths a UAV)")


def plane_team(team: PlaneTeam) -> str:
    """``"3 UAVs of k = 50 paths, 101 samples (20 threats, 15 targets)"``."""
    w = team.plane
    return f"{_uavs(w.n_vehicles)} of k = {w.k} paths, {w.samples} samples ({w.threats.shape[0]} threats, " \
           f"{w.n_targets} targets)"


def agent_need(team: TeamWorld, index: int, *, pairs: Pairs) -> MemoryNeed:
    """UAV ``index``'s planning in a mission of ``team`` (``pairs``: see
    :func:`planners.memory.lattice_agent_bytes`; the plane has none to share)."""
    if isinstance(team, LatticeTeam):
        need = lattice_agent_bytes(team.spec, n_vehicles=team.n_vehicles, pairs=pairs,
                                   field_width=team.lattice_field.width)
        return MemoryNeed(need, f"agent {index}'s planning for {lattice_team(team.spec, team.n_vehicles)}",
                          LATTICE_REDUCE)
    assert isinstance(team, PlaneTeam)
    from planners.plane.memory import plane_agent_bytes

    return MemoryNeed(plane_agent_bytes(team.plane), f"agent {index}'s planning for {plane_team(team)}", PLANE_REDUCE)
