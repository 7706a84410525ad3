"""The coordinator: centralised runs, mission control and the ``coopsearch`` CLI.

Subpackages, one job each (lower layers: :mod:`scenario`, :mod:`netsim`, :mod:`agent`):

:mod:`coordinator.central`
    The centralised reference runs of both worlds.
:mod:`coordinator.mission`
    Mission control: the stage clock, the Team seam and its runtimes, analysis and reports.
:mod:`coordinator.cli`
    The ``coopsearch`` command line: one module per command group, output, progress, figures.
:mod:`coordinator.errors`
    :class:`CoordinatorError` (exit status 1).

Formats: ``docs/formats.md``.
"""

from .errors import CoordinatorError

__all__ = ["CoordinatorError"]
