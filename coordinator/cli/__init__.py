"""The ``coopsearch`` command line: one module per command group.

:mod:`coordinator.cli.app`
    The subcommand registry, ``plan`` / ``simulate`` / ``demo``, and :func:`main`.
:mod:`coordinator.cli.mission_commands`
    ``mission``, ``netsim`` and ``agent``.
:mod:`coordinator.cli.fault_commands`
    ``fault``: live faults for a running mission.
:mod:`coordinator.cli.deploy_commands`
    ``deploy``: a mission as a Compose project (``deploy compose``).
:mod:`coordinator.cli.output`, :mod:`coordinator.cli.progress`
    JSON and tables; the stderr progress bar.
:mod:`coordinator.cli.figure_commands`
    ``figure``: a report drawn in the style of the paper's figures (:mod:`coordinator.figures`).
"""

from .app import Command, build_parser, commands, main, register

__all__ = ["Command", "build_parser", "commands", "main", "register"]
