"""``coopsearch fault``: inject and clear radio faults in a running mission.

Usage::

    coopsearch fault --list
    coopsearch fault MISSION link-down A B [--one-way]
    coopsearch fault MISSION link-up A B
    coopsearch fault MISSION partition 0,1,2 3,4
    coopsearch fault MISSION loss P [--link A B]
    coopsearch fault MISSION delay SECONDS [--jitter S] [--link A B]
    coopsearch fault MISSION duplicate P [--link A B]
    coopsearch fault MISSION crash AGENT
    coopsearch fault MISSION clear [NAME]

Options go after the positional arguments. Every injected fault has a name (``--name``, or a
default: ``link-A-B`` for the pair whatever the direction, ``partition``, ``loss`` /
``loss-A-B``, ``delay`` / ``delay-A-B``, ``duplicate`` / ``duplicate-A-B``, ``crash-AGENT``) that
``clear`` and ``link-up`` end it by.

A crash is the radio's and the coordinator's: the netsim drops the agent's traffic for the
window, and the mission's coordinator, which hears the same signed command, kills the agent's
process (or container) at the window's first stage boundary and starts a new one at the first
boundary after it (after ``clear``, at the next one), in every runtime that has processes.

When a fault starts. By default at the *next stage boundary*: the window starts at the
stage after the latest one the netsim has routed traffic for, so a link-down injected
while a mission runs stays in the stage-aligned class the protocol keeps free of
separation violations. ``--from-stage S`` names the first stage, ``--now`` starts it at
once (mid-stage: not in the safe class). ``--for-stages K`` (or ``--until-stage S``)
ends it at a stage boundary too; without either it lasts until cleared. ``clear`` and
``link-up`` act at once, mid-stage: to end a fault at a boundary, give it a window.

How it works: the mission is looked up in :mod:`coordinator.mission.registry` (endpoint and
HMAC key); the command opens a client session to the mission's router (without a
liveliness token: see :class:`_FaultBus`), publishes a signed
:class:`~netsim.messages.FaultCommand` on the coordinator's ``netsim/fault`` key and polls the netsim's statistics until the
command shows up in their ``commands`` log. It prints one line. Exit statuses: 0 done,
2 bad arguments (including a fault the netsim would refuse, e.g. an agent index outside
the team), 1 no such mission, or the netsim did not confirm in time.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

from coordinator.cli.app import Command, positive_int
from coordinator.errors import CoordinatorError
from scenario.errors import ScenarioError

__all__ = ["COMMANDS", "ACTIONS", "build_command", "FaultRequest"]

#: Actions and a one-line usage each (the values after ``MISSION ACTION``).
ACTIONS: dict[str, str] = {
    "link-down": "A B",
    "link-up": "A B",
    "partition": "GROUP GROUP ... (comma-separated agent indices)",
    "loss": "P",
    "delay": "SECONDS",
    "duplicate": "P",
    "crash": "AGENT",
    "clear": "[NAME]",
}

_SRC = "command line"


def _bad(message: str, key: str = "fault") -> ScenarioError:
    return ScenarioError(message, source=_SRC, key=key)


def _index(text: str, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise _bad(f"{what}: expected an agent index, got {text!r}") from None
    if v < 0:
        raise _bad(f"{what}: expected an agent index >= 0, got {v}")
    return v


def _number(text: str, what: str, *, prob: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        raise _bad(f"{what}: expected a number, got {text!r}") from None
    if not math.isfinite(v) or v < 0 or (prob and v > 1):
        rng = "a probability in [0, 1]" if prob else "a finite number >= 0"
        raise _bad(f"{what}: expected {rng}, got {text}")
    return v


def _arity(action: str, values: list[str], n: int | tuple[int, int]) -> None:
    lo, hi = (n, n) if isinstance(n, int) else n
    if not lo <= len(values) <= hi:
        raise _bad(f"{action}: expected {ACTIONS[action]}, got {' '.join(values) or 'nothing'}", key=action)


class FaultRequest:
    """What one invocation asks the netsim to do, before the stage window is known.

    Attributes
    ----------
    action : {"add", "clear"}
    spec : dict or None
        For ``add``: the fault's ``[[fault]]`` table without its stage window.
    names : list of str
        For ``clear``: the names to end (``[""]`` ends every fault).
    describe : str
        A few words for the output line.
    """

    def __init__(self, action: str, spec: dict[str, Any] | None, names: list[str], describe: str) -> None:
        self.action = action
        self.spec = spec
        self.names = names
        self.describe = describe


def build_command(args: argparse.Namespace) -> FaultRequest:
    """Turn the parsed command line into a :class:`FaultRequest` (ScenarioError if bad)."""
    action, values = args.action, list(args.values)
    if action not in ACTIONS:
        raise _bad(f"unknown action {action!r}, expected one of {', '.join(ACTIONS)}", key="ACTION")
    link: dict[str, Any] = {}
    link_tag = ""
    if args.link is not None:
        if action not in ("loss", "delay", "duplicate"):
            raise _bad(f"--link applies to loss, delay and duplicate, not {action}", key="--link")
        a, b = (_index(x, "--link") for x in args.link)
        if a == b:
            raise _bad("a link needs two different agents", key="--link")
        link = {"a": a, "b": b}
        link_tag = f"-{min(a, b)}-{max(a, b)}"
    if args.one_way and action != "link-down":
        raise _bad("--one-way applies to link-down only", key="--one-way")
    if args.jitter is not None and action != "delay":
        raise _bad("--jitter applies to delay only", key="--jitter")
    window_given = args.for_stages is not None or args.until_stage is not None or args.from_stage is not None \
        or args.now
    if action in ("link-up", "clear") and window_given:
        raise _bad(f"{action} acts at once; stage windows belong to the fault being injected", key=action)

    if action in ("link-down", "link-up"):
        _arity(action, values, 2)
        a, b = _index(values[0], "A"), _index(values[1], "B")
        if a == b:
            raise _bad(f"{action}: a link needs two different agents, got {a} and {b}", key=action)
        name = args.name or f"link-{min(a, b)}-{max(a, b)}"
        if action == "link-up":
            return FaultRequest("clear", None, [name], f"link {a}-{b} up")
        spec = {"kind": "link_down", "a": a, "b": b, "bidirectional": not args.one_way, "name": name}
        arrow = "->" if args.one_way else "<->"
        return FaultRequest("add", spec, [], f"link_down {a}{arrow}{b}")
    if action == "partition":
        _arity(action, values, (2, 64))
        groups = []
        for g in values:
            members = [_index(x, "partition group") for x in g.split(",") if x.strip()]
            if not members:
                raise _bad(f"partition: empty group {g!r}", key=action)
            groups.append(members)
        spec = {"kind": "partition", "groups": groups, "name": args.name or "partition"}
        return FaultRequest("add", spec, [], "partition " + " | ".join(",".join(map(str, g)) for g in groups))
    if action in ("loss", "duplicate"):
        _arity(action, values, 1)
        p = _number(values[0], "P", prob=True)
        spec = {"kind": action, "p": p, **link, "name": args.name or f"{action}{link_tag}"}
        where = f" on link {link['a']}-{link['b']}" if link else ""
        return FaultRequest("add", spec, [], f"{action} p={p:g}{where}")
    if action == "delay":
        _arity(action, values, 1)
        d = _number(values[0], "SECONDS")
        spec = {"kind": "delay", "delay_s": d, **link, "name": args.name or f"delay{link_tag}"}
        jitter = ""
        if args.jitter is not None:
            spec["jitter_s"] = _number(str(args.jitter), "--jitter")
            jitter = f" + U(0, {spec['jitter_s']:g}) s"
        where = f" on link {link['a']}-{link['b']}" if link else ""
        return FaultRequest("add", spec, [], f"delay {d:g} s{jitter}{where}")
    if action == "crash":
        _arity(action, values, 1)
        agent = _index(values[0], "AGENT")
        spec = {"kind": "crash", "agent": agent, "name": args.name or f"crash-{agent}"}
        return FaultRequest("add", spec, [], f"crash of agent {agent}")
    # clear
    _arity(action, values, (0, 1))
    if args.name is not None and values:
        raise _bad("clear: give the name once (NAME or --name)", key=action)
    name = values[0] if values else (args.name or "")
    return FaultRequest("clear", None, [name], f"clear {name!r}" if name else "clear every fault")


def current_stage(stats: dict[str, Any]) -> int:
    """The latest stage the netsim has seen traffic or fault events for (-1 before stage 0)."""
    stages = [int(k) for k in stats.get("per_stage", {})]
    stages += [int(k) for k in stats.get("kinds", {}).get("per_stage", {})]
    stages += [int(e.get("stage", -1)) for e in stats.get("applied", [])]
    return max(stages, default=-1)


def _window(args: argparse.Namespace, current: int) -> tuple[dict[str, int], str]:
    """The stage window of an injected fault and how to describe it."""
    if args.now:
        start, win = current, {}
    else:
        start = args.from_stage if args.from_stage is not None else current + 1
        win = {"from_stage": start}
    until = args.until_stage
    if args.for_stages is not None:
        until = max(start, 0) + args.for_stages
    if until is not None:
        if until <= max(start, 0):
            raise _bad(f"--until-stage {until} must be after the first stage {start}", key="--until-stage")
        win["until_stage"] = until
    first = "now" if args.now else f"from stage {start}"
    return win, first + (f" until stage {until} (exclusive)" if until is not None else " until cleared")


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
    which the relay accepts from any signed sender.
    """

    def __init__(self, mission: str, endpoint: str, timeout_s: float, key: bytes | None = None) -> None:
        from netsim import keys
        from netsim.zenoh_transport import client_config, open_session

        self.mission = keys.validate_mission(mission)
        self.key = key  # the statistics are accepted only if the netsim signed them with it
        self._session = open_session(client_config(endpoint), timeout_s)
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


def _run_fault(args: argparse.Namespace) -> int:
    if args.list:
        if args.mission is not None:
            raise _bad("--list takes no MISSION", key="--list")
        return _run_list()
    if args.mission is None or args.action is None:
        raise _bad("expected MISSION ACTION [VALUES] (or --list)", key="fault")
    request = build_command(args)

    from coordinator.mission import registry
    from netsim.errors import FaultError, NetsimError
    from netsim.faults import fault_from_dict
    from netsim.messages import COORDINATOR, FaultCommand, encode

    entry = registry.lookup(args.mission)  # CoordinatorError (exit 1) if not running
    key = bytes.fromhex(entry["key"]) if entry.get("key") else None
    try:
        bus = _FaultBus(args.mission, entry["endpoint"], args.timeout, key)
    except NetsimError as exc:
        raise CoordinatorError(f"cannot reach mission {args.mission!r} at {entry['endpoint']}: {exc}") from exc
    with bus:
        try:
            stats = bus.query_stats(timeout=args.timeout)
        except NetsimError as exc:
            raise CoordinatorError(f"mission {args.mission!r}: the netsim does not answer: {exc}") from exc
        before = len(stats.get("commands", []))
        arguments: list[str] = []
        when = ""
        if request.action == "add":
            assert request.spec is not None
            win, when = _window(args, current_stage(stats))
            spec = {**request.spec, **win}
            try:  # refuse here, with exit 2, what the netsim would refuse
                fault_from_dict(spec, "fault", int(stats.get("n_agents", 0)) or None)
            except FaultError as exc:
                raise _bad(str(exc)) from None
            arguments.append(json.dumps(spec, sort_keys=True))
        else:
            arguments = list(request.names)
        for argument in arguments:
            cmd = FaultCommand(mission=args.mission, sender=COORDINATOR, action=request.action, argument=argument)
            bus.publish_fault(encode(cmd, key))
        got = _await_commands(bus, before, len(arguments), args.timeout)
    errors = [c["error"] for c in got if "error" in c]
    if errors:
        raise CoordinatorError(f"mission {args.mission!r}: the netsim refused the command: {errors[0]}")
    mine = [c for c in got if c.get("action") == request.action and c.get("argument") in arguments]
    if len(mine) < len(arguments):
        raise CoordinatorError(f"mission {args.mission!r}: the netsim logged other commands than this one")
    t = mine[-1].get("time", 0.0)
    if request.action == "add":
        assert request.spec is not None
        print(f"mission {args.mission}: {request.describe} (name {request.spec['name']!r}) applied at "
              f"t = {t:.3f} s, {when}")
    else:
        print(f"mission {args.mission}: {request.describe} (cleared {request.names[0]!r}) at t = {t:.3f} s, "
              "effective at once")
    return 0


_EPILOG = """examples:
  coopsearch fault --list
  coopsearch fault m1a2b3c4 link-down 2 3 --for-stages 4
  coopsearch fault m1a2b3c4 partition 0,1,2 3,4,5,6
  coopsearch fault m1a2b3c4 loss 0.3 --link 1 2 --now
  coopsearch fault m1a2b3c4 link-up 2 3
  coopsearch fault m1a2b3c4 crash 2 --for-stages 3
  coopsearch fault m1a2b3c4 clear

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
    p.add_argument("--one-way", action="store_true", help="link-down: only messages A -> B are dropped")
    p.add_argument("--jitter", type=float, metavar="SECONDS", help="delay: extra U(0, SECONDS)")
    p.add_argument("--link", nargs=2, metavar=("A", "B"), help="loss, delay, duplicate: only on link A-B")
    p.add_argument("--name", metavar="NAME", help="the fault's name (clear ends faults by name)")
    p.add_argument("--from-stage", type=int, metavar="S", help="first stage of the fault (default: the next one)")
    p.add_argument("--now", action="store_true", help="start at once, mid-stage (not stage-aligned)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--for-stages", type=positive_int, metavar="K", help="last K stages, then end at a boundary")
    g.add_argument("--until-stage", type=int, metavar="S", help="end before stage S (exclusive)")
    p.add_argument("--timeout", type=float, default=5.0, metavar="SECONDS",
                   help="how long to wait for the netsim (default: %(default)s)")


def _run(args: argparse.Namespace) -> int:
    if args.now and args.from_stage is not None:
        raise _bad("--now and --from-stage exclude each other", key="--now")
    if args.from_stage is not None and args.from_stage < 0:
        raise _bad(f"--from-stage: expected a stage >= 0, got {args.from_stage}", key="--from-stage")
    if args.name is not None and not 0 < len(args.name) <= 64:
        raise _bad("--name: 1 to 64 characters", key="--name")
    if not args.timeout > 0:
        raise _bad(f"--timeout: expected a positive number of seconds, got {args.timeout}", key="--timeout")
    return _run_fault(args)


COMMANDS = [
    Command("fault", "inject or clear a fault in a running mission (link-down, partition, loss, crash, ...)",
            _configure_fault, _run),
]
