"""One UAV as an OS process: ``coopsearch agent --id N --connect ENDPOINT SCENARIO``.

The process loads the scenario (mission parameters and, for its sensor only, the field),
connects to the mission's Zenoh router (hosted by the netsim), and runs its protocol
until the coordinator says Shutdown, the coordinator's liveliness token stays away for
``--coordinator-grace`` seconds (the coordinator died; a cut network that comes back sooner
only costs the agent its state, which the coordinator's Rejoin restores), or — with
``--watch-stdin`` — its parent closes our stdin.

Exit status: 0 after the coordinator's Shutdown (or its stdin closed); 1 if it cannot reach the
router or gave up on a coordinator out of sight; 2 for bad input; 130 on Ctrl-C.

The algorithm of each stage is the one the coordinator's StageStart names, so agents
started by hand need no algorithm flag. The mission key (HMAC) comes from
``$COOPSEARCH_KEY_FILE`` / ``$COOPSEARCH_KEY`` or ``--key-file``, never the command line.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from collections.abc import Sequence

import numpy as np

from netsim.endpoints import no_key_warning
from netsim.errors import NetsimError
from netsim.messages import Party, load_keyring
from netsim.stdin_watch import watch_stdin
from netsim.transport import Node
from planners import ProblemError
from scenario import ScenarioError, load_scenario
from scenario.memory import DEFAULT_FRACTION, check_memory, memory_limit, out_of_memory_message, size_argument
from scenario.world import team_world

from .memory import agent_need
from .protocol import AgentProtocol
from .recording import agent_recorder
from .runner import AgentRunner
from .worlds import own_world

__all__ = ["COORDINATOR_GRACE_S", "CUT_OFF_GRACE_FACTOR", "CONNECT_TIMEOUT_S", "configure_parser", "run", "main"]

#: How long an agent waits for a coordinator that went out of reach (a cut network comes back;
#: a dead coordinator does not), seconds.
COORDINATOR_GRACE_S = 10.0
#: How many times that an agent cut off from the router (the netsim out of sight too) waits.
CUT_OFF_GRACE_FACTOR = 10
#: How long an agent keeps trying to reach its router on start, seconds.
CONNECT_TIMEOUT_S = 10.0
#: The shutdown reason of an agent that gave up on its coordinator.
COORDINATOR_LOST = "coordinator lost"


def configure_parser(p: argparse.ArgumentParser) -> None:
    """Arguments of ``coopsearch agent``."""
    p.add_argument("scenario", metavar="SCENARIO", help="scenario TOML (the same file the coordinator flies)")
    p.add_argument("--id", type=int, required=True, dest="index", help="this UAV's index in the chain, 0-based")
    p.add_argument("--connect", required=True, metavar="ENDPOINT", help="the netsim's router, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--mission", default="coopsearch", help="mission name (default: coopsearch)")
    p.add_argument("--key-file", metavar="PATH", help="this agent's key file, or the mission secret (mode 0600)")
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 client config (user/password, TLS)")
    p.add_argument("--watch-stdin", action="store_true", help="exit when stdin closes (dies with its parent)")
    p.add_argument("--stages", type=int, metavar="K",
                   help="the mission's stage count, when it overrides the scenario's (a random field extends with it)")
    p.add_argument("--pair-cache", metavar="DIR",
                   help="load the lattice's feasible path pairs from here (written by the coordinator)")
    p.add_argument("--rejoin", action="store_true",
                   help="a restart mid-mission: wait for the coordinator's Rejoin before planning")
    p.add_argument("--record-dir", metavar="DIR",
                   help="record what this agent knows into DIR/agent-N-PID.rrd (the coordinator merges it)")
    p.add_argument("--recording-id", metavar="ID", help="with --record-dir: the coordinator's recording id")
    p.add_argument("--max-memory", type=size_argument, metavar="SIZE",
                   help="refuse to join if this UAV's planning would need more memory than SIZE (2G, 512M, bytes; "
                        f"default: {int(DEFAULT_FRACTION * 100)} %% of the memory available)")
    p.add_argument("--coordinator-grace", type=float, default=COORDINATOR_GRACE_S, metavar="SECONDS",
                   help="how long the coordinator may be out of sight, the router in reach, before this agent gives up "
                        "(default: %(default)s; cut off from the router too: ten times that)")


def run(args: argparse.Namespace) -> int:
    """Run one agent process; returns the exit status."""
    from netsim.zenoh_transport import ZenohTransport, use_mission_runtime

    try:
        team = team_world(load_scenario(args.scenario, stages=args.stages))
        team.check_agent(args.index)
        need = agent_need(team, args.index, pairs="mapped" if args.pair_cache else "built")
        check_memory(need, memory_limit(args.max_memory))
        world = own_world(team, args.index)
        keys = load_keyring(Party.AGENT, team.n_vehicles, args.index, path=args.key_file)
        if args.pair_cache:
            team.load_precomputed(args.pair_cache)
    except (ScenarioError, NetsimError, ProblemError, OSError) as exc:
        print(f"coopsearch agent: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError as exc:
        print(f"coopsearch agent: error: {out_of_memory_message(exc)}", file=sys.stderr)
        return 2
    n, position = team.n_vehicles, np.array(team.starts[args.index])
    proto = AgentProtocol(
        index=args.index, n_agents=n, algorithm="optimal", world=world,
        position=position, mission=args.mission, synced=not args.rejoin,
    )
    if (args.record_dir is None) != (args.recording_id is None):
        print("coopsearch agent: error: --record-dir and --recording-id go together", file=sys.stderr)
        return 2
    try:
        recorder = agent_recorder(team, args.record_dir, args.recording_id, args.index, os.getpid())
    except (OSError, RuntimeError) as exc:
        print(f"coopsearch agent: error: cannot record to {args.record_dir}: {exc}", file=sys.stderr)
        return 2
    runner = AgentRunner(proto, keys=keys, recorder=recorder)
    seen_coordinator = threading.Event()

    gone: dict[str, float] = {}  # "coordinator" / "netsim": since when its liveliness is away

    def on_peer(role: str, ident: int, alive: bool) -> None:
        # Only the mission's coordinator (id 0) counts: a fault tool or monitor connecting
        # as another coordinator node must neither re-announce us nor end the mission.
        if role == "coordinator" and ident == 0:
            if alive:
                seen_coordinator.set()
                gone.pop(role, None)
                runner.hello()  # a coordinator that started after us missed the first Hello
            elif seen_coordinator.is_set():
                # Our session to the team was cut, or the coordinator died: what the autopilot
                # flies meanwhile is not ours to know. Wait for it to come back, a while.
                runner.lose_sync()
                gone[role] = time.monotonic()
        elif role == "netsim":
            if alive:
                gone.pop(role, None)
            else:
                gone[role] = time.monotonic()
        elif role == "agent":
            runner.peer(role, ident, alive)  # a neighbour whose token went reads as a link down

    def finished() -> bool:
        if "coordinator" in gone:
            # With the router in reach, a coordinator that stays away has died; with the router
            # gone too, this agent is cut off and waits longer for the network to return.
            grace = args.coordinator_grace * (1 if "netsim" not in gone else CUT_OFF_GRACE_FACTOR)
            if time.monotonic() - gone["coordinator"] > grace:
                runner.done = True  # nobody will end this mission
                runner.shutdown_reason = COORDINATOR_LOST
        return runner.done

    me = f"coopsearch agent {args.index}"
    if keys is None and (warning := no_key_warning(args.connect)) is not None:
        print(f"{me}: warning: {warning}", file=sys.stderr, flush=True)

    def on_retry(attempts: int, elapsed_s: float) -> None:
        if attempts == 1:
            print(f"{me}: the router at {args.connect} does not answer yet; retrying for up to "
                  f"{CONNECT_TIMEOUT_S:.0f} s", file=sys.stderr, flush=True)

    use_mission_runtime()  # this process holds one session: ours
    try:
        transport = ZenohTransport(
            args.mission, Node.agent(args.index), args.connect, runner.handle,
            peer_handler=on_peer, config_file=args.zenoh_config, inline=True,
            connect_timeout=CONNECT_TIMEOUT_S, on_retry=on_retry,
        )
    except NetsimError as exc:
        print(f"coopsearch agent {args.index}: error: {exc}", file=sys.stderr)
        return 1
    try:
        with transport:
            runner.bind(transport)
            if args.watch_stdin:
                def stop() -> None:
                    runner.done = True
                    transport.stop()

                watch_stdin(stop)
            runner.hello()
            transport.run(until=finished)
    except MemoryError as exc:
        print(f"coopsearch agent {args.index}: error: {out_of_memory_message(exc)}", file=sys.stderr)
        return 2
    finally:
        if recorder is not None:
            recorder.close()
    if runner.shutdown_reason == COORDINATOR_LOST:  # nobody ended the mission: a failure, not an end
        print(f"{me}: error: the coordinator stayed out of sight longer than its grace: gave up", file=sys.stderr)
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agent.main``: the same as ``coopsearch agent``."""
    p = argparse.ArgumentParser(prog="coopsearch agent", description="one coopsearch UAV")
    configure_parser(p)
    try:
        return run(p.parse_args(argv))
    except KeyboardInterrupt:  # Ctrl-C to a mission's process group reaches its agents too
        return 130


if __name__ == "__main__":
    sys.exit(main())
