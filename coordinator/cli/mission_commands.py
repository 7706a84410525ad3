"""Subcommands of the distributed system: ``mission``, ``netsim`` and ``agent``.

Registered in :data:`coordinator.cli.COMMAND_MODULES` through :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from coordinator.cli.app import Command, add_figure_argument, add_json_argument, add_max_memory_argument, positive_int
from coordinator.errors import CoordinatorError
from coordinator.mission.docker_engine import DEFAULT_IMAGE
from coordinator.mission.team import Runtime
from coordinator.recording.target import add_record_arguments, record_target
from netsim.messages import PROTOCOL_ALGORITHMS
from scenario import Scenario, ScenarioError, load_scenario
from scenario.outputs import check_writable

if TYPE_CHECKING:
    from coordinator.mission import Team
    from coordinator.mission.readiness import Waiting

__all__ = ["COMMANDS", "Runtime", "mission_team"]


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
    p.add_argument("--runtime", choices=[str(r) for r in Runtime], default=str(Runtime.PROCESS),
                   help="where the netsim and the agents run: one OS process each, one Docker container each, "
                        "or in this process on the in-memory network (default: %(default)s)")
    p.add_argument("--image", metavar="IMAGE", help="with --runtime docker: the coopsearch image (default: coopsearch:latest)")
    p.add_argument("--in-memory", action="store_true", help="the same as --runtime memory")
    p.add_argument("--connect", metavar="ENDPOINT", help="router endpoint (with --no-spawn: of a netsim started by hand)")
    p.add_argument("--no-spawn", action="store_true", help="do not start the netsim and agents; connect to running ones")
    p.add_argument("--mission", metavar="NAME", help="mission name (default: random when spawning, 'coopsearch' otherwise)")
    p.add_argument("--key-file", metavar="PATH", help="with --no-spawn: the mission HMAC key file (mode 0600)")
    p.add_argument("--wait", type=float, default=60.0, metavar="SECONDS",
                   help="how long the netsim and the agents may take to come up (with --no-spawn: to be reached and "
                        "to say Hello; default: %(default)s)")
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 client config (user/password, TLS)")
    p.add_argument("--report", metavar="FILE.json", help="also write the JSON report (as --json prints it) to FILE")
    add_max_memory_argument(p)
    add_record_arguments(p, agents=True)
    add_json_argument(p)
    add_figure_argument(p)


def _positive(name: str, value: float | None) -> None:
    if value is not None and not value > 0:
        raise ScenarioError(f"must be a positive number of seconds, got {value}", source="command line", key=name)


def mission_team(args: argparse.Namespace, *, on_waiting: Callable[[Waiting], None] | None = None,
                 on_warning: Callable[[str], None] | None = None) -> Team:
    """The team ``mission``'s flags ask for: in memory, spawned processes, containers, or parts started by hand.

    ``on_waiting`` and ``on_warning`` go to parts started by hand (see
    :class:`~coordinator.mission.HandStartedTeam`)."""
    from coordinator.mission import DockerTeam, HandStartedTeam, MemoryTeam, SpawnedTeam

    runtime = Runtime.MEMORY if args.in_memory else Runtime(args.runtime)
    if args.in_memory and args.runtime not in (Runtime.PROCESS, Runtime.MEMORY):
        raise ScenarioError(f"--in-memory contradicts --runtime {args.runtime}", source="command line", key="--runtime")
    if args.image is not None and runtime is not Runtime.DOCKER:
        raise ScenarioError("--image needs --runtime docker", source="command line", key="--image")
    if args.no_spawn and runtime is not Runtime.PROCESS:
        raise ScenarioError(f"--no-spawn connects to parts started by hand: not with --runtime {runtime}",
                            source="command line", key="--no-spawn")
    if runtime is Runtime.MEMORY:
        return MemoryTeam(algorithm=args.algorithm)
    if runtime is Runtime.DOCKER:
        if args.connect is not None:
            raise ScenarioError("--connect: the container runtime publishes the netsim's router itself",
                                source="command line", key="--connect")
        return DockerTeam(image=args.image or DEFAULT_IMAGE, zenoh_config=args.zenoh_config, ready_timeout_s=args.wait)
    if args.no_spawn:
        if args.connect is None:
            raise ScenarioError("--no-spawn needs --connect ENDPOINT", source="command line", key="--connect")
        return HandStartedTeam(args.connect, mission=args.mission, key_file=args.key_file,
                               zenoh_config=args.zenoh_config, connect_timeout_s=args.wait,
                               on_waiting=on_waiting, on_warning=on_warning)
    return SpawnedTeam(endpoint=args.connect, zenoh_config=args.zenoh_config, ready_timeout_s=args.wait)


def _run_mission(args: argparse.Namespace) -> int:
    from coordinator.cli import output
    from coordinator.cli.interrupts import sigterm_interrupts
    from coordinator.cli.output import format_mission, format_plane_mission
    from coordinator.cli.progress import Progress, StatusLine
    from coordinator.mission import MissionInterrupted, PlaneMissionReport, StageRecord, run_mission

    _positive("--period", args.period)
    _positive("--deadline", args.deadline)
    _positive("--wait", args.wait)
    scenario = load_scenario(args.scenario, stages=args.stages)
    waiting = StatusLine(enabled=False if args.json else None)
    team = mission_team(args, on_waiting=lambda w: waiting.show(w.line()),
                        on_warning=lambda text: print(f"coopsearch: warning: {text}", file=sys.stderr, flush=True))
    _check_memory(scenario, args)
    for flag, path in (("--report", args.report), ("--figure", args.figure)):
        if path:
            check_writable(path, flag)
    if args.no_spawn and getattr(args, "record_agents", False):
        raise ScenarioError("--record-agents: agents started by hand record with their own --record-dir and "
                            "--recording-id", source="command line", key="--record-agents")
    target = record_target(args, "coopsearch-mission.rrd")
    recorder = None
    if target is not None:
        from coordinator.recording.writer import MissionRecordingProcess

        recorder = MissionRecordingProcess(target, args.algorithm)
    stages = scenario.mission.stages if scenario.mission is not None else 1
    bar = None if args.json else Progress(stages, label=f"mission {args.algorithm}")

    def on_stage(rec: StageRecord) -> None:
        waiting.close()  # the team is up
        if bar is not None:
            bar.advance()

    interrupted: MissionInterrupted | None = None
    try:
        with sigterm_interrupts():
            result = run_mission(
                scenario, args.algorithm, team=team, stages=args.stages, mission=args.mission,
                period_s=args.period, budget_s=args.deadline, faults=args.faults, seed=args.seed,
                on_stage=on_stage, recorder=recorder, ready_timeout_s=args.wait,
            )
    except MissionInterrupted as exc:  # after a stage or more: report those, then end as interrupted
        result, interrupted = exc.report, exc
    finally:
        waiting.close()
        if bar is not None:
            bar.close()
    if args.report:
        _write_report(args.report, output.dumps(result.to_json()))
    if args.json:
        print(output.dumps(result.to_json()), flush=True)
    elif isinstance(result, PlaneMissionReport):
        print(format_plane_mission(result))
    else:
        print(format_mission(result))
    if interrupted is not None:
        if not args.json:
            flown = 1 if isinstance(result, PlaneMissionReport) else result.stages
            print(f"interrupted: the report covers the {flown} stage(s) flown of {stages}", flush=True)
        raise interrupted  # exit status 130, as for any interrupt
    if args.figure:
        from coordinator.cli.figure_commands import write_figure

        write_figure(result.to_json(), args.figure)
    return 0


def _check_memory(scenario: Scenario, args: argparse.Namespace) -> None:
    """Refuse, before anything starts, a mission whose planning on this machine would not fit ``--max-memory``."""
    from coordinator.memory import mission_need
    from scenario.memory import check_memory, memory_limit

    in_process = args.in_memory or Runtime(args.runtime) is Runtime.MEMORY
    need = mission_need(scenario, args.algorithm, spawn=not args.no_spawn, in_process=in_process, stages=args.stages)
    check_memory(need, memory_limit(args.max_memory))


def _write_report(path: str, text: str) -> None:
    try:
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    except OSError as exc:
        raise CoordinatorError(f"cannot write the report to {path}: {exc.strerror}") from exc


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
