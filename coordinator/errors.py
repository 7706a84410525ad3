"""The coordinator's own error: :class:`CoordinatorError` (exit status 1).

Bad input is :class:`scenario.ScenarioError` (exit 2) and a problem without a feasible
plan :class:`planners.InfeasibleError` (exit 3), wherever they are raised; the CLI maps
the three to one line on stderr and the exit status each class carries:

===============================  ======  ==========================================
class                            status  meaning
===============================  ======  ==========================================
:class:`CoordinatorError`        1       a runtime failure: a mission that cannot start
                                         or finish, an engine or scheduler out of reach
:class:`scenario.ScenarioError`  2       bad input (file, key, value, command line)
:class:`planners.InfeasibleError` 3      well-formed input, but no feasible plan
===============================  ======  ==========================================

A subclass of :class:`CoordinatorError` for bad input its own code finds says 2 (a deployment's
output directory, an image of another version, a recording the viewer cannot show). The whole
table, with 0 and 130 (interrupted), is in ``docs/formats.md`` (*Errors and exit statuses*).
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
