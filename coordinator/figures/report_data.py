"""What a figure needs, read from a ``simulate --json`` or ``mission --json`` report (no I/O, no plotting).

Each reader takes the report as parsed JSON and returns plain, checked data, or raises
:class:`~scenario.ScenarioError` naming the report and the key that is missing or malformed
(exit status 2). :func:`default_kind` picks the figure a report is best drawn as.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
import numpy.typing as npt

from coordinator.mission.analysis import LinkState
from scenario import ScenarioError

__all__ = [
    "FigureKind",
    "WorldKind",
    "LatticeWorld",
    "Flight",
    "Comparison",
    "LinkMap",
    "PlaneCandidate",
    "PlaneScene",
    "PlaneChoice",
    "default_kind",
    "lattice_world",
    "flight",
    "comparison",
    "link_map",
    "plane_scene",
    "plane_choice",
]


class FigureKind(StrEnum):
    """The figures ``coopsearch figure`` draws."""

    PATHS = "paths"        # lattice: the field and each UAV's flown path (paper Figures 8, 10)
    COMPARE = "compare"    # lattice mission: decentralised and centralised side by side
    LINKS = "links"        # lattice mission: link state per stage, and the returns
    RETURNS = "returns"    # lattice: return per stage and cumulative, against centralised
    PLANE = "plane"        # plane: threats, targets, graph, candidates, chosen paths (Figures 3-5, 9)


class WorldKind(StrEnum):
    """The ``kind`` of a report's ``world`` object."""

    LATTICE = "lattice"
    PLANE = "plane"


@dataclass(frozen=True)
class LatticeWorld:
    """The lattice field flown over: ``field[y, c]`` is the return of position ``x_min + c`` on row ``y``."""

    field: npt.NDArray[np.float64]
    x_min: int
    lookahead: int
    min_separation: float
    max_separation: float


@dataclass(frozen=True)
class Flight:
    """A flown lattice trajectory ``(S + 1, N)`` and its ``S`` stage returns."""

    trajectory: npt.NDArray[np.int64]
    stage_returns: npt.NDArray[np.float64]

    @property
    def cumulative(self) -> npt.NDArray[np.float64]:
        return np.cumsum(self.stage_returns)


@dataclass(frozen=True)
class Comparison:
    """A lattice mission: decentralised and centralised flights, and where they part."""

    world: LatticeWorld
    decentralised: Flight
    centralised: Flight
    first_divergence: int | None
    differences: tuple[tuple[int, tuple[int, ...]], ...]  # (stage, agents whose step differed)

    @property
    def diverging_stages(self) -> tuple[int, ...]:
        stages = {k for k, _ in self.differences}
        if self.first_divergence is not None:
            stages.add(self.first_divergence)
        return tuple(sorted(stages))


@dataclass(frozen=True)
class LinkMap:
    """Link states ``states[k][a]`` of link ``(a, a + 1)`` in stage ``k``, and the mission's returns."""

    states: tuple[tuple[LinkState, ...], ...]
    comparison: Comparison


@dataclass(frozen=True)
class PlaneCandidate:
    """One candidate path: its waypoints (m, 2), the targets it senses and its length."""

    waypoints: npt.NDArray[np.float64]
    targets: tuple[int, ...]
    length_km: float


@dataclass(frozen=True)
class PlaneScene:
    """The plane world as drawn: geometry (km), the Voronoi graph, every UAV's candidates."""

    area: tuple[float, float, float, float]
    threats: npt.NDArray[np.float64]
    threat_radii: npt.NDArray[np.float64]
    targets: npt.NDArray[np.float64]
    starts: npt.NDArray[np.float64]
    goals: npt.NDArray[np.float64]
    sensor_width: float
    nodes: npt.NDArray[np.float64]
    edges: npt.NDArray[np.int64]
    blocked: npt.NDArray[np.bool_]
    candidates: tuple[tuple[PlaneCandidate, ...], ...]


@dataclass(frozen=True)
class PlaneChoice:
    """A plane scene and the candidate each UAV flew (``None``: none of its candidates)."""

    scene: PlaneScene
    choices: tuple[int | None, ...]
    title: str


class _Reader:
    """Typed access to a report's keys; every failure names the report and the key."""

    def __init__(self, report: Any, source: str) -> None:
        if not isinstance(report, Mapping):
            raise ScenarioError("not a report (expected a JSON object)", source=source)
        self.report = report
        self.source = source

    def fail(self, key: str, reason: str) -> ScenarioError:
        return ScenarioError(reason, source=self.source, key=key)

    def get(self, key: str, container: Mapping[str, Any] | None = None, prefix: str = "") -> Any:
        where = self.report if container is None else container
        if key not in where:
            raise self.fail(prefix + key, "missing")
        return where[key]

    def array(self, key: str, dtype: type, ndim: int, container: Mapping[str, Any] | None = None,
              prefix: str = "") -> np.ndarray:
        value = self.get(key, container, prefix)
        try:
            arr: np.ndarray = np.asarray(value, dtype=dtype)
        except (TypeError, ValueError) as exc:
            raise self.fail(prefix + key, f"not an array of numbers ({exc})") from exc
        if arr.size == 0 and ndim > 1:
            arr = arr.reshape((0,) * ndim)
        if arr.ndim != ndim:
            raise self.fail(prefix + key, f"expected {ndim} dimensions, got {arr.ndim}")
        return arr

    def world(self, kind: WorldKind) -> Mapping[str, Any]:
        world = self.get("world")
        if not isinstance(world, Mapping):
            raise self.fail("world", "not a world object")
        got = world.get("kind")
        if got != kind:
            raise self.fail("world.kind", f"a {kind} figure needs a {kind} report, this one is {got!r}")
        return world


def _world_kind(r: _Reader) -> WorldKind:
    world = r.get("world")
    kind = world.get("kind") if isinstance(world, Mapping) else None
    try:
        return WorldKind(str(kind))
    except ValueError:
        raise r.fail("world.kind", f"unknown world {kind!r}") from None


def default_kind(report: Any, source: str = "report") -> FigureKind:
    """The figure a report is best drawn as: plane world -> plane; lattice mission -> compare; else paths."""
    r = _Reader(report, source)
    if _world_kind(r) is WorldKind.PLANE:
        return FigureKind.PLANE
    return FigureKind.COMPARE if "centralised" in r.report else FigureKind.PATHS


def lattice_world(report: Any, source: str = "report") -> LatticeWorld:
    """The lattice ``world`` object of a report."""
    r = _Reader(report, source)
    w = r.world(WorldKind.LATTICE)
    field = r.array("field", np.float64, 2, w, "world.")
    try:
        return LatticeWorld(field, int(r.get("x_min", w, "world.")), int(r.get("lookahead", w, "world.")),
                            float(r.get("min_separation", w, "world.")), float(r.get("max_separation", w, "world.")))
    except (TypeError, ValueError) as exc:
        raise r.fail("world", f"not a lattice world ({exc})") from exc


def _flight(r: _Reader, container: Mapping[str, Any] | None, prefix: str) -> Flight:
    traj = r.array("trajectory", np.int64, 2, container, prefix)
    returns = r.array("stage_returns", np.float64, 1, container, prefix)
    if traj.shape[0] != returns.shape[0] + 1:
        raise r.fail(prefix + "trajectory", f"{traj.shape[0]} rows for {returns.shape[0]} stages")
    return Flight(traj, returns)


def flight(report: Any, source: str = "report") -> Flight:
    """The flown trajectory of a lattice report (the decentralised one of a mission)."""
    r = _Reader(report, source)
    r.world(WorldKind.LATTICE)
    return _flight(r, None, "")


def comparison(report: Any, source: str = "report") -> Comparison:
    """A lattice mission report's two flights and their differences."""
    r = _Reader(report, source)
    world = lattice_world(report, source)
    cen = r.get("centralised")
    if not isinstance(cen, Mapping):
        raise r.fail("centralised", "not a centralised run (only a mission report has one)")
    first = r.get("first_divergence")
    compared = r.get("comparison")
    if not isinstance(compared, Mapping):
        raise r.fail("comparison", "not a comparison object")
    diffs = r.get("plan_differences", compared, "comparison.")
    try:
        differences = tuple((int(d["stage"]), tuple(int(a) for a in d["agents"])) for d in diffs)
    except (TypeError, KeyError, ValueError) as exc:
        raise r.fail("comparison.plan_differences", f"malformed ({exc})") from exc
    if first is not None and not isinstance(first, int):
        raise r.fail("first_divergence", f"expected a stage or null, got {first!r}")
    return Comparison(world, _flight(r, None, ""), _flight(r, cen, "centralised."), first, differences)


def link_map(report: Any, source: str = "report") -> LinkMap:
    """A lattice mission report's link states per stage (``link_states``) and its returns."""
    r = _Reader(report, source)
    cmp = comparison(report, source)
    rows = r.get("link_states")
    n_links = cmp.decentralised.trajectory.shape[1] - 1
    if not isinstance(rows, Sequence) or len(rows) != cmp.decentralised.stage_returns.shape[0]:
        raise r.fail("link_states", "expected one list per stage")
    try:
        states = tuple(tuple(LinkState(s) for s in row) for row in rows)
    except (TypeError, ValueError) as exc:
        raise r.fail("link_states", f"unknown link state ({exc})") from exc
    if any(len(row) != n_links for row in states):
        raise r.fail("link_states", f"expected {n_links} links per stage")
    return LinkMap(states, cmp)


def _scene(r: _Reader, w: Mapping[str, Any]) -> PlaneScene:
    p = "world."
    graph = r.get("graph", w, p)
    if not isinstance(graph, Mapping):
        raise r.fail("world.graph", "not a graph object")
    cands = r.get("candidates", w, p)
    try:
        candidates = tuple(
            tuple(PlaneCandidate(np.asarray(c["waypoints"], dtype=np.float64).reshape(-1, 2),
                                 tuple(int(t) for t in c["targets"]), float(c["length_km"])) for c in per_uav)
            for per_uav in cands)
        area = tuple(float(v) for v in r.get("area", w, p))
        if len(area) != 4:
            raise ValueError("area: expected [x0, x1, y0, y1]")
        return PlaneScene(
            area=(area[0], area[1], area[2], area[3]),
            threats=r.array("threats", np.float64, 2, w, p).reshape(-1, 2),
            threat_radii=r.array("threat_radii", np.float64, 1, w, p),
            targets=r.array("targets", np.float64, 2, w, p).reshape(-1, 2),
            starts=r.array("starts", np.float64, 2, w, p).reshape(-1, 2),
            goals=r.array("goals", np.float64, 2, w, p).reshape(-1, 2),
            sensor_width=float(r.get("sensor_width", w, p)),
            nodes=r.array("nodes", np.float64, 2, graph, "world.graph.").reshape(-1, 2),
            edges=r.array("edges", np.int64, 2, graph, "world.graph.").reshape(-1, 2),
            blocked=r.array("blocked", np.bool_, 1, graph, "world.graph."),
            candidates=candidates,
        )
    except (TypeError, KeyError, ValueError) as exc:
        raise r.fail("world", f"not a plane world ({exc})") from exc


def plane_scene(world: Any, source: str = "world") -> PlaneScene:
    """The scene of a plane ``world`` object (:func:`coordinator.central.plane.plane_world_json`)."""
    r = _Reader({"world": world}, source)
    return _scene(r, r.world(WorldKind.PLANE))


def plane_choice(report: Any, source: str = "report") -> PlaneChoice:
    """A plane report's scene and chosen candidates (``simulate --json`` or ``mission --json``)."""
    r = _Reader(report, source)
    w = r.world(WorldKind.PLANE)
    if "candidates" not in w:
        raise r.fail("world.candidates", "missing (the mission did not know its world)")
    scene = _scene(r, w)
    raw = r.get("choices")
    if not isinstance(raw, Sequence) or len(raw) != len(scene.candidates):
        raise r.fail("choices", f"expected one choice per UAV ({len(scene.candidates)})")
    choices = tuple(None if c is None else int(c) for c in raw)
    algorithm = str(report.get("algorithm", ""))
    if "matches_centralised" in report:
        title = f"mission {algorithm}" + ("" if report["matches_centralised"] else " (differs from centralised)")
    else:
        title = f"simulate {algorithm}"
    return PlaneChoice(scene, choices, title)
