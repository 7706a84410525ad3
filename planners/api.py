"""One entry point per world: plan a stage with a named algorithm.

Algorithms (names used by the CLI and the protocols):

``optimal``
    Algorithm 3.3, the exact team optimum (fast chain DP).
``optimal-naive``
    Algorithm 3.3 as written (full matrix ``M``); the benchmark reference.
``best-leader``
    Algorithm 5.1.
``best-paths``
    Algorithm 6.1 (optimal best path).
``brute-force``
    Enumeration of the joint space; small instances only.

Fallback (:func:`plan_lattice_with_fallback`, used by receding-horizon simulation): a
heuristic that finds no feasible plan is replaced by the exact optimum, which finds one
whenever one exists over the window; if none exists over ``L`` steps the horizon is
shortened step by step and the shorter plan returned (its ``paths`` have fewer columns;
only the first step is executed). With ``0`` in ``U`` and a feasible current spacing,
flying straight is always feasible, so shortening only happens when ``U`` lacks ``0``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from .best_leader import best_leader, best_leader_lattice
from .best_paths import optimal_best_path, optimal_best_path_lattice
from .candidates import ChainProblem, team_return
from .chain_dp import brute_force, chain_dp, chain_dp_naive
from .errors import InfeasibleError, ProblemError
from .lattice import (
    FieldWindow,
    LatticeSpec,
    check_positions,
    lattice_problem,
    lattice_team_return,
    path_offsets,
)

__all__ = [
    "ALGORITHMS",
    "Plan",
    "plan_lattice",
    "plan_lattice_with_fallback",
    "plan_candidates",
    "lattice_paths",
]

ALGORITHMS: tuple[str, ...] = ("optimal", "optimal-naive", "best-leader", "best-paths", "brute-force")


@dataclass(frozen=True, eq=False)
class Plan:
    """A joint plan for one stage.

    Attributes
    ----------
    algorithm : str
    team_return : float
        Sum over vehicles (chain order) of each chosen candidate's return.
    choices : tuple of int
        Candidate index per vehicle (canonical path index on the lattice).
    paths : ndarray or None
        Lattice: positions at steps 1..L, shape (N, L), int64. ``None`` for candidate sets.
    elapsed_s : float
        Planning time (wall clock, seconds).
    fallback : str or None
        What replaced the requested algorithm, if anything (see module docs).
    leader : int or None
        The best leader, for ``best-leader``.
    """

    algorithm: str
    team_return: float
    choices: tuple[int, ...]
    paths: np.ndarray | None
    elapsed_s: float
    fallback: str | None = None
    leader: int | None = None


def _check_algorithm(algorithm: str) -> None:
    if algorithm not in ALGORITHMS:
        raise ProblemError(f"algorithm: unknown {algorithm!r} (choose from {', '.join(ALGORITHMS)})")


def lattice_paths(spec: LatticeSpec, positions: np.ndarray, choices: tuple[int, ...]) -> np.ndarray:
    """Positions at steps 1..L of canonical paths, shape (N, L)."""
    offs = path_offsets(spec)
    return np.asarray(positions, dtype=np.int64)[:, None] + offs[np.asarray(choices, dtype=np.int64)]


def _solve(problem: ChainProblem, algorithm: str) -> tuple[tuple[int, ...], int | None]:
    if algorithm == "optimal":
        return chain_dp(problem).choices, None
    if algorithm == "optimal-naive":
        return chain_dp_naive(problem).choices, None
    if algorithm == "brute-force":
        return brute_force(problem).choices, None
    if algorithm == "best-leader":
        r = best_leader(problem)
        return r.choices, r.leader
    return optimal_best_path(problem).choices, None


def plan_lattice(spec: LatticeSpec, window: FieldWindow, positions: np.ndarray, algorithm: str) -> Plan:
    """Plan one lattice stage.

    Parameters
    ----------
    spec : LatticeSpec
    window : FieldWindow
        Exactly ``spec.lookahead`` rows.
    positions : ndarray of int, shape (N,)
        Current positions, strictly increasing, spacing inside the band.
    algorithm : str
        One of :data:`ALGORITHMS`.

    Returns
    -------
    Plan

    Raises
    ------
    ProblemError
        Bad input.
    InfeasibleError
        No feasible plan for this algorithm.
    """
    _check_algorithm(algorithm)
    if window.rows.shape[0] != spec.lookahead:
        raise ProblemError(
            f"field.rows: expected exactly {spec.lookahead} rows (the look-ahead), got {window.rows.shape[0]}"
        )
    pos = check_positions(spec, window, positions)
    t0 = time.perf_counter()
    leader = None
    if algorithm == "best-leader":
        r = best_leader_lattice(spec, window, pos)
        choices, leader = r.choices, r.leader
    elif algorithm == "best-paths":
        choices = optimal_best_path_lattice(spec, window, pos).choices
    else:
        choices, _ = _solve(lattice_problem(spec, window, pos), algorithm)
    elapsed = time.perf_counter() - t0
    paths = lattice_paths(spec, pos, choices)
    return Plan(algorithm, lattice_team_return(window, paths), tuple(choices), paths, elapsed, leader=leader)


def plan_lattice_with_fallback(
    spec: LatticeSpec, window: FieldWindow, positions: np.ndarray, algorithm: str
) -> Plan:
    """:func:`plan_lattice`, falling back as the module docs say instead of failing.

    ``fallback`` says what replaced the requested algorithm; a shortened-horizon plan has
    ``paths`` of shape (N, h), h < L, and ``choices`` index the h-step enumeration.
    """
    try:
        return plan_lattice(spec, window, positions, algorithm)
    except InfeasibleError:
        pass
    if algorithm not in ("optimal", "optimal-naive", "brute-force"):
        try:
            return replace(plan_lattice(spec, window, positions, "optimal"), algorithm=algorithm, fallback="optimal")
        except InfeasibleError:
            pass
    for horizon in range(spec.lookahead - 1, 0, -1):
        short = replace(spec, lookahead=horizon)
        try:
            p = plan_lattice(short, FieldWindow(window.x_min, window.rows[:horizon]), positions, "optimal")
        except InfeasibleError:
            continue
        # Only the first step is executed: a shorter plan is as good a decision as any.
        return replace(p, algorithm=algorithm, fallback=f"optimal over {horizon} step{'s' if horizon > 1 else ''}")
    raise InfeasibleError("no feasible joint plan, even one step ahead")


def plan_candidates(problem: ChainProblem, algorithm: str) -> Plan:
    """Plan over explicit candidate sets (the ``candidates`` problem kind, Example 2).

    Returns a :class:`Plan` with ``paths=None``; ``choices`` index each vehicle's set.
    """
    _check_algorithm(algorithm)
    t0 = time.perf_counter()
    choices, leader = _solve(problem, algorithm)
    elapsed = time.perf_counter() - t0
    return Plan(algorithm, team_return(problem, choices), tuple(choices), None, elapsed, leader=leader)
