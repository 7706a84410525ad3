"""The world adapter: what every process of a mission must agree on about a scenario's team.

One :class:`TeamWorld` per scenario, built by :func:`team_world` in the netsim, in every
agent and in the coordinator alike:

* the team's geometry — team size, start positions ``(N, D)``, the rows of a committed plan,
  the radio's range and the :class:`Metric` it is measured in;
* the autopilot's contingency rule (:meth:`TeamWorld.contingency`, :meth:`TeamWorld.roll`):
  what a UAV flies when it has no new plan. The agent commits it when it cannot plan, and the
  coordinator flies it for a UAV whose commit never arrives; both call the same functions here,
  so they cannot differ.

Lattice (Example 1): a plan is ``L`` lateral positions; the contingency is the unexecuted rest of
the last plan, then straight flight (``u = 0``), which keeps every spacing (``docs/faults.md``).
Plane (Example 2, one decision a UAV): a plan is a whole sampled path; with nothing decided a UAV
flies its cheapest candidate path (or holds its start if it has none).
"""

from __future__ import annotations

import enum
import os
from dataclasses import dataclass
from dataclasses import field as dc_field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from planners import LatticeSpec

from .errors import ScenarioError
from .loader import LatticeField, Scenario

if TYPE_CHECKING:
    from planners.plane.candidates import VehicleCandidates
    from planners.plane.world import PlaneWorld

__all__ = ["WorldKind", "Metric", "TeamWorld", "LatticeTeam", "PlaneTeam", "team_world", "load_plane_world", "hold",
           "lattice_roll", "plane_contingency"]


class WorldKind(enum.StrEnum):
    """The paper's two worlds."""

    LATTICE = "lattice"
    PLANE = "plane"


class Metric(enum.StrEnum):
    """How the radio measures the distance between two UAVs."""

    LATERAL = "lateral"  # |x_i - x_j| on the lattice
    EUCLIDEAN = "euclidean"  # in the plane


def hold(position: np.ndarray, rows: int) -> np.ndarray:
    """A plan that stays at ``position`` for ``rows`` rows: straight flight, ``(rows, D)``."""
    return np.repeat(np.asarray(position, dtype=np.float64).reshape(1, -1), rows, axis=0)


def lattice_roll(path: np.ndarray, steps: int) -> np.ndarray:
    """``path`` (``(R, D)``, or ``(R,)`` lateral) advanced ``steps`` stages: its unexecuted rest,
    then straight flight; ``(R, D)``."""
    p = np.asarray(path, dtype=np.float64)
    p = p.reshape(p.shape[0], -1)
    if steps <= 0:
        return p.copy()
    if steps >= p.shape[0]:
        return np.repeat(p[-1:], p.shape[0], axis=0)
    return np.concatenate([p[steps:], np.repeat(p[-1:], steps, axis=0)], axis=0)


def plane_contingency(samples: np.ndarray, start: np.ndarray, rows: int) -> np.ndarray:
    """A plane UAV's contingency: its cheapest candidate (``samples[0]``), or its start held."""
    if samples.shape[0] == 0:
        return hold(start, rows)
    return np.asarray(samples[0], dtype=np.float64).copy()


@dataclass(frozen=True, eq=False)
class TeamWorld:
    """A scenario's team as every process sees it (see the module docstring).

    Attributes
    ----------
    kind : WorldKind
    source : str
        The scenario file, for messages.
    n_vehicles : int
    starts : ndarray of float64, shape (N, D), read-only
    lookahead : int
        Rows of a committed plan (``L`` on the lattice, the path samples in the plane).
    comm_range : float
    metric : Metric
    stages : int
        Stages of the mission (1 in the plane).
    """

    kind: WorldKind
    source: str
    n_vehicles: int
    starts: np.ndarray
    lookahead: int
    comm_range: float
    metric: Metric
    stages: int

    def check_agent(self, index: int) -> None:
        """Refuse an agent index outside the team (names ``--id``)."""
        if not 0 <= index < self.n_vehicles:
            raise ScenarioError(f"{index} is outside a team of {self.n_vehicles} (0 .. {self.n_vehicles - 1})",
                                source="command line", key="--id")

    def contingency(self, index: int) -> np.ndarray:
        """What UAV ``index``'s autopilot flies before any plan: ``(lookahead, D)``."""
        raise NotImplementedError

    def roll(self, path: np.ndarray, steps: int = 1) -> np.ndarray:
        """The autopilot's plan ``steps`` stages after ``path`` was committed."""
        raise NotImplementedError

    def report_trajectory(self, trajectory: np.ndarray) -> np.ndarray:
        """A flown ``(S + 1, N, D)`` trajectory in the form reports give it."""
        return trajectory

    def share_precomputed(self, directory: str | os.PathLike[str]) -> None:
        """Write what every agent would otherwise compute alike at start-up (a spawned mission)."""

    def load_precomputed(self, directory: str | os.PathLike[str]) -> None:
        """Use what :meth:`share_precomputed` wrote (an agent process)."""


@dataclass(frozen=True, eq=False)
class LatticeTeam(TeamWorld):
    """The lattice world's team (Example 1).

    Attributes
    ----------
    spec : LatticeSpec
    lattice_field : LatticeField
        The true field (each agent senses only its window of it).
    """

    spec: LatticeSpec = dc_field(kw_only=True)
    lattice_field: LatticeField = dc_field(kw_only=True)

    @classmethod
    def of(cls, spec: LatticeSpec, rows: np.ndarray, x_min: int, positions: np.ndarray, *, stages: int,
           comm_range: float | None = None, source: str = "<arrays>") -> LatticeTeam:
        """A lattice team from arrays instead of a file (tests, benchmarks, scripts).

        ``comm_range`` defaults to ``spec.max_separation``, as in a scenario file.
        """
        grid = np.asarray(rows, dtype=np.float64)
        starts = np.asarray(positions, dtype=np.float64).reshape(-1, 1)
        starts.setflags(write=False)
        rng = float(spec.max_separation if comm_range is None else comm_range)
        return cls(WorldKind.LATTICE, source, starts.shape[0], starts, spec.lookahead, rng, Metric.LATERAL,
                   int(stages), spec=spec, lattice_field=LatticeField(int(x_min), grid, source))

    def contingency(self, index: int) -> np.ndarray:
        return hold(self.starts[index], self.lookahead)

    def roll(self, path: np.ndarray, steps: int = 1) -> np.ndarray:
        return lattice_roll(path, steps)

    def report_trajectory(self, trajectory: np.ndarray) -> np.ndarray:
        """Lateral positions as integers, ``(S + 1, N)``."""
        return np.rint(np.asarray(trajectory)[:, :, 0]).astype(np.int64)

    def share_precomputed(self, directory: str | os.PathLike[str]) -> None:
        from planners.lattice import save_spacing_pairs

        save_spacing_pairs(self.spec, directory)

    def load_precomputed(self, directory: str | os.PathLike[str]) -> None:
        from planners.lattice import load_spacing_pairs

        load_spacing_pairs(self.spec, directory)


@dataclass(frozen=True, eq=False)
class PlaneTeam(TeamWorld):
    """The plane world's team (Example 2): one decision a UAV, a whole sampled path.

    Attributes
    ----------
    plane : PlaneWorld
    """

    plane: PlaneWorld = dc_field(kw_only=True)

    @classmethod
    def of(cls, plane: PlaneWorld, *, source: str = "<plane>") -> PlaneTeam:
        """The team of a plane world: radio range ``max_separation``, Euclidean."""
        starts = np.asarray(plane.starts, dtype=np.float64)
        starts.setflags(write=False)
        return cls(WorldKind.PLANE, source, plane.n_vehicles, starts, int(plane.samples),
                   float(plane.max_separation), Metric.EUCLIDEAN, 1, plane=plane)

    @cached_property
    def candidates(self) -> list[VehicleCandidates]:
        """Every UAV's candidate paths (one Voronoi graph for the team), computed once."""
        from planners.plane.candidates import team_candidates

        return team_candidates(self.plane)

    def own_candidates(self, index: int) -> VehicleCandidates:
        """UAV ``index``'s candidates alone (what its own process computes)."""
        if "candidates" in self.__dict__:
            return self.candidates[index]
        from planners.plane.candidates import vehicle_candidates

        return vehicle_candidates(self.plane, index)

    def contingency(self, index: int) -> np.ndarray:
        return plane_contingency(self.candidates[index].samples, self.starts[index], self.lookahead)

    def roll(self, path: np.ndarray, steps: int = 1) -> np.ndarray:
        return np.asarray(path, dtype=np.float64).copy()


def load_plane_world(scenario: Scenario) -> PlaneWorld:
    """The :class:`PlaneWorld` of a loaded plane scenario (``scenario.world == "plane"``).

    Raises
    ------
    ScenarioError
        Not a plane scenario, or the ``[plane]`` table is invalid (see
        :func:`plane_world_from_table`).
    """
    if scenario.world != "plane" or "plane" not in scenario.tables:
        raise ScenarioError(
            f"expected a plane scenario (a [plane] table), this is a {scenario.world} one", source=scenario.source
        )
    from .plane import plane_world_from_table

    return plane_world_from_table(scenario.tables["plane"], scenario.source)


def team_world(scenario: Scenario) -> TeamWorld:
    """The world adapter of a loaded scenario (either world).

    Raises
    ------
    ScenarioError
        A plane scenario whose ``[plane]`` table is invalid.
    """
    if scenario.world == WorldKind.PLANE:
        return PlaneTeam.of(load_plane_world(scenario), source=scenario.source)
    team, lattice, mission = scenario.team, scenario.lattice, scenario.mission
    if team is None or lattice is None or mission is None:
        raise ScenarioError("not a lattice or plane scenario", source=scenario.source)
    starts = np.asarray(team.positions, dtype=np.float64)[:, None]
    starts.setflags(write=False)
    return LatticeTeam(WorldKind.LATTICE, scenario.source, team.n_vehicles, starts, lattice.lookahead,
                       float(team.comm_range), Metric.LATERAL, mission.stages, spec=scenario.spec,
                       lattice_field=lattice.field)
