"""A UAV's own view of its world, built from the world adapter every process shares.

The lattice UAV senses only its window of the field (:class:`~agent.sensor.LatticeSensor`);
the plane UAV computes only its own candidate paths. :func:`own_world` is used alike by an
agent process and by every in-process team.
"""

from __future__ import annotations

from collections.abc import Callable

from scenario.world import LatticeTeam, PlaneTeam, TeamWorld, WorldKind

from .sensor import LatticeSensor
from .world import AgentWorld, LatticeWorld

__all__ = ["own_world"]


def _lattice(team: TeamWorld, index: int) -> AgentWorld:
    assert isinstance(team, LatticeTeam)
    f = team.lattice_field
    return LatticeWorld(team.spec, LatticeSensor(f.rows, f.x_min, team.spec))


def _plane(team: TeamWorld, index: int) -> AgentWorld:
    # Imported here: the plane's geometry stack (scipy, networkx) is no lattice agent's concern.
    from .plane_world import PlaneWorld

    assert isinstance(team, PlaneTeam)
    return PlaneWorld(team.own_candidates(index), team.plane.min_separation, team.plane.max_separation)


_BUILDERS: dict[WorldKind, Callable[[TeamWorld, int], AgentWorld]] = {
    WorldKind.LATTICE: _lattice,
    WorldKind.PLANE: _plane,
}


def own_world(team: TeamWorld, index: int) -> AgentWorld:
    """UAV ``index``'s :class:`~agent.world.AgentWorld` (refuses an index outside the team)."""
    team.check_agent(index)
    return _BUILDERS[team.kind](team, index)
