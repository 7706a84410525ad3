"""Scenarios: the files a mission is described by, and the world every process shares.

Between :mod:`planners` (pure numpy) and the rest: :mod:`netsim`, :mod:`agent` and
:mod:`coordinator` processes all load a scenario through this package and see its team
through one world adapter (:mod:`scenario.world`).

:mod:`scenario.errors`
    :class:`ScenarioError`, the one error of bad input (exit status 2), and
    :class:`InputWarning`, the one warning of legal but pointless input.
:mod:`scenario.validate`
    Typed, key-naming access to parsed TOML/JSON tables.
:mod:`scenario.fields`
    Field CSV parsing and the seeded, 1/64-quantised random field.
:mod:`scenario.loader`
    Scenario TOML (either world) -> frozen :class:`Scenario`; the built-in scenarios.
:mod:`scenario.plane`
    The ``[plane]`` table -> :class:`~planners.plane.world.PlaneWorld`.
:mod:`scenario.problems`
    Problem JSON (``lattice`` / ``candidates``) -> planner input.
:mod:`scenario.world`
    The world adapter: team geometry, the radio's metric, the autopilot's contingency rule.

Formats: ``docs/formats.md`` and ``docs/plane.md``.
"""

from .errors import InputWarning, ScenarioError
from .loader import (
                     Lattice,
                     LatticeField,
                     Mission,
                     Scenario,
                     Team,
                     builtin_scenarios,
                     load_builtin_scenario,
                     load_scenario,
                     parse_scenario,
)

__all__ = [
    "ScenarioError",
    "InputWarning",
    "Scenario",
    "Team",
    "Lattice",
    "LatticeField",
    "Mission",
    "parse_scenario",
    "load_scenario",
    "builtin_scenarios",
    "load_builtin_scenario",
]
