"""``coopsearch keys generate N DIR``: one key file per party of a team started by hand.

Registered in :data:`coordinator.cli.COMMAND_MODULES` through :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse

from coordinator.cli.app import Command, positive_int
from coordinator.errors import CoordinatorError
from netsim.errors import NetsimError
from netsim.messages import write_party_files

__all__ = ["COMMANDS", "KeysError"]


class KeysError(CoordinatorError):
    """Key files that cannot be written where asked (exit status 2: bad input)."""

    exit_status = 2


def _configure_keys(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="keys_action", metavar="ACTION", required=True)
    gen = sub.add_parser("generate", help="write netsim.key, coordinator.key and agent-<i>.key (mode 0600)",
                         description="Write one key file per party of a team of N UAVs into DIR, from a fresh "
                                     "secret that is then forgotten. Give each part only its own file "
                                     "(--key-file): netsim.key to the netsim, agent-<i>.key to agent i, "
                                     "coordinator.key to `mission --no-spawn`.")
    gen.add_argument("agents", metavar="N", type=positive_int, help="the team's size")
    gen.add_argument("directory", metavar="DIR", help="where to write them (created 0700 if missing; must not hold them)")


def _run_keys(args: argparse.Namespace) -> int:
    try:
        written = write_party_files(args.agents, args.directory)
    except NetsimError as exc:
        raise KeysError(str(exc)) from exc
    for path in written:
        print(path)
    return 0


COMMANDS = [
    Command("keys", "write the key files of a team started by hand (one per party)", _configure_keys,
            "coordinator.cli.keys_commands:_run_keys"),
]
