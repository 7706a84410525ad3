"""``coopsearch fault``: inject and clear faults in a running mission.

Usage::

    coopsearch fault --list
    coopsearch fault MISSION link-down A B [--one-way]
    coopsearch fault MISSION link-up A B
    coopsearch fault MISSION partition 0,1,2 3,4
    coopsearch fault MISSION loss P [--link A B [--one-way]]
    coopsearch fault MISSION burst-loss P_ENTER P_EXIT [--loss-good P] [--loss-bad P] [--link A B]
    coopsearch fault MISSION delay SECONDS [--jitter S] [--link A B]
    coopsearch fault MISSION duplicate P [--gap S] [--link A B]
    coopsearch fault MISSION reorder P MAX_DELAY_S [--link A B]
    coopsearch fault MISSION crash AGENT
    coopsearch fault MISSION disconnect AGENT|netsim
    coopsearch fault MISSION clear [NAME]

Every kind of a schedule file (``docs/faults.md``), with the same keys (the command lines are
in :mod:`coordinator.cli.fault_requests`). Options go after the positional arguments. Every
injected fault has a name (``--name``, or a default: ``link-A-B`` for the pair whatever the
direction, ``partition``, the action's name for every link or with ``-A-B`` for one
(``loss-1-2``, ``burst-loss``, ``reorder-2-3``), ``crash-AGENT``, ``disconnect-AGENT``,
``disconnect-netsim``) that ``clear`` and ``link-up`` end it by; a clear that ends no fault
is an error.

A crash is the radio's and the coordinator's: the netsim drops the agent's traffic for the
window, and the mission's coordinator, which hears the same signed command, kills the agent's
process (or container) at the window's first stage boundary and starts a new one at the first
boundary after it (after ``clear``, at the next one), in every runtime that has processes. A
disconnect is the coordinator's alone and only in containers (the registry says whether the
mission runs in them): it takes the container off the network at those boundaries. The netsim
off the network hears no ``clear``, so its disconnect needs a window.

When a fault starts. By default at the *next stage boundary*: the window starts at the
stage after the latest one the netsim has routed traffic for, so a link-down injected
while a mission runs stays in the stage-aligned class the protocol keeps free of
separation violations. ``--from-stage S`` names the first stage (refused if the netsim has
seen traffic of stage S already), ``--now`` starts it at once (mid-stage: not in the safe
class). ``--for-stages K`` (or ``--until-stage S``) ends it at a stage boundary too; without
either it lasts until cleared. ``clear`` and ``link-up`` act at once, mid-stage: to end a
fault at a boundary, give it a window. If the mission overtakes the command (its first stage
began before the netsim applied it, which its log says), the fault applies from then on, and
the command warns.

How it works: the mission is looked up in :mod:`coordinator.mission.registry` (endpoint and
HMAC key); the command opens a client session to the mission's router (without a
liveliness token: see :class:`_FaultBus`; ``--zenoh-config FILE`` for a router that requires
user/password or TLS), publishes a signed :class:`~netsim.messages.FaultCommand` on the
coordinator's ``netsim/fault`` key and polls the netsim's signed statistics until the command
shows up in their ``commands`` log. It prints one line. Exit statuses: 0 done, 2 bad arguments
(including a fault the netsim would refuse, e.g. an agent index outside the team, a stage
already begun, or a clear that ended nothing), 1 no such mission, or the netsim did not confirm
in time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from coordinator.cli.app import Command, positive_int
from coordinator.cli.fault_requests import (
    ACTIONS,
    LINK_ACTIONS,
    FaultRequest,
    build_command,
    confirm,
    current_stage,
    window,
)
from coordinator.errors import CoordinatorError
from netsim.messages import FaultAction
from scenario.errors import ScenarioError

__all__ = ["COMMANDS", "ACTIONS", "build_command", "current_stage", "FaultRequest"]


def _bad(message: str, key: str | None = None) -> ScenarioError:
    """Bad input; ``key`` names what is bad, and the message does not repeat it."""
    return ScenarioError(message, source="command line", key=key)


def _run_list() -> int:
    from coordinator.mission import registry

    missions = registry.running()
    if not missions:
        print("no running missions")
        return 0
    for d in missions:
        print(f"{d['mission']}  endpoint {d.get('endpoint')}  coordinator pid {d.get('pid')}"
              f"  {'authenticated' if d.get('key') else 'no key'}")
    return 0


class _FaultBus:
    """A client session to the mission router that can publish fault commands and query stats.

    Why not a :class:`~netsim.zenoh_transport.ZenohTransport` as ``Node.coordinator(1)``: a
    transport declares the liveliness token ``alive/coordinator/1``, and every agent process
    (``agent/main.py``) treats *any* coordinator token as its coordinator: one appearing makes
    each agent send Hello again (so the mission's coordinator rejoins them all), and one
    disappearing -- this command exiting -- makes each agent stop as if the mission's
    coordinator had died. So this session declares no token (tested in
    ``tests/faults/test_fault_cli.py``); it publishes on the coordinator's ``netsim/fault`` key,
    which the relay accepts from any signed sender. ``config_file`` is a Zenoh JSON5 client
    config (user/password, TLS), as the agents' and the coordinator's ``--zenoh-config``.
    """

    def __init__(self, mission: str, endpoint: str, timeout_s: float, key: bytes | None = None,
                 config_file: str | None = None) -> None:
        from netsim import keys
        from netsim.zenoh_transport import client_config, open_session

        self.mission = keys.validate_mission(mission)
        self.key = key  # the statistics are accepted only if the netsim signed them with it
        self._session = open_session(client_config(endpoint, config_file=config_file), timeout_s)
        self._pub = self._session.declare_publisher(keys.netsim_fault(mission))

    def publish_fault(self, payload: bytes) -> None:
        """Publish one encoded :class:`~netsim.messages.FaultCommand`."""
        self._pub.put(payload)

    def query_stats(self, timeout: float = 2.0) -> dict[str, Any]:
        """The netsim's statistics (:func:`netsim.zenoh_transport.query_stats`)."""
        from netsim.zenoh_transport import query_stats

        return query_stats(self._session, self.mission, timeout, self.key)

    def __enter__(self) -> _FaultBus:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self._session.close()
        except Exception:  # noqa: BLE001 - a dead router: the session is gone either way
            pass


def _await_commands(tr: Any, before: int, want: int, timeout_s: float) -> list[dict[str, Any]]:
    """Poll the netsim's stats until ``want`` new entries are in its ``commands`` log."""
    from netsim.errors import NetsimError

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            cmds = tr.query_stats(timeout=max(0.2, min(2.0, deadline - time.monotonic())))["commands"]
        except (NetsimError, KeyError, TypeError):
            cmds = None
        if cmds is not None and len(cmds) >= before + want:
            return cmds[before:]
        if time.monotonic() >= deadline:
            raise CoordinatorError(f"the netsim did not confirm the fault command within {timeout_s:g} s")
        time.sleep(0.02)


def _check_runtime(request: FaultRequest, entry: dict[str, Any]) -> None:
    """Refuse what the mission's runtime cannot do (a disconnect outside containers)."""
    if request.spec is not None and request.spec["kind"] == "disconnect" and not entry.get("can_disconnect"):
        raise _bad(f"mission {entry['mission']} does not run in containers (--runtime docker): a disconnect takes "
                   "a container off the mission network", str(request.verb))


def _run_fault(args: argparse.Namespace) -> int:
    if args.list:
        if args.mission is not None:
            raise _bad("--list takes no MISSION")
        return _run_list()
    if args.mission is None or args.action is None:
        raise _bad("expected MISSION ACTION [VALUES] (or --list)", "fault")
    request = build_command(args)

    from coordinator.mission import registry
    from netsim.errors import FaultError, NetsimError
    from netsim.faults import fault_from_dict
    from netsim.messages import COORDINATOR, FaultCommand, encode

    entry = registry.lookup(args.mission)  # CoordinatorError (exit 1) if not running
    _check_runtime(request, entry)
    key = bytes.fromhex(entry["key"]) if entry.get("key") else None
    try:
        bus = _FaultBus(args.mission, entry["endpoint"], args.timeout, key, args.zenoh_config)
    except NetsimError as exc:
        raise CoordinatorError(f"cannot reach mission {args.mission!r} at {entry['endpoint']}: {exc}") from exc
    with bus:
        try:
            stats = bus.query_stats(timeout=args.timeout)
        except NetsimError as exc:
            raise CoordinatorError(f"mission {args.mission!r}: the netsim does not answer: {exc}") from exc
        before = len(stats.get("commands", []))
        arguments: list[str] = []
        when, win = "", dict[str, int]()
        if request.action is FaultAction.ADD:
            assert request.spec is not None
            win, when = window(args, current_stage(stats))
            spec = {**request.spec, **win}
            try:  # refuse here, with exit 2, what the netsim would refuse
                fault_from_dict(spec, str(request.verb), int(stats.get("n_agents", 0)) or None)
            except FaultError as exc:
                raise _bad(str(exc)) from None
            arguments.append(json.dumps(spec, sort_keys=True))
        else:
            arguments = list(request.names)
        for argument in arguments:
            cmd = FaultCommand(mission=args.mission, sender=COORDINATOR, action=request.action, argument=argument)
            bus.publish_fault(encode(cmd, key))
        got = _await_commands(bus, before, len(arguments), args.timeout)
    done = confirm(args.mission, request, arguments, got, when, win.get("from_stage"))
    for warning in done.warnings:
        print(f"coopsearch: warning: {warning}", file=sys.stderr)
    print(done.line)
    return 0


_EPILOG = """examples:
  coopsearch fault --list
  coopsearch fault m1a2b3c4 link-down 2 3 --for-stages 4
  coopsearch fault m1a2b3c4 partition 0,1,2 3,4,5,6
  coopsearch fault m1a2b3c4 loss 0.3 --link 1 2 --now
  coopsearch fault m1a2b3c4 burst-loss 0.05 0.3 --loss-bad 0.9
  coopsearch fault m1a2b3c4 reorder 0.2 0.01 --link 2 3 --one-way
  coopsearch fault m1a2b3c4 link-up 2 3
  coopsearch fault m1a2b3c4 crash 2 --for-stages 3
  coopsearch fault m1a2b3c4 disconnect netsim --for-stages 2     # containers only
  coopsearch fault m1a2b3c4 clear
  coopsearch fault m1a2b3c4 loss 0.1 --zenoh-config client-usrpwd.json5

Faults start at the next stage boundary unless --now or --from-stage; options go after
the positional arguments."""


def _configure_fault(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = _EPILOG
    p.add_argument("mission", metavar="MISSION", nargs="?", help="a running mission (see --list)")
    p.add_argument("action", metavar="ACTION", nargs="?",
                   help="; ".join(f"{a} {v}" for a, v in ACTIONS.items()))
    p.add_argument("values", metavar="VALUE", nargs="*", help="the action's values")
    p.add_argument("--list", action="store_true", help="list the missions running on this machine")
    p.add_argument("--one-way", action="store_true",
                   help="link-down, or a fault on one link (--link A B): only messages A -> B")
    p.add_argument("--jitter", type=float, metavar="SECONDS", help="delay: extra U(0, SECONDS)")
    p.add_argument("--gap", type=float, metavar="SECONDS", help="duplicate: the copy this much later (default 0)")
    p.add_argument("--loss-good", type=float, metavar="P", help="burst-loss: loss in the good state (default 0)")
    p.add_argument("--loss-bad", type=float, metavar="P", help="burst-loss: loss in the bad state (default 1)")
    p.add_argument("--link", nargs=2, metavar=("A", "B"), help=f"{', '.join(LINK_ACTIONS)}: only on link A-B")
    p.add_argument("--name", metavar="NAME", help="the fault's name (clear ends faults by name)")
    p.add_argument("--from-stage", type=int, metavar="S", help="first stage of the fault (default: the next one)")
    p.add_argument("--now", action="store_true", help="start at once, mid-stage (not stage-aligned)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--for-stages", type=positive_int, metavar="K", help="last K stages, then end at a boundary")
    g.add_argument("--until-stage", type=int, metavar="S", help="end before stage S (exclusive)")
    p.add_argument("--zenoh-config", metavar="FILE",
                   help="Zenoh JSON5 client config (user/password, TLS) for a router that requires it")
    p.add_argument("--timeout", type=float, default=5.0, metavar="SECONDS",
                   help="how long to wait for the netsim (default: %(default)s)")


def _run(args: argparse.Namespace) -> int:
    if args.now and args.from_stage is not None:
        raise _bad("--now and --from-stage exclude each other")
    if args.from_stage is not None and args.from_stage < 0:
        raise _bad(f"expected a stage >= 0, got {args.from_stage}", "--from-stage")
    if args.name is not None and not 0 < len(args.name) <= 64:
        raise _bad("1 to 64 characters", "--name")
    if not args.timeout > 0:
        raise _bad(f"expected a positive number of seconds, got {args.timeout}", "--timeout")
    return _run_fault(args)


COMMANDS = [
    Command("fault", "inject or clear a fault in a running mission (link-down, partition, loss, crash, ...)",
            _configure_fault, _run),
]
