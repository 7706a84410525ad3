"""The coordinator: scenarios, the centralised mission, reports and the ``coopsearch`` CLI.

Modules (one job each):

:mod:`coordinator.errors`
    ``CoordinatorError > ScenarioError`` (bad input, exit 2) and ``InfeasibleError`` (exit 3).
:mod:`coordinator.validate`
    Typed, key-naming access to parsed TOML/JSON tables.
:mod:`coordinator.fields`
    Field CSV parsing and the seeded, 1/64-quantised random field.
:mod:`coordinator.scenario`
    Scenario TOML -> frozen :class:`~coordinator.scenario.Scenario`.
:mod:`coordinator.problems`
    Problem JSON (``lattice`` / ``candidates``) -> planner input; :func:`~coordinator.problems.solve`.
:mod:`coordinator.simulate`
    The receding-horizon central run -> :class:`~coordinator.simulate.SimulationResult`.
:mod:`coordinator.report`, :mod:`coordinator.progress`
    JSON and tables; the stderr progress bar.
:mod:`coordinator.cli`
    ``main(argv) -> int`` and the subcommand registry.

Formats: ``docs/formats.md``.
"""

from .errors import CoordinatorError, InfeasibleError, ScenarioError
from .problems import CandidatesProblem, LatticeProblem, load_problem, solve
from .scenario import Scenario, load_builtin_scenario, load_scenario
from .simulate import SimulationResult, StageRecord, simulate

__all__ = [
    "CoordinatorError",
    "ScenarioError",
    "InfeasibleError",
    "Scenario",
    "load_scenario",
    "load_builtin_scenario",
    "LatticeProblem",
    "CandidatesProblem",
    "load_problem",
    "solve",
    "SimulationResult",
    "StageRecord",
    "simulate",
]
