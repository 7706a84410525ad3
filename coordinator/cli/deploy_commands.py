"""``coopsearch deploy``: write what runs a mission outside this process's control.

Usage::

    coopsearch deploy compose SCENARIO.toml --out DIR [--image IMAGE] [--algorithm A] [--stages K]
        [--seed S] [--faults FAULTS.toml] [--mission NAME] [--force]

writes DIR (see :mod:`coordinator.deploy.bundle`); ``cd DIR && docker-compose up
--abort-on-container-exit --exit-code-from coordinator`` then flies the mission and leaves the
coordinator's JSON report in ``DIR/report.json`` (``docker stack deploy -c DIR/stack.yaml NAME``
flies it on a swarm). The inputs are checked as ``coopsearch mission``
checks them, so a bad scenario, stage count or fault schedule fails here (exit 2, one line),
not in a container. Needs no Docker engine.

Registered in :data:`coordinator.cli.app.COMMAND_MODULES` through :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import os
import secrets
from pathlib import Path

from coordinator.cli.app import Command, positive_int
from coordinator.mission.docker_engine import DEFAULT_IMAGE, container_user
from netsim.messages import PROTOCOL_ALGORITHMS
from scenario.wording import counted

__all__ = ["COMMANDS", "RUN_HINT"]

#: How to fly a written mission directory.
RUN_HINT = "docker-compose up --abort-on-container-exit --exit-code-from coordinator"


def _configure_deploy(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="deploy_action", metavar="ACTION", required=True)
    c = sub.add_parser("compose", help="a Compose project: the netsim, one service per agent, the coordinator",
                       description="Write DIR/compose.yaml, the scenario, the fault schedule and a fresh mission key; "
                                   f"then `cd DIR && {RUN_HINT}` flies the mission and leaves DIR/report.json.")
    c.add_argument("scenario", metavar="SCENARIO.toml", help="a lattice or plane scenario (docs/formats.md)")
    c.add_argument("--out", required=True, metavar="DIR", help="the mission directory to write (new, or empty)")
    c.add_argument("--image", default=DEFAULT_IMAGE, metavar="IMAGE", help="the coopsearch image (default: %(default)s)")
    c.add_argument("--algorithm", "-a", choices=PROTOCOL_ALGORITHMS, default="optimal",
                   help="protocol the agents run (default: %(default)s)")
    c.add_argument("--stages", type=positive_int, metavar="K", help="override [mission] stages")
    c.add_argument("--seed", type=int, default=0, help="seed of the link model's random draws (default: 0)")
    c.add_argument("--faults", metavar="FAULTS.toml", help="fault schedule (docs/faults.md); link faults only")
    c.add_argument("--mission", metavar="NAME", help="mission name (default: random)")
    c.add_argument("--force", action="store_true", help="write into a directory that is not empty")


def _run_deploy(args: argparse.Namespace) -> int:
    from coordinator.deploy import (
        ComposeConfig,
        DeployError,
        compose_document,
        dump_compose,
        stack_document,
        write_bundle,
    )
    from coordinator.deploy.bundle import check_target
    from coordinator.mission import mission_setup
    from coordinator.mission.crashes import crash_plan, disconnect_plan
    from netsim.errors import NetsimError
    from netsim.keys import validate_mission
    from scenario import load_scenario
    from scenario.inputs import scenario_inputs

    mission = args.mission if args.mission is not None else f"m{secrets.token_hex(4)}"
    try:
        validate_mission(mission)
    except NetsimError as exc:
        raise DeployError(f"--mission: {exc}") from exc
    out = Path(args.out)
    check_target(out, force=args.force)
    scenario = load_scenario(args.scenario, stages=args.stages)
    setup = mission_setup(scenario, stages=args.stages, mission=mission, faults=args.faults, seed=args.seed)
    if crash_plan(setup.faults) or disconnect_plan(setup.faults):
        raise DeployError(f"{args.faults}: crash and disconnect faults need a runtime that controls the parts "
                          "(coopsearch mission --runtime docker); a Compose mission takes link faults only")
    user, uid = container_user()
    cfg = ComposeConfig(mission=mission, n_agents=setup.world.n_vehicles, image=args.image, algorithm=args.algorithm,
                        stages=args.stages if scenario.world == "lattice" else None, seed=args.seed,
                        faults=args.faults is not None, user=user)
    about = (f"coopsearch mission {mission}: the netsim, {counted(cfg.n_agents, 'agent')} and the coordinator "
             f"({args.algorithm}, seed {args.seed}).\n")
    report = "The coordinator's JSON report: report.json (out/report.json)."
    bundle = write_bundle(out, compose_text=dump_compose(compose_document(cfg), header=f"{about}Run from this directory: "
                                                         f"{RUN_HINT}\n{report}"),
                          stack_text=dump_compose(stack_document(cfg), header=f"{about}On a swarm manager, from this "
                                                  f"directory: docker stack deploy -c stack.yaml {mission}\n{report}\n"
                                                  f"When the coordinator's task is Complete: docker stack rm {mission}"),
                          scenario=Path(args.scenario), inputs=scenario_inputs(scenario),
                          faults=None if args.faults is None else Path(args.faults),
                          owner_uid=uid if uid != os.getuid() else None, force=args.force)
    print(f"wrote {bundle.compose} (mission {mission}, {counted(cfg.n_agents, 'agent')}); run: cd {bundle.root} && {RUN_HINT}")
    return 0


COMMANDS = [
    Command("deploy", "write what runs a mission elsewhere (compose: a Compose project)", _configure_deploy, _run_deploy),
]
