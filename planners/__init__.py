"""Centralised cooperative path planners (pure functions on numpy arrays).

No I/O, no clocks except the planning-time measurement in :mod:`planners.api`.
Algorithm numbers refer to Beard & McLain, IEEE CDC 2003.
"""

from .api import ALGORITHMS, Plan, lattice_paths, plan_candidates, plan_lattice, plan_lattice_with_fallback
from .candidates import CandidateSet, ChainProblem, PairSet, explicit_problem, is_feasible, team_return
from .errors import InfeasibleError, PlannerError, ProblemError
from .lattice import DEFAULT_CONTROLS, FieldWindow, LatticeSpec, lattice_problem, path_offsets

__all__ = [
    "ALGORITHMS",
    "Plan",
    "plan_lattice",
    "plan_lattice_with_fallback",
    "plan_candidates",
    "lattice_paths",
    "CandidateSet",
    "ChainProblem",
    "PairSet",
    "explicit_problem",
    "is_feasible",
    "team_return",
    "PlannerError",
    "ProblemError",
    "InfeasibleError",
    "DEFAULT_CONTROLS",
    "FieldWindow",
    "LatticeSpec",
    "lattice_problem",
    "path_offsets",
]
