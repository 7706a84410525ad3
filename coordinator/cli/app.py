"""The ``coopsearch`` command line: a registry of subcommands.

Each subcommand is a :class:`Command`: a name, a one-line help, a ``configure`` function
that adds its arguments to an :mod:`argparse` sub-parser, and a ``run`` function that
takes the parsed arguments and returns the exit status. ``run`` may be given as a
``"module:function"`` string, imported only when that subcommand runs, so heavy
dependencies of one subcommand (Zenoh for ``mission``) never slow down the others.

Adding a subcommand (``mission``, ``netsim``, ``agent``, ``fault``, ...): write a module
whose top level imports nothing heavy and defines ``COMMANDS = [Command(...), ...]``, and
add the module's dotted name to :data:`COMMAND_MODULES`. ``run`` raises
:class:`~coordinator.errors.CoordinatorError` subclasses for bad input or infeasibility;
:func:`main` turns them into one line on stderr and the class's exit status.

Exit statuses: 0 success, 2 bad input (including bad command lines, and planning that would need
more memory than ``--max-memory``, or ran out of it), 3 no feasible plan, 130 interrupted
(Ctrl-C), 1 any other refusal by the coordinator.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NoReturn

from coordinator.central.lattice import PlannedStage, SimulationResult, simulate
from coordinator.cli import output
from coordinator.cli.progress import Progress
from coordinator.errors import CoordinatorError
from coordinator.recording.target import RecordTarget, add_record_arguments, record_target
from planners import ALGORITHMS, InfeasibleError
from scenario import Scenario, load_builtin_scenario, load_scenario
from scenario.errors import InputWarning, ScenarioError
from scenario.memory import DEFAULT_FRACTION, check_memory, memory_limit, out_of_memory_message, size_argument
from scenario.outputs import check_writable
from scenario.problems import load_problem, solve

__all__ = [
    "Command",
    "COMMAND_MODULES",
    "commands",
    "register",
    "build_parser",
    "main",
    "positive_int",
    "add_algorithm_argument",
    "add_max_memory_argument",
    "add_json_argument",
    "add_figure_argument",
    "DEMO_ALGORITHMS",
    "DEMO_SCENARIO",
]

#: Modules that contribute subcommands through a module-level ``COMMANDS`` list.
COMMAND_MODULES: tuple[str, ...] = ("coordinator.cli.mission_commands", "coordinator.cli.fault_commands",
                                     "coordinator.cli.deploy_commands", "coordinator.cli.view_commands",
                                     "coordinator.cli.figure_commands", "coordinator.cli.sweep_commands",
                                     "coordinator.cli.keys_commands")

#: What ``coopsearch demo`` compares (brute force and the naive reference are too slow).
DEMO_ALGORITHMS: tuple[str, ...] = tuple(a for a in ALGORITHMS if a not in ("brute-force", "optimal-naive"))

#: The built-in scenario ``coopsearch demo`` flies.
DEMO_SCENARIO: str = "example1"

Runner = Callable[[argparse.Namespace], int]


@dataclass(frozen=True)
class Command:
    """One subcommand.

    Attributes
    ----------
    name : str
        As typed on the command line.
    help : str
        One line, shown by ``coopsearch --help``.
    configure : callable
        ``configure(parser)`` adds the subcommand's arguments.
    run : callable or str
        ``run(args) -> int``, or ``"package.module:function"`` resolved on first use.
    """

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Runner | str

    def runner(self) -> Runner:
        """The ``run`` function, importing its module if it was given by name."""
        if callable(self.run):
            return self.run
        module, _, func = self.run.partition(":")
        return getattr(importlib.import_module(module), func)


_REGISTRY: dict[str, Command] = {}


def register(command: Command) -> Command:
    """Add a subcommand to the registry (names must be unique)."""
    if command.name in _REGISTRY:
        raise ValueError(f"subcommand {command.name!r} is already registered")
    _REGISTRY[command.name] = command
    return command


def commands() -> dict[str, Command]:
    """Every registered subcommand, built-in ones first, then :data:`COMMAND_MODULES`' ones."""
    for module in COMMAND_MODULES:
        for cmd in getattr(importlib.import_module(module), "COMMANDS", ()):
            if cmd.name not in _REGISTRY:
                register(cmd)
    return dict(_REGISTRY)


class _UsageError(Exception):
    """A bad command line, reported as one line (argparse would print usage and a message)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # noqa: D102 - argparse hook
        raise _UsageError(f"{self.prog}: {message} (see {self.prog.split()[0]} --help)")


def positive_int(text: str) -> int:
    """``argparse`` type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def add_max_memory_argument(parser: argparse.ArgumentParser) -> None:
    """``--max-memory SIZE``: the most the command's planning may need (checked before it plans)."""
    parser.add_argument("--max-memory", type=size_argument, metavar="SIZE",
                        help="refuse to plan if planning would need more memory than SIZE (2G, 512M, bytes; "
                             f"default: {int(DEFAULT_FRACTION * 100)} %% of the memory available)")


def add_algorithm_argument(parser: argparse.ArgumentParser, choices: Sequence[str] = ALGORITHMS) -> None:
    """``--algorithm`` with the planners' names (default ``optimal``)."""
    parser.add_argument(
        "--algorithm", "-a", choices=tuple(choices), default="optimal", help="planner (default: %(default)s)"
    )


def add_json_argument(parser: argparse.ArgumentParser) -> None:
    """``--json``: one JSON object on stdout instead of tables (and no progress bar)."""
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of tables")


def add_figure_argument(parser: argparse.ArgumentParser) -> None:
    """``--figure FIG.png``: after the run, also draw the report's default figure (as ``figure`` does)."""
    parser.add_argument("--figure", metavar="FIG.png", help="also draw the report's default figure (see `figure`)")


def _write_figure(report: dict, path: str | None) -> None:
    if path:
        from coordinator.cli.figure_commands import write_figure

        write_figure(report, path)


# --- built-in subcommands ------------------------------------------------------------


def _configure_plan(p: argparse.ArgumentParser) -> None:
    p.add_argument("problem", metavar="PROBLEM.json", help="a lattice or candidates problem (docs/formats.md)")
    add_algorithm_argument(p)
    add_max_memory_argument(p)
    add_json_argument(p)


def _configure_simulate(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO.toml", help="a lattice or plane scenario (docs/formats.md)")
    add_algorithm_argument(p)
    p.add_argument("--stages", type=positive_int, metavar="K", help="override [mission] stages (lattice)")
    p.add_argument(
        "--export-problem", metavar="FILE", help="plane scenarios: also write the candidates problem solved"
    )
    add_max_memory_argument(p)
    add_record_arguments(p, agents=False)
    add_json_argument(p)
    add_figure_argument(p)


def _configure_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stages", type=positive_int, metavar="K", help="stages to fly (default: the scenario's)")
    p.add_argument("--central-only", action="store_true",
                   help="skip the distributed run (one process per UAV over Zenoh)")
    add_max_memory_argument(p)
    add_json_argument(p)


def _run_plan(args: argparse.Namespace) -> int:
    from coordinator.memory import plan_need

    problem = load_problem(args.problem)
    check_memory(plan_need(problem, args.algorithm), memory_limit(args.max_memory))
    plan = solve(problem, args.algorithm)
    print(output.dumps(output.plan_json(plan, problem)) if args.json else output.format_plan(plan, problem))
    return 0


def _simulate_lattice(scenario: Scenario, algorithm: str, *, json_out: bool, label: str = "",
                      record: RecordTarget | None = None) -> SimulationResult:
    stages = scenario.mission.stages  # type: ignore[union-attr]
    recording = None
    if record is not None:
        # In this process: a simulation is over before a recorder process could have imported rerun.
        from coordinator.recording.session import SimulationRecording

        recording = SimulationRecording(record)
        recording.lattice(scenario, algorithm)
    # The bar goes to stderr and only on a terminal; --json output is never decorated.
    try:
        with Progress(stages, label or f"simulate {algorithm}", enabled=None if not json_out else False) as bar:
            def advance(stage: PlannedStage) -> None:
                if recording is not None:
                    recording.stage(stage)
                bar.advance()

            result = simulate(scenario, algorithm, on_stage=advance)
        if recording is not None:
            recording.lattice_done(result)
        return result
    finally:
        if recording is not None:
            recording.close()


def _simulate_plane(scenario: Scenario, args: argparse.Namespace) -> int:
    # Imported here: the plane world pulls in scipy and networkx, which lattice runs never need.
    from coordinator.central.plane import format_plane, simulate_plane, write_problem
    from coordinator.memory import candidates_need, team_need
    from planners import ChainProblem
    from scenario.world import PlaneTeam, load_plane_world

    if args.stages is not None:
        raise ScenarioError("plane scenarios are planned in one stage (L = 1)", source="command line", key="--stages")
    target = record_target(args, "coopsearch-simulate.rrd")
    team = PlaneTeam.of(load_plane_world(scenario), source=scenario.source)
    limit = memory_limit(args.max_memory)
    check_memory(team_need(team, args.algorithm, 1), limit)

    def check_problem(problem: ChainProblem) -> None:
        check_memory(candidates_need(problem, args.algorithm), limit)

    world = team.plane
    result = simulate_plane(world, args.algorithm, check_problem=check_problem)
    if target is not None:
        from coordinator.recording.session import SimulationRecording

        SimulationRecording(target).plane(world, result)
    if args.export_problem:
        write_problem(args.export_problem, result.world, result.candidates)
    print(output.dumps(result.to_json()) if args.json else format_plane(result))
    _write_figure(result.to_json(), args.figure)
    return 0


def _run_simulate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, stages=args.stages)
    if args.figure:
        check_writable(args.figure, "--figure")
    if scenario.world == "plane":
        return _simulate_plane(scenario, args)
    if args.export_problem:
        raise ScenarioError("only plane scenarios export a problem", source="command line", key="--export-problem")
    from coordinator.memory import simulate_need

    check_memory(simulate_need(scenario, args.algorithm), memory_limit(args.max_memory))
    result = _simulate_lattice(scenario, args.algorithm, json_out=args.json,
                               record=record_target(args, "coopsearch-simulate.rrd"))
    print(output.dumps(result.to_json()) if args.json else output.format_simulation(result, scenario))
    _write_figure(result.to_json(), args.figure)
    return 0


def _run_demo(args: argparse.Namespace) -> int:
    from coordinator.memory import mission_need, simulate_need

    scenario = load_builtin_scenario(DEMO_SCENARIO, stages=args.stages)
    limit = memory_limit(args.max_memory)
    for alg in DEMO_ALGORITHMS:
        check_memory(simulate_need(scenario, alg), limit)
        if not args.central_only:
            check_memory(mission_need(scenario, alg), limit)
    results = {
        alg: _simulate_lattice(scenario, alg, json_out=args.json, label=f"demo {alg:<12}") for alg in DEMO_ALGORITHMS
    }
    missions = {} if args.central_only else _demo_missions(scenario, json_out=args.json)
    if args.json:
        print(output.dumps({"scenario": DEMO_SCENARIO, "runs": [r.to_json() for r in results.values()],
                            "missions": {a: m.to_json() for a, m in missions.items()}}))
    else:
        print(output.format_demo(scenario, results))
        if missions:
            print("\nThe same team as separate OS processes (one per UAV, plus the netsim), over Zenoh:")
            for line in output.format_mission_row(missions):
                print(line)
    return 0


def _demo_missions(scenario: Scenario, *, json_out: bool) -> dict:
    """Fly the demo scenario decentralised, one process per UAV, for each protocol."""
    from coordinator.mission import PROTOCOL_ALGORITHMS, StageRecord, run_mission

    out = {}
    stages = scenario.mission.stages if scenario.mission is not None else 1
    for alg in PROTOCOL_ALGORITHMS:
        bar = Progress(stages, label=f"mission {alg:<12}", enabled=None if not json_out else False)
        def advance(rec: StageRecord, bar: Progress = bar) -> None:
            bar.advance()

        try:
            out[alg] = run_mission(scenario, alg, on_stage=advance)
        finally:
            bar.close()
    return out


register(Command("plan", "plan one stage of a problem file", _configure_plan, _run_plan))
register(
    Command(
        "simulate",
        "fly a scenario centrally, replanning every stage",
        _configure_simulate,
        _run_simulate,
    )
)
register(
    Command(
        "demo",
        "fly the paper's Example 1 (7 UAVs, L = 5) with every fast algorithm and compare",
        _configure_demo,
        _run_demo,
    )
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one sub-parser per registered :class:`Command`."""
    parser = _Parser(
        prog="coopsearch",
        description="Cooperative search by a UAV team (Beard & McLain, CDC 2003).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in commands().values():
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        cmd.configure(p)
        p.set_defaults(_command=cmd)
    return parser


def _fail(prefix: str, message: str) -> None:
    print(f"coopsearch: {prefix}: {' '.join(str(message).split())}", file=sys.stderr)


def _show_warning(show: Callable[..., None]) -> Callable[..., None]:
    """``warnings.showwarning`` that prints an :class:`InputWarning` as one line, others as ``show`` does."""

    def show_warning(message: Warning | str, category: type[Warning], *args: object, **kwargs: object) -> None:
        if issubclass(category, InputWarning):
            _fail("warning", str(message))
        else:
            show(message, category, *args, **kwargs)

    return show_warning


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``coopsearch`` with ``argv`` (default ``sys.argv[1:]``); return the exit status.

    Never lets a traceback escape for bad input, infeasibility or Ctrl-C: those end with
    one line on stderr. Every :class:`~scenario.errors.InputWarning` is one line on stderr
    too (``coopsearch: warning: ...``), each time it is issued. Unexpected exceptions (bugs)
    propagate.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("always", InputWarning)
        warnings.showwarning = _show_warning(warnings.showwarning)
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help / --version
            return int(exc.code or 0)
        return int(args._command.runner()(args))
    except _UsageError as exc:
        _fail("error", str(exc))
        return 2
    except InfeasibleError as exc:
        _fail("no feasible plan", str(exc))
        return exc.exit_status
    except ScenarioError as exc:
        _fail("error", str(exc))
        return exc.exit_status
    except CoordinatorError as exc:
        _fail("error", str(exc))
        return exc.exit_status
    except MemoryError as exc:  # what the estimate did not foresee, or a limit below it (ulimit -v)
        _fail("error", out_of_memory_message(exc))
        return 2
    except KeyboardInterrupt:
        print("\ncoopsearch: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (e.g. `| head`); silence the flush at exit as Python's docs advise.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
