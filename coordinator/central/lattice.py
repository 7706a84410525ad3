"""The centralised receding-horizon mission on the lattice (``coopsearch simulate``).

Semantics: at stage ``k = 0 .. S-1`` the team is on row ``k`` at positions
``x[k]``; it plans over rows ``k+1 .. k+L`` with the chosen algorithm, every vehicle
executes the first step of its plan, ``x[k+1] = paths[:, 0]``, and collects
``field[k+1][x_n[k+1]]``. Planning uses :func:`planners.plan_lattice_with_fallback`, so a
heuristic that finds no feasible plan is replaced by the optimum (and the horizon shortened
if even that fails); each stage's fallback is recorded.

Arithmetic: a stage's return is summed vehicle by vehicle in chain order, the team return
stage by stage, matching the planners' convention (exact anyway on quantised fields).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners import ALGORITHMS, InfeasibleError, LatticeSpec, Plan, PlannerError, plan_lattice_with_fallback
from scenario import LatticeField, Scenario
from scenario.errors import ScenarioError

__all__ = ["SIMULATION_KEYS", "PlannedStage", "SimulationResult", "simulate", "collected_returns", "lattice_world_json"]

#: Keys of :meth:`SimulationResult.to_json`, in order (the distributed mission reuses them).
SIMULATION_KEYS: tuple[str, ...] = (
    "algorithm",
    "stages",
    "trajectory",
    "team_return",
    "stage_returns",
    "plan_time_s",
    "fallbacks",
    "world",
)


@dataclass(frozen=True, eq=False)
class PlannedStage:
    """What happened at one stage (passed to the progress callback).

    Attributes
    ----------
    stage : int
        ``k``, 0-based.
    stages : int
        Total number of stages ``S``.
    positions : tuple of int
        ``x[k]``, on row ``k``.
    plan : Plan
        The plan over rows ``k+1 .. k+L``.
    next_positions : tuple of int
        ``x[k+1]``, the first step of the plan.
    stage_return : float
        Returns collected on row ``k+1``.
    """

    stage: int
    stages: int
    positions: tuple[int, ...]
    plan: Plan
    next_positions: tuple[int, ...]
    stage_return: float


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """The outcome of a receding-horizon mission.

    Attributes
    ----------
    algorithm : str
    trajectory : ndarray of int64, shape (S + 1, N), read-only
        ``trajectory[k]`` = positions on row ``k`` (row 0 is the start).
    stage_returns : tuple of float, length S
        ``stage_returns[k-1]`` = sum over vehicles of ``field[k][trajectory[k][n]]``.
    plan_time_s : tuple of float, length S
        Planning time of each stage (planner only).
    fallbacks : tuple of (str or None), length S
        What replaced the algorithm at each stage (see
        :func:`planners.plan_lattice_with_fallback`), ``None`` if nothing did.
    leaders : tuple of (int or None), length S
        The best leader of each stage, for ``best-leader``.
    plans : tuple of ndarray of int64, shape (N, L), length S
        Each stage's planned paths over rows ``k+1 .. k+L`` (recordings draw them).
    spec, field : LatticeSpec and LatticeField, optional
        What was flown over (``world`` in :meth:`to_json`, for figures).
    """

    algorithm: str
    trajectory: np.ndarray
    stage_returns: tuple[float, ...]
    plan_time_s: tuple[float, ...]
    fallbacks: tuple[str | None, ...]
    leaders: tuple[int | None, ...] = ()
    plans: tuple[np.ndarray, ...] = ()
    spec: LatticeSpec | None = None
    field: LatticeField | None = None

    @property
    def stages(self) -> int:
        """Number of stages flown ``S``."""
        return len(self.stage_returns)

    @property
    def team_return(self) -> float:
        """Sum of :attr:`stage_returns`, in stage order."""
        return sum_in_order(self.stage_returns)

    @property
    def n_fallbacks(self) -> int:
        """Number of stages where the fallback was used."""
        return sum(f is not None for f in self.fallbacks)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict with the keys of :data:`SIMULATION_KEYS`, in that order."""
        return {
            "algorithm": self.algorithm,
            "stages": self.stages,
            "trajectory": self.trajectory.tolist(),
            "team_return": self.team_return,
            "stage_returns": list(self.stage_returns),
            "plan_time_s": list(self.plan_time_s),
            "fallbacks": list(self.fallbacks),
            "world": None if self.spec is None or self.field is None else lattice_world_json(self.spec, self.field),
        }


def lattice_world_json(spec: LatticeSpec, field: LatticeField) -> dict[str, Any]:
    """The ``"world"`` object of a lattice report: the field and the band, what a figure draws.

    ``field[y][c]`` is the return of position ``x_min + c`` on row ``y`` (row 0 is the start).
    """
    return {
        "kind": "lattice",
        "field": field.rows.tolist(),
        "x_min": int(field.x_min),
        "min_separation": spec.min_separation,
        "max_separation": spec.max_separation,
        "lookahead": int(spec.lookahead),
    }


def sum_in_order(values: Sequence[float]) -> float:
    """``((v_0 + v_1) + v_2) + ...``: the accumulation order every report uses."""
    total = 0.0
    for v in values:
        total = total + float(v)
    return total


def collected_returns(field: LatticeField, trajectory: np.ndarray) -> tuple[float, ...]:
    """Per-stage returns of a trajectory: row ``k``'s values at ``trajectory[k]``, k = 1..S.

    Raises
    ------
    IndexError
        If a position lies outside the field.
    """
    traj = np.asarray(trajectory, dtype=np.int64)
    out = []
    for k in range(1, traj.shape[0]):
        total = 0.0
        for x in traj[k]:
            col = int(x) - field.x_min
            if not 0 <= col < field.width:
                raise IndexError(f"position {int(x)} on row {k} is outside the field")
            total = total + float(field.rows[k, col])
        out.append(total)
    return tuple(out)


def simulate(
    scenario: Scenario,
    algorithm: str,
    *,
    stages: int | None = None,
    on_stage: Callable[[PlannedStage], None] | None = None,
) -> SimulationResult:
    """Fly a lattice scenario centrally, replanning at every stage.

    Parameters
    ----------
    scenario : Scenario
        A loaded lattice scenario.
    algorithm : str
        One of :data:`planners.ALGORITHMS`.
    stages : int, optional
        Stages to fly (default ``scenario.mission.stages``); the field must have at
        least ``stages + lookahead`` rows.
    on_stage : callable, optional
        Called with a :class:`PlannedStage` after every stage (progress, telemetry).

    Returns
    -------
    SimulationResult

    Raises
    ------
    ScenarioError
        Unknown algorithm, not a lattice scenario, or a field too short for ``stages``.
    InfeasibleError
        No feasible plan at some stage, even after the fallback (names the stage).

    Notes
    -----
    ``O(S)`` planner calls; the only state carried between stages is the positions.
    """
    if algorithm not in ALGORITHMS:
        raise ScenarioError(
            f"unknown algorithm {algorithm!r} (choose from {', '.join(ALGORITHMS)})", key="algorithm"
        )
    if scenario.world != "lattice" or scenario.lattice is None or scenario.team is None:
        raise ScenarioError(f"simulate needs a lattice scenario, this is a {scenario.world} one", source=scenario.source)
    spec = scenario.spec
    field = scenario.lattice.field
    n_stages = scenario.mission.stages if stages is None else stages  # type: ignore[union-attr]
    if n_stages < 1 or field.n_rows < n_stages + spec.lookahead:
        raise ScenarioError(
            f"cannot fly {n_stages} stages: the field has {field.n_rows} rows, "
            f"{n_stages} stages with look-ahead {spec.lookahead} need at least {n_stages + spec.lookahead}",
            source=scenario.source,
            key="mission.stages",
        )
    traj = np.empty((n_stages + 1, scenario.team.n_vehicles), dtype=np.int64)
    traj[0] = scenario.team.positions
    returns: list[float] = []
    times: list[float] = []
    fallbacks: list[str | None] = []
    leaders: list[int | None] = []
    plans: list[np.ndarray] = []
    for k in range(n_stages):
        window = field.window(k, spec.lookahead)
        try:
            plan = plan_lattice_with_fallback(spec, window, traj[k], algorithm)
        except InfeasibleError as exc:
            raise InfeasibleError(str(exc), stage=k) from exc
        except PlannerError as exc:
            raise ScenarioError(f"stage {k}: {exc}", source=scenario.source) from exc
        assert plan.paths is not None
        traj[k + 1] = plan.paths[:, 0]
        stage_return = 0.0
        for x in traj[k + 1]:
            stage_return = stage_return + field.value(k + 1, int(x))
        returns.append(stage_return)
        times.append(plan.elapsed_s)
        fallbacks.append(plan.fallback)
        leaders.append(plan.leader)
        plans.append(np.asarray(plan.paths, dtype=np.int64))
        if on_stage is not None:
            on_stage(
                PlannedStage(k, n_stages, tuple(map(int, traj[k])), plan, tuple(map(int, traj[k + 1])), stage_return)
            )
    traj.setflags(write=False)
    return SimulationResult(algorithm, traj, tuple(returns), tuple(times), tuple(fallbacks), tuple(leaders),
                            tuple(plans), spec=spec, field=field)
