"""The coordinator's own error: :class:`CoordinatorError` (exit status 1).

Bad input is :class:`scenario.ScenarioError` (exit 2) and a problem without a feasible
plan :class:`planners.InfeasibleError` (exit 3), wherever they are raised; the CLI maps
the three to one line on stderr and the exit status each class carries:

===============================  ======  ==========================================
class                            status  meaning
===============================  ======  ==========================================
:class:`CoordinatorError`        1       a mission that cannot start or finish
:class:`scenario.ScenarioError`  2       bad input (file, key, value, command line)
:class:`planners.InfeasibleError` 3      well-formed input, but no feasible plan
===============================  ======  ==========================================
"""

from __future__ import annotations

__all__ = ["CoordinatorError"]


class CoordinatorError(Exception):
    """A mission that cannot start or finish (a child that fails, a netsim that is gone).

    Attributes
    ----------
    exit_status : int
        Exit status of ``coopsearch`` when this error ends the command: 1.
    """

    exit_status: int = 1
