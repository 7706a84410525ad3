"""Plan a plane-world scenario (paper Example 2) end to end: ``coopsearch simulate PLANE.toml``.

Look-ahead ``L = 1``: one decision is a whole waypoint path, so "simulating" a plane
scenario is a single planning step.  The pipeline is

1. :func:`scenario.world.load_plane_world` reads the scenario's ``[plane]`` table (``docs/plane.md``)
   into a :class:`~planners.plane.world.PlaneWorld`;
2. :func:`~planners.plane.candidates.team_candidates` builds every UAV's k best Voronoi
   paths (the decision set), sampled at common instants under the uniform front;
3. :func:`plane_problem` turns them into a generic :class:`~planners.ChainProblem`
   (euclidean metric, the world's ``A_lo`` / ``A_hi``, every endpoint label 0 because
   every path of a UAV ends at its goal);
4. :func:`planners.plan_candidates` solves it with the named algorithm.

:func:`simulate_plane` runs 2-4 and returns a :class:`PlaneResult`;
:func:`export_problem` writes step 3 in the ``"candidates"`` problem format of
``coopsearch plan`` so anyone can re-check the optimum.

With all endpoint labels equal, ``best-paths`` (Algorithm 6.1) keeps one candidate per
vehicle and degenerates to the leader-1 wave of ``best-leader`` (Algorithm 5.1); it runs,
but is only meaningful where endpoints differ (the lattice world).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from planners import (
    ALGORITHMS,
    CandidateSet,
    ChainProblem,
    InfeasibleError,
    Plan,
    PlannerError,
    explicit_problem,
    plan_candidates,
)
from planners.plane.candidates import VehicleCandidates, team_candidates
from planners.plane.returns import decode_return
from planners.plane.voronoi import VoronoiGraph, voronoi_graph
from planners.plane.world import PlaneWorld
from scenario.errors import ScenarioError
from scenario.wording import counted

__all__ = [
    "HEURISTICS",
    "UavResult",
    "PlaneResult",
    "plane_world_json",
    "plane_problem",
    "why_infeasible",
    "simulate_plane",
    "export_problem",
    "write_problem",
    "format_plane_return",
    "format_plane",
]

#: Algorithms that may find no feasible plan where one exists; they fall back to ``optimal``.
HEURISTICS: tuple[str, ...] = ("best-leader", "best-paths")

Array = npt.NDArray[np.float64]


# --------------------------------------------------------------------------- planning


def plane_problem(world: PlaneWorld, candidates: Sequence[VehicleCandidates]) -> ChainProblem:
    """The generic chain problem of a plane world's candidate sets.

    Parameters
    ----------
    world : PlaneWorld
    candidates : sequence of VehicleCandidates
        One per UAV, in start order (the chain order ``x_1 < ... < x_N``).

    Returns
    -------
    ChainProblem
        Euclidean metric, band ``(world.min_separation, world.max_separation)``,
        returns = the exact lexicographic returns, endpoint labels all 0.

    Raises
    ------
    InfeasibleError
        If some UAV has no candidate (its goal is unreachable): no joint plan exists.

    Notes
    -----
    O(N K^2 S) for the pair checks (:func:`planners.explicit_problem`).
    """
    empty = [c.vehicle for c in candidates if c.k == 0]
    if empty:
        raise InfeasibleError(
            f"UAV {empty[0] + 1} has no candidate path: its goal is unreachable without crossing a threat radius "
            "(shrink plane.threat_radii or plane.random.threat_radius, or move its start or goal)"
        )
    sets = [CandidateSet(c.samples, c.returns, np.zeros(c.k, dtype=np.int64)) for c in candidates]
    return explicit_problem(sets, world.min_separation, world.max_separation, metric="euclidean")


@dataclass(frozen=True, eq=False)
class UavResult:
    """The chosen path of one UAV.

    Attributes
    ----------
    vehicle : int
        UAV index n (0-based, start order).
    choice : int
        Index of the chosen candidate in the UAV's set (0 = cheapest graph cost).
    n_candidates : int
        Size K of the UAV's candidate set.
    targets : tuple of int
        Indices (0-based, into ``world.targets``) of the targets the path senses.
    length_km : float
        Path length.
    waypoints : numpy.ndarray, shape (m, 2), read-only
        Waypoint polyline, start to goal.
    """

    vehicle: int
    choice: int
    n_candidates: int
    targets: tuple[int, ...]
    length_km: float
    waypoints: Array

    @property
    def n_targets(self) -> int:
        """Number of targets sensed."""
        return len(self.targets)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (see :meth:`PlaneResult.to_json`)."""
        return {
            "vehicle": self.vehicle,
            "choice": self.choice,
            "candidates": self.n_candidates,
            "targets_sensed": self.n_targets,
            "targets": list(self.targets),
            "length_km": self.length_km,
            "waypoints": self.waypoints.tolist(),
        }


@dataclass(frozen=True, eq=False)
class PlaneResult:
    """The outcome of planning a plane scenario.

    Attributes
    ----------
    algorithm : str
        The algorithm asked for (``plan.fallback`` says if another one produced the plan).
    world : PlaneWorld
    candidates : tuple of VehicleCandidates
        Every UAV's candidate set (for plots and :func:`export_problem`).
    problem : ChainProblem
        The generic problem that was solved.
    plan : Plan
        ``plan.choices`` index each UAV's candidates; ``plan.team_return`` is the exact
        encoded team return.
    uavs : tuple of UavResult
        Per UAV: targets sensed, length, waypoints, chosen index.
    team_targets : int
        Targets sensed summed over the UAVs (a target seen by several UAVs counts for
        each): the paper's primary objective.
    distinct_targets : int
        Targets sensed by at least one UAV.
    total_length_km : float
        Sum of the path lengths: the secondary objective.
    candidate_time_s, problem_time_s, plan_time_s : float
        Wall-clock time of candidate generation (0 if candidates were supplied), of the
        pair-feasibility build, and of planning (including a failed heuristic attempt
        before a fallback).
    """

    algorithm: str
    world: PlaneWorld
    candidates: tuple[VehicleCandidates, ...]
    problem: ChainProblem
    plan: Plan
    uavs: tuple[UavResult, ...]
    team_targets: int
    distinct_targets: int
    total_length_km: float
    candidate_time_s: float
    problem_time_s: float
    plan_time_s: float

    @property
    def choices(self) -> tuple[int, ...]:
        """Chosen candidate index per UAV."""
        return tuple(int(c) for c in self.plan.choices)

    @property
    def total_time_s(self) -> float:
        """Candidate generation + problem build + planning."""
        return self.candidate_time_s + self.problem_time_s + self.plan_time_s

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict.

        Keys: ``algorithm``, ``fallback``, ``leader``, ``team_return``, ``choices``,
        ``team_targets``, ``distinct_targets``, ``total_length_km``, ``uavs`` (one
        :meth:`UavResult.to_json` each), ``timings_s`` (``candidates``, ``problem``,
        ``plan``, ``total``) and ``world`` (:func:`plane_world_json`).
        """
        return {
            "algorithm": self.algorithm,
            "fallback": self.plan.fallback,
            "leader": self.plan.leader,
            "team_return": self.plan.team_return,
            "choices": list(self.choices),
            "team_targets": self.team_targets,
            "distinct_targets": self.distinct_targets,
            "total_length_km": self.total_length_km,
            "uavs": [u.to_json() for u in self.uavs],
            "timings_s": {
                "candidates": self.candidate_time_s,
                "problem": self.problem_time_s,
                "plan": self.plan_time_s,
                "total": self.total_time_s,
            },
            "world": plane_world_json(self.world, self.candidates),
        }


def plane_world_json(world: PlaneWorld, candidates: Sequence[VehicleCandidates],
                     graph: VoronoiGraph | None = None) -> dict[str, Any]:
    """The ``"world"`` object of a plane report: sizes, settings and what a figure draws.

    Geometry in km: ``area`` ``[x0, x1, y0, y1]``, ``threats`` (with ``threat_radii``),
    ``targets``, ``starts``, ``goals``; ``graph`` the Voronoi graph (``nodes`` positions,
    ``edges`` index pairs, ``blocked`` per edge); ``candidates`` per UAV, per candidate its
    ``waypoints``, the ``targets`` it senses and its ``length_km`` (choices index these).

    Notes
    -----
    Builds the Voronoi graph unless ``graph`` is given (milliseconds).
    """
    vg = graph if graph is not None else voronoi_graph(world)
    return {
        "kind": "plane",
        "n_vehicles": world.n_vehicles,
        "n_threats": world.n_threats,
        "n_targets": world.n_targets,
        "k": world.k,
        "samples": world.samples,
        "sensor_width": world.sensor_width,
        "min_separation": world.min_separation,
        "max_separation": world.max_separation,
        "threat_weight": world.threat_weight,
        "area": [float(v) for v in world.area],
        "threats": world.threats.tolist(),
        "threat_radii": world.threat_radii.tolist(),
        "targets": world.targets.reshape(-1, 2).tolist(),
        "starts": world.starts.tolist(),
        "goals": world.goals.tolist(),
        "graph": {"nodes": vg.positions.tolist(), "edges": vg.edges.tolist(), "blocked": vg.blocked.tolist()},
        "candidates": [
            [{"waypoints": c.waypoints[i].tolist(), "targets": [int(j) for j in np.flatnonzero(c.sensed[i])],
              "length_km": float(c.length[i])} for i in range(c.k)]
            for c in candidates
        ],
    }


def _solve(world: PlaneWorld, problem: ChainProblem, algorithm: str, fallback: bool) -> Plan:
    try:
        return plan_candidates(problem, algorithm)
    except InfeasibleError as exc:
        if algorithm not in HEURISTICS:
            raise InfeasibleError(f"{algorithm}: no feasible joint plan: {why_infeasible(world, problem)}") from exc
        if not fallback:
            raise InfeasibleError(str(exc)) from exc  # the heuristic's message names it
        reason = str(exc)
    except PlannerError as exc:
        raise ScenarioError(f"{algorithm}: {exc}") from exc
    # Same rule as the lattice simulation: the exact optimum finds a plan whenever one exists.
    try:
        best = plan_candidates(problem, "optimal")
    except InfeasibleError as exc:
        raise InfeasibleError(f"{reason}, and the exact optimum finds no feasible joint plan either: "
                              f"{why_infeasible(world, problem)}") from exc
    return replace(best, algorithm=algorithm, fallback="optimal")


_BAND_KEYS = "plane.min_separation, plane.max_separation"


def why_infeasible(world: PlaneWorld, problem: ChainProblem) -> str:
    """Why no joint plan keeps every adjacent pair inside the band, and what to relax.

    The first reason that holds: adjacent starts or goals already outside the band (no path
    can help: widen the band or move them), a pair of UAVs none of whose candidate pairs fits
    the band (raise ``k`` or widen the band), or pairs that fit one by one but not all at once.
    """
    lo, hi = world.min_separation, world.max_separation
    band = f"({lo:g}, {hi:g}) km"
    for name, points, keys in (("start", world.starts, "plane.starts or plane.random.spacing"),
                               ("goal", world.goals, "plane.goals")):
        for n in range(world.n_vehicles - 1):
            d = float(np.hypot(*(points[n + 1] - points[n])))
            if not lo < d < hi:
                return (f"UAVs {n + 1} and {n + 2} {name} {d:g} km apart, outside the separation band {band}: "
                        f"widen the band ({_BAND_KEYS}) or move the {name}s ({keys})")
    more = f"raise plane.k (now {world.k}) or widen the band ({_BAND_KEYS})"
    for n, link in enumerate(problem.links):
        if link.nnz == 0:
            return (f"none of the {link.n_pred} x {link.n_succ} pairs of candidate paths of UAVs {n + 1} and {n + 2} "
                    f"stays inside the separation band {band} at all {world.samples} samples: {more}")
    return f"every adjacent pair of UAVs has paths inside the band {band}, but no choice suits every pair at once: {more}"


def simulate_plane(
    world: PlaneWorld,
    algorithm: str,
    *,
    candidates: Sequence[VehicleCandidates] | None = None,
    fallback: bool = True,
    check_problem: Callable[[ChainProblem], None] | None = None,
) -> PlaneResult:
    """Plan a plane scenario with one algorithm (L = 1: one decision = the whole path).

    Parameters
    ----------
    world : PlaneWorld
    algorithm : str
        One of :data:`planners.ALGORITHMS`.
    candidates : sequence of VehicleCandidates, optional
        Precomputed ``team_candidates(world)`` (then ``candidate_time_s`` is 0).
    fallback : bool
        If a heuristic (:data:`HEURISTICS`) finds no feasible plan, use the exact
        optimum instead and record ``plan.fallback = "optimal"`` (as the lattice
        simulation does).  With False it raises instead.
    check_problem : callable, optional
        Called with the chain problem before it is planned; may refuse it by raising (the
        memory check of the brute force, whose partial plans depend on the feasible pairs).

    Returns
    -------
    PlaneResult

    Raises
    ------
    ScenarioError
        Unknown algorithm (key ``algorithm``), or the planner refused the input (e.g.
        brute force beyond its limit).
    InfeasibleError
        No feasible joint plan (a UAV without candidates, or no pair of candidates
        keeping every adjacent distance inside the band), or the heuristic failed and
        `fallback` is False.

    Notes
    -----
    About 0.1-0.3 s for the paper's setting, dominated by candidate generation; the
    planning itself takes well under a millisecond for ``optimal`` and ``best-leader``.
    Paper Section 2, Example 2, and Sections 3 and 5.
    """
    if algorithm not in ALGORITHMS:
        raise ScenarioError(f"unknown algorithm {algorithm!r} (choose from {', '.join(ALGORITHMS)})", key="algorithm")
    t0 = time.perf_counter()
    if candidates is None:
        try:
            cands = tuple(team_candidates(world))
        except ValueError as exc:  # a path beyond the exact-encoding cap ("length: ...")
            raise ScenarioError(str(exc), key="plane") from exc
        t_cand = time.perf_counter() - t0
    else:
        cands = tuple(candidates)
        t_cand = 0.0
    if len(cands) != world.n_vehicles:
        raise ScenarioError(f"{counted(len(cands), 'candidate set')} for {counted(world.n_vehicles, 'UAV')}",
                            key="candidates")
    t1 = time.perf_counter()
    problem = plane_problem(world, cands)
    if check_problem is not None:
        check_problem(problem)
    t2 = time.perf_counter()
    plan = _solve(world, problem, algorithm, fallback)
    t3 = time.perf_counter()

    uavs = []
    seen = np.zeros(world.n_targets, dtype=bool)
    total_len = 0.0
    team = 0
    for c, i in zip(cands, plan.choices, strict=True):
        hit = c.sensed[int(i)]
        seen |= hit
        length = float(c.length[int(i)])
        total_len += length
        team += int(np.count_nonzero(hit))
        uavs.append(
            UavResult(
                vehicle=c.vehicle,
                choice=int(i),
                n_candidates=c.k,
                targets=tuple(int(j) for j in np.flatnonzero(hit)),
                length_km=length,
                waypoints=c.waypoints[int(i)],
            )
        )
    # The encoded return must agree with the direct count (it is exact by construction).
    assert int(decode_return(plan.team_return)[0]) == team
    return PlaneResult(
        algorithm=algorithm,
        world=world,
        candidates=cands,
        problem=problem,
        plan=plan,
        uavs=tuple(uavs),
        team_targets=team,
        distinct_targets=int(np.count_nonzero(seen)),
        total_length_km=total_len,
        candidate_time_s=t_cand,
        problem_time_s=t2 - t1,
        plan_time_s=t3 - t2,
    )


# --------------------------------------------------------------------------- export


def export_problem(world: PlaneWorld, candidates: Sequence[VehicleCandidates]) -> dict[str, Any]:
    """The ``"candidates"`` problem of ``coopsearch plan`` that :func:`simulate_plane` solves.

    Parameters
    ----------
    world : PlaneWorld
    candidates : sequence of VehicleCandidates
        ``team_candidates(world)`` (or ``PlaneResult.candidates``).

    Returns
    -------
    dict
        ``{"kind": "candidates", "encoding": "plane", "metric": "euclidean",
        "min_separation", "max_separation", "vehicles": [{"candidates": [{"samples":
        [[x, y], ...], "return": r}, ...]}, ...]}`` with plain Python floats.  JSON float
        output round-trips exactly, so the file re-solves to the same team return and
        choices; ``"encoding": "plane"`` has ``plan`` print returns decoded.

    Raises
    ------
    InfeasibleError
        If a UAV has no candidate (the format needs at least one per vehicle).

    Notes
    -----
    O(N K S).  Returns are the exact lexicographic encoding
    ``targets * 2**34 - length_mm`` (``docs/plane.md``).
    """
    empty = [c.vehicle for c in candidates if c.k == 0]
    if empty:
        raise InfeasibleError(f"UAV {empty[0] + 1} has no candidate path; nothing to export")
    return {
        "kind": "candidates",
        "encoding": "plane",
        "metric": "euclidean",
        "min_separation": float(world.min_separation),
        "max_separation": float(world.max_separation),
        "vehicles": [
            {
                "candidates": [
                    {"samples": c.samples[i].tolist(), "return": float(c.returns[i])} for i in range(c.k)
                ]
            }
            for c in candidates
        ],
    }


def write_problem(path: str | Path, world: PlaneWorld, candidates: Sequence[VehicleCandidates]) -> Path:
    """Write :func:`export_problem` as one JSON document (``--export-problem FILE``), creating
    the file's missing folders.

    Raises
    ------
    ScenarioError
        The file cannot be written (key ``--export-problem``).
    InfeasibleError
        See :func:`export_problem`.
    """
    out = Path(path)
    text = json.dumps(export_problem(world, candidates), allow_nan=False)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError as exc:
        raise ScenarioError(f"cannot write {str(out)!r}: {str(out.parent)!r} is a file, not a folder",
                            source="command line", key="--export-problem") from exc
    except OSError as exc:
        raise ScenarioError(f"cannot create the folder {str(out.parent)!r}: {exc.strerror or exc}",
                            source="command line", key="--export-problem") from exc
    try:
        out.write_text(text + "\n", encoding="utf-8")
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ScenarioError(f"cannot write {str(out)!r}: {reason}", source="command line", key="--export-problem") from exc
    return out


# --------------------------------------------------------------------------- report


def format_plane_return(team_return: float) -> str:
    """An encoded (team) return decoded, targets first: ``"9 targets, 42.211 km"``.

    The one way every command prints a plane return (``simulate``, ``plan`` of an exported
    problem, ``mission``), so equal plans read the same everywhere.
    """
    targets, length_km = decode_return(team_return)
    return f"{counted(int(targets), 'target')}, {float(length_km):.3f} km"


def _fmt_point(p: npt.ArrayLike) -> str:
    x, y = (float(v) for v in np.asarray(p).reshape(2))
    return f"({x:.2f}, {y:.2f})"


def format_plane(result: PlaneResult, *, waypoints: bool = True) -> str:
    """A readable report: settings, one row per UAV, team totals, timings, waypoints.

    Parameters
    ----------
    result : PlaneResult
    waypoints : bool
        Also list every UAV's waypoints (km, 2 decimals).

    Returns
    -------
    str
        Plain text without a trailing newline.
    """
    w = result.world
    plan = result.plan
    head = [
        f"algorithm       {result.algorithm}"
        + (f" (fallback: {plan.fallback})" if plan.fallback else "")
        + (f", leader UAV {plan.leader + 1}" if plan.leader is not None else ""),
        f"world           {counted(w.n_vehicles, 'UAV')}, {counted(w.n_threats, 'threat')}, "
        f"{counted(w.n_targets, 'target')}, "
        f"area {w.area[1] - w.area[0]:g} x {w.area[3] - w.area[2]:g} km",
        f"settings        k = {w.k}, w = {w.sensor_width:g} km, separation ({w.min_separation:g}, "
        f"{w.max_separation:g}) km, lambda = {w.threat_weight:g}, {w.samples} samples",
    ]
    headers = ["UAV", "path", "of K", "targets", "length km", "target ids"]
    rows = [
        [str(u.vehicle + 1), str(u.choice), str(u.n_candidates), str(u.n_targets), f"{u.length_km:.3f}",
         " ".join(map(str, u.targets)) or "-"]
        for u in result.uavs
    ]
    rows.append(["team", "", "", str(result.team_targets), f"{result.total_length_km:.3f}",
                 f"{result.distinct_targets} distinct"])
    widths = [max(len(r[i]) for r in [headers, *rows]) for i in range(len(headers))]
    right = [True, True, True, True, True, False]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.rjust(wd) if r else c.ljust(wd) for c, wd, r in zip(cells, widths, right)).rstrip()

    body = [line(headers), line(["-" * wd for wd in widths]), *(line(r) for r in rows)]
    ms = 1e3
    tail = [
        f"team return     {format_plane_return(plan.team_return)}",
        f"time            candidates {result.candidate_time_s * ms:.1f} ms, problem "
        f"{result.problem_time_s * ms:.1f} ms, plan {result.plan_time_s * ms:.2f} ms, "
        f"total {result.total_time_s * ms:.1f} ms",
    ]
    out = [*head, "", *body, "", *tail]
    if waypoints:
        out.append("")
        for u in result.uavs:
            out.append(f"UAV {u.vehicle + 1} waypoints: " + " ".join(_fmt_point(p) for p in u.waypoints))
    return "\n".join(out)
