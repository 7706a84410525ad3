"""Subcommands of the distributed system: ``mission``, ``netsim`` and ``agent``.

Registered in :data:`coordinator.cli.COMMAND_MODULES` through :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from coordinator.cli.app import Command, add_json_argument, positive_int
from netsim.messages import PROTOCOL_ALGORITHMS
from scenario import ScenarioError, load_scenario

if TYPE_CHECKING:
    from coordinator.mission import Team

__all__ = ["COMMANDS", "mission_team"]


def _configure_mission(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO.toml", help="a lattice scenario (docs/formats.md)")
    p.add_argument("--algorithm", "-a", choices=PROTOCOL_ALGORITHMS, default="optimal",
                   help="protocol the agents run (default: %(default)s)")
    p.add_argument("--stages", type=positive_int, metavar="K", help="override [mission] stages")
    p.add_argument("--period", type=float, metavar="SECONDS", help="fixed stage period (default: as fast as possible)")
    p.add_argument("--deadline", type=float, default=5.0, metavar="SECONDS",
                   help="each stage's deadline (default: %(default)s)")
    p.add_argument("--faults", metavar="FAULTS.toml", help="fault schedule (docs/faults.md)")
    p.add_argument("--seed", type=int, default=0, help="seed of the link model's random draws (default: 0)")
    p.add_argument("--in-memory", action="store_true",
                   help="run the identical protocol code in one process on the in-memory network")
    p.add_argument("--connect", metavar="ENDPOINT", help="router endpoint (with --no-spawn: of a netsim started by hand)")
    p.add_argument("--no-spawn", action="store_true", help="do not start the netsim and agents; connect to running ones")
    p.add_argument("--mission", metavar="NAME", help="mission name (default: random when spawning, 'coopsearch' otherwise)")
    p.add_argument("--key-file", metavar="PATH", help="with --no-spawn: the mission HMAC key file (mode 0600)")
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 client config (user/password, TLS)")
    add_json_argument(p)


def _positive(name: str, value: float | None) -> None:
    if value is not None and not value > 0:
        raise ScenarioError(f"must be a positive number of seconds, got {value}", source="command line", key=name)


def mission_team(args: argparse.Namespace) -> Team:
    """The team ``mission``'s flags ask for: in memory, spawned processes, or parts started by hand."""
    from coordinator.mission import HandStartedTeam, MemoryTeam, SpawnedTeam

    if args.in_memory:
        return MemoryTeam(algorithm=args.algorithm)
    if args.no_spawn:
        if args.connect is None:
            raise ScenarioError("--no-spawn needs --connect ENDPOINT", source="command line", key="--connect")
        return HandStartedTeam(args.connect, mission=args.mission, key_file=args.key_file,
                               zenoh_config=args.zenoh_config)
    return SpawnedTeam(endpoint=args.connect, zenoh_config=args.zenoh_config)


def _run_mission(args: argparse.Namespace) -> int:
    from coordinator.cli import output
    from coordinator.cli.output import format_mission, format_plane_mission
    from coordinator.cli.progress import Progress
    from coordinator.mission import PlaneMissionReport, run_mission

    _positive("--period", args.period)
    _positive("--deadline", args.deadline)
    scenario = load_scenario(args.scenario, stages=args.stages)
    team = mission_team(args)
    stages = scenario.mission.stages if scenario.mission is not None else 1
    bar = None if args.json else Progress(stages, label=f"mission {args.algorithm}")
    try:
        result = run_mission(
            scenario, args.algorithm, team=team, stages=args.stages, mission=args.mission,
            period_s=args.period, budget_s=args.deadline, faults=args.faults, seed=args.seed,
            on_stage=(lambda rec: bar.advance()) if bar is not None else None,
        )
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print(output.dumps(result.to_json()))
    elif isinstance(result, PlaneMissionReport):
        print(format_plane_mission(result))
    else:
        print(format_mission(result))
    return 0


def _configure_netsim(p: argparse.ArgumentParser) -> None:
    from netsim.relay import configure_parser

    configure_parser(p)


def _run_netsim(args: argparse.Namespace) -> int:
    from netsim.relay import run

    return run(args)


def _configure_agent(p: argparse.ArgumentParser) -> None:
    from agent.main import configure_parser

    configure_parser(p)


def _run_agent(args: argparse.Namespace) -> int:
    from agent.main import run

    return run(args)


COMMANDS = [
    Command("mission", "fly a scenario with one process per UAV over Zenoh and compare with the centralised run",
            _configure_mission, _run_mission),
    Command("netsim", "run the netsim (Zenoh router + radio model) for a team started by hand",
            _configure_netsim, _run_netsim),
    Command("agent", "run one UAV process (connects to a netsim)", _configure_agent, _run_agent),
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
