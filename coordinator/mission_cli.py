"""Subcommands of the distributed system: ``mission``, ``netsim`` and ``agent``.

Registered in :data:`coordinator.cli.COMMAND_MODULES` through :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import sys

from netsim.messages import PROTOCOL_ALGORITHMS

from .cli import Command, add_json_argument, positive_int
from .errors import ScenarioError
from .scenario import load_scenario

__all__ = ["COMMANDS"]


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


def _run_mission(args: argparse.Namespace) -> int:
    from . import report
    from .mission import run_mission
    from .progress import Progress

    _positive("--period", args.period)
    _positive("--deadline", args.deadline)
    scenario = load_scenario(args.scenario, stages=args.stages)
    stages = scenario.mission.stages if scenario.mission is not None else 1
    bar = None if args.json else Progress(stages, label=f"mission {args.algorithm}")
    try:
        result = run_mission(
            scenario, args.algorithm, stages=args.stages,
            transport="memory" if args.in_memory else "zenoh",
            connect=args.connect, spawn=not args.no_spawn, mission=args.mission,
            period_s=args.period, budget_s=args.deadline, key_file=args.key_file, zenoh_config=args.zenoh_config,
            faults=args.faults, seed=args.seed,
            on_stage=(lambda rec: bar.advance()) if bar is not None else None,
        )
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print(report.dumps(result.to_json()))
    elif scenario.world == "plane":
        from .plane_mission import format_plane_mission

        print(format_plane_mission(result))  # type: ignore[arg-type]
    else:
        print(format_mission(result))
    return 0


def format_mission(result) -> str:  # noqa: ANN001 - MissionReport, imported lazily
    """A readable summary of a mission and its comparison with the centralised run."""
    from .report import table

    j = result.to_json()
    msgs = j["messages"]["totals"]
    lat = [x for x in j["stage_latency_s"] if x is not None]
    cen = j["centralised"]
    lines = [
        f"mission {j['mission']}: {j['algorithm']} over {j['transport']}, {j['stages']} stages, "
        f"{len(j['trajectory'][0])} UAVs",
        "",
        table(
            ["run", "team return", "median stage latency"],
            [
                ["decentralised", f"{j['team_return']:.4g}", f"{1e3 * sorted(lat)[len(lat) // 2]:.2f} ms" if lat else "-"],
                ["centralised", f"{cen['team_return']:.4g}",
                 f"{1e3 * sorted(cen['plan_time_s'])[len(cen['plan_time_s']) // 2]:.2f} ms (planning)"],
            ],
        ),
        "",
        "matches centralised: " + ("yes, at every stage" if j["matches_centralised"]
                                   else f"NO, first divergence at stage {j['first_divergence']}"),
        f"radio: {msgs['sent']} sent, {msgs['delivered']} delivered, {msgs['dropped_range']} dropped (range), "
        f"{msgs['dropped_fault']} dropped (faults), {msgs['bytes']} bytes",
    ]
    if j["faults"]["applied"] or j["faults"]["coordinator"]:
        lines.append(f"faults: {len(j['faults']['applied'])} radio fault events, "
                     f"{len(j['faults']['coordinator'])} process events")
    lines.append(f"separation violations: {len(j['violations'])}"
                 + ("" if not j["violations"] else
                    " (first: stage {stage}, UAVs {pair}: {cause})".format(**j["violations"][0])))
    cmp = j["comparison"]
    if cmp["team_return_ratio"] is not None:
        lines.append(f"team return vs fault-free centralised: {cmp['team_return_ratio']:.3f}; "
                     f"{len(cmp['plan_differences'])} stages planned differently from the same state")
    if j["contingency_stages"]:
        lines.append("contingency flown: " + ", ".join(f"UAV {a} at stages {s}" for a, s in j["contingency_stages"].items()))
    if j["processes"].get("netsim"):
        lines.append(f"processes: netsim pid {j['processes']['netsim']}, agents {j['processes']['agents']}; "
                     f"startup {j['startup_s']:.2f} s")
    return "\n".join(lines)


def format_mission_row(missions: dict) -> list[str]:
    """One table row per protocol: match, latency, radio traffic."""
    from .report import table

    rows = []
    for alg, m in missions.items():
        j = m.to_json()
        lat = sorted(x for x in j["stage_latency_s"] if x is not None)
        msgs = j["messages"]["totals"]
        rows.append([
            alg, "yes" if j["matches_centralised"] else f"no (stage {j['first_divergence']})",
            f"{1e3 * lat[len(lat) // 2]:.1f}" if lat else "-", str(msgs["sent"] // max(1, j["stages"])),
            str(len(j["violations"])), f"{j['startup_s']:.1f}",
        ])
    return table(["protocol", "matches centralised", "median ms/stage", "radio msgs/stage", "violations",
                  "startup s"], rows).splitlines()


def _configure_netsim(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO.toml", nargs="?", help="take team size and comm_range from this scenario")
    p.add_argument("--listen", required=True, metavar="ENDPOINT", help="e.g. tcp/0.0.0.0:7447")
    p.add_argument("--mission", default="coopsearch", help="mission name (default: %(default)s)")
    p.add_argument("--agents", type=positive_int, help="team size (default: the scenario's)")
    p.add_argument("--comm-range", type=float, help="radio range (default: the scenario's comm_range)")
    p.add_argument("--faults", metavar="FAULTS.toml", help="fault schedule")
    p.add_argument("--seed", type=int, default=0, help="seed of the link model's random draws")
    p.add_argument("--key-file", metavar="PATH", help="mission HMAC key file (mode 0600)")
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 router config (user/password, TLS)")
    p.add_argument("--watch-stdin", action="store_true", help=argparse.SUPPRESS)


def _run_netsim(args: argparse.Namespace) -> int:
    from netsim.relay import main as relay_main

    agents, comm_range = args.agents, args.comm_range
    if args.scenario:
        scenario = load_scenario(args.scenario)
        if scenario.team is not None:
            agents = agents or scenario.team.n_vehicles
            comm_range = comm_range if comm_range is not None else scenario.team.comm_range
    if agents is None or comm_range is None:
        raise ScenarioError("give a SCENARIO or both --agents and --comm-range", source="command line", key="netsim")
    argv = ["--listen", args.listen, "--mission", args.mission, "--agents", str(agents),
            "--comm-range", repr(float(comm_range)), "--seed", str(args.seed)]
    for flag, value in (("--faults", args.faults), ("--key-file", args.key_file), ("--zenoh-config", args.zenoh_config)):
        if value:
            argv += [flag, value]
    if args.watch_stdin:
        argv.append("--watch-stdin")
    return relay_main(argv)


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
