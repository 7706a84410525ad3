"""What a ``coopsearch fault`` command line asks for, and what the netsim's answer means (no I/O).

:func:`build_command` turns the parsed arguments into a :class:`FaultRequest` (a fault in the
form of a ``[[fault]]`` table of a schedule file, or the names to clear); :func:`window` gives
an injected fault its stage window from the stage the netsim has got to; :func:`confirm` reads
the netsim's log entries for the command (part of its signed statistics) into the line to print
and the warnings, or the error. Every bad input is a one-line :class:`ScenarioError` (exit 2).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from coordinator.errors import CoordinatorError
from netsim.messages import FaultAction
from scenario.errors import ScenarioError

__all__ = ["Action", "ACTIONS", "LINK_ACTIONS", "FaultRequest", "Confirmation", "build_command", "current_stage",
           "window", "confirm"]


class Action(StrEnum):
    """The ``ACTION`` of ``coopsearch fault MISSION ACTION``."""

    LINK_DOWN = "link-down"
    LINK_UP = "link-up"
    PARTITION = "partition"
    LOSS = "loss"
    BURST_LOSS = "burst-loss"
    DELAY = "delay"
    DUPLICATE = "duplicate"
    REORDER = "reorder"
    CRASH = "crash"
    DISCONNECT = "disconnect"
    CLEAR = "clear"


#: Each action's values (after ``MISSION ACTION``), as its usage shows them.
ACTIONS: dict[Action, str] = {
    Action.LINK_DOWN: "A B",
    Action.LINK_UP: "A B",
    Action.PARTITION: "GROUP GROUP ... (comma-separated agent indices)",
    Action.LOSS: "P",
    Action.BURST_LOSS: "P_ENTER P_EXIT",
    Action.DELAY: "SECONDS",
    Action.DUPLICATE: "P",
    Action.REORDER: "P MAX_DELAY_S",
    Action.CRASH: "AGENT",
    Action.DISCONNECT: "AGENT|netsim",
    Action.CLEAR: "[NAME]",
}

#: The actions that apply to every link, or to one with ``--link A B``.
LINK_ACTIONS = (Action.LOSS, Action.BURST_LOSS, Action.DELAY, Action.DUPLICATE, Action.REORDER)

_SRC = "command line"


def _bad(message: str, key: str | None = None) -> ScenarioError:
    """Bad input; ``key`` names what is bad, and the message does not repeat it."""
    return ScenarioError(message, source=_SRC, key=key)


def _index(text: str, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise _bad(f"expected an agent index, got {text!r}", what) from None
    if v < 0:
        raise _bad(f"expected an agent index >= 0, got {v}", what)
    return v


def _number(text: str, what: str, *, prob: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        raise _bad(f"expected a number, got {text!r}", what) from None
    if not math.isfinite(v) or v < 0 or (prob and v > 1):
        rng = "a probability in [0, 1]" if prob else "a finite number >= 0"
        raise _bad(f"expected {rng}, got {text}", what)
    return v


def _arity(action: Action, values: list[str], n: int | tuple[int, int]) -> None:
    lo, hi = (n, n) if isinstance(n, int) else n
    if not lo <= len(values) <= hi:
        raise _bad(f"expected {ACTIONS[action]}, got {' '.join(values) or 'nothing'}", action)


@dataclass(frozen=True)
class FaultRequest:
    """What one invocation asks the netsim to do, before the stage window is known.

    Attributes
    ----------
    action : FaultAction
    verb : Action
        The command line's action (names the command in errors).
    spec : dict or None
        For ``add``: the fault's ``[[fault]]`` table without its stage window.
    names : list of str
        For ``clear``: the names to end (``[""]`` ends every fault).
    describe : str
        A few words for the output line.
    """

    action: FaultAction
    verb: Action
    spec: dict[str, Any] | None = None
    names: list[str] = field(default_factory=list)
    describe: str = ""


def _add(verb: Action, spec: dict[str, Any], describe: str) -> FaultRequest:
    return FaultRequest(FaultAction.ADD, verb, spec, [], describe)


def _link_option(args: argparse.Namespace, action: Action) -> tuple[dict[str, Any], str, str]:
    """``--link A B`` (and ``--one-way``) as schedule keys, the default name's tag and the words."""
    if args.link is None:
        if args.one_way and action is not Action.LINK_DOWN:
            raise _bad("--one-way applies to link-down, and to one link (--link A B)")
        return {}, "", ""
    if action not in LINK_ACTIONS:
        raise _bad(f"--link applies to {', '.join(LINK_ACTIONS)}, not {action}")
    a, b = (_index(x, "--link") for x in args.link)
    if a == b:
        raise _bad("a link needs two different agents", "--link")
    keys: dict[str, Any] = {"a": a, "b": b}
    if args.one_way:
        keys["bidirectional"] = False
    return keys, f"-{min(a, b)}-{max(a, b)}", f" on link {a}{'->' if args.one_way else '-'}{b}"


def _only(args: argparse.Namespace, action: Action) -> None:
    """Refuse the options of other actions."""
    for option, value, owner in (("--jitter", args.jitter, Action.DELAY), ("--gap", args.gap, Action.DUPLICATE),
                                 ("--loss-good", args.loss_good, Action.BURST_LOSS),
                                 ("--loss-bad", args.loss_bad, Action.BURST_LOSS)):
        if value is not None and action is not owner:
            raise _bad(f"{option} applies to {owner} only")


def build_command(args: argparse.Namespace) -> FaultRequest:
    """Turn the parsed command line into a :class:`FaultRequest` (ScenarioError if bad)."""
    values = list(args.values)
    try:
        action = Action(args.action)
    except ValueError:
        raise _bad(f"unknown action {args.action!r}, expected one of {', '.join(ACTIONS)}", "ACTION") from None
    link, tag, where = _link_option(args, action)
    _only(args, action)
    window_given = args.for_stages is not None or args.until_stage is not None or args.from_stage is not None \
        or args.now
    if action in (Action.LINK_UP, Action.CLEAR) and window_given:
        raise _bad("acts at once; stage windows belong to the fault being injected", action)
    name = args.name

    if action in (Action.LINK_DOWN, Action.LINK_UP):
        _arity(action, values, 2)
        a, b = _index(values[0], "A"), _index(values[1], "B")
        if a == b:
            raise _bad(f"a link needs two different agents, got {a} and {b}", action)
        name = name or f"link-{min(a, b)}-{max(a, b)}"
        if action is Action.LINK_UP:
            return FaultRequest(FaultAction.CLEAR, action, None, [name], f"link {a}-{b} up")
        arrow = "->" if args.one_way else "<->"
        return _add(action, {"kind": "link_down", "a": a, "b": b, "bidirectional": not args.one_way, "name": name},
                    f"link_down {a}{arrow}{b}")
    if action is Action.PARTITION:
        _arity(action, values, (2, 64))
        groups = []
        for g in values:
            members = [_index(x, "partition group") for x in g.split(",") if x.strip()]
            if not members:
                raise _bad(f"empty group {g!r}", action)
            groups.append(members)
        return _add(action, {"kind": "partition", "groups": groups, "name": name or "partition"},
                    "partition " + " | ".join(",".join(map(str, g)) for g in groups))
    if action in (Action.LOSS, Action.DUPLICATE):
        _arity(action, values, 1)
        p = _number(values[0], "P", prob=True)
        spec = {"kind": str(action), "p": p, **link, "name": name or f"{action}{tag}"}
        gap = ""
        if args.gap is not None:
            spec["gap_s"] = _number(str(args.gap), "--gap")
            gap = f", the copy {spec['gap_s']:g} s later"
        return _add(action, spec, f"{action} p={p:g}{gap}{where}")
    if action is Action.BURST_LOSS:
        _arity(action, values, 2)
        spec = {"kind": "burst_loss", "p_enter": _number(values[0], "P_ENTER", prob=True),
                "p_exit": _number(values[1], "P_EXIT", prob=True), **link, "name": name or f"{action}{tag}"}
        for key, option in (("loss_good", args.loss_good), ("loss_bad", args.loss_bad)):
            if option is not None:
                spec[key] = _number(str(option), f"--{key.replace('_', '-')}", prob=True)
        rates = "".join(f", {k}={spec[k]:g}" for k in ("loss_good", "loss_bad") if k in spec)
        return _add(action, spec, f"burst_loss p_enter={spec['p_enter']:g}, p_exit={spec['p_exit']:g}{rates}{where}")
    if action is Action.DELAY:
        _arity(action, values, 1)
        d = _number(values[0], "SECONDS")
        spec = {"kind": "delay", "delay_s": d, **link, "name": name or f"delay{tag}"}
        jitter = ""
        if args.jitter is not None:
            spec["jitter_s"] = _number(str(args.jitter), "--jitter")
            jitter = f" + U(0, {spec['jitter_s']:g}) s"
        return _add(action, spec, f"delay {d:g} s{jitter}{where}")
    if action is Action.REORDER:
        _arity(action, values, 2)
        p, hold = _number(values[0], "P", prob=True), _number(values[1], "MAX_DELAY_S")
        spec = {"kind": "reorder", "p": p, "max_delay_s": hold, **link, "name": name or f"reorder{tag}"}
        return _add(action, spec, f"reorder p={p:g}, held up to {hold:g} s{where}")
    if action is Action.CRASH:
        _arity(action, values, 1)
        agent = _index(values[0], "AGENT")
        return _add(action, {"kind": "crash", "agent": agent, "name": name or f"crash-{agent}"},
                    f"crash of agent {agent}")
    if action is Action.DISCONNECT:
        _arity(action, values, 1)
        if values[0] == "netsim":
            if args.for_stages is None and args.until_stage is None:
                raise _bad("netsim: a netsim off the network hears no clear; give --for-stages K or --until-stage S",
                           action)
            return _add(action, {"kind": "disconnect", "netsim": True, "name": name or "disconnect-netsim"},
                        "disconnect of the netsim's container")
        agent = _index(values[0], "AGENT")
        return _add(action, {"kind": "disconnect", "agent": agent, "name": name or f"disconnect-{agent}"},
                    f"disconnect of agent {agent}'s container")
    # clear
    _arity(action, values, (0, 1))
    if name is not None and values:
        raise _bad("give the name once (NAME or --name)", action)
    name = values[0] if values else (name or "")
    return FaultRequest(FaultAction.CLEAR, action, None, [name], f"clear {name!r}" if name else "clear every fault")


def current_stage(stats: dict[str, Any]) -> int:
    """The latest stage the netsim has seen traffic or fault events for (-1 before stage 0)."""
    stages = [int(k) for k in stats.get("per_stage", {})]
    stages += [int(k) for k in stats.get("kinds", {}).get("per_stage", {})]
    stages += [int(e.get("stage", -1)) for e in stats.get("applied", [])]
    return max(stages, default=-1)


def window(args: argparse.Namespace, current: int) -> tuple[dict[str, int], str]:
    """The stage window of an injected fault and how to describe it.

    ``current`` is :func:`current_stage`. A window that starts at a stage the netsim has seen
    traffic of would be applied from the command on, mid-stage, and one that ends there not
    at all: both are refused, naming the stage (``--now`` is the way to start at once).
    """
    if args.now:
        start, win = current, {}
    else:
        if args.from_stage is not None and args.from_stage <= current:
            raise _bad(f"stage {args.from_stage} has begun already (the netsim is routing stage {current}); "
                       f"give {current + 1} or later, or --now to start at once, mid-stage", "--from-stage")
        start = args.from_stage if args.from_stage is not None else current + 1
        win = {"from_stage": start}
    until = args.until_stage
    if args.for_stages is not None:
        until = max(start, 0) + args.for_stages
    if until is not None:
        if until <= current:
            raise _bad(f"stage {until} has begun already (the netsim is routing stage {current})", "--until-stage")
        if until <= max(start, 0):
            raise _bad(f"must be after the first stage {start}", "--until-stage")
        win["until_stage"] = until
    first = "now" if args.now else f"from stage {start}"
    return win, first + (f" until stage {until} (exclusive)" if until is not None else " until cleared")


@dataclass(frozen=True)
class Confirmation:
    """What to print once the netsim has logged a command: one line, and warnings for stderr."""

    line: str
    warnings: tuple[str, ...] = ()


def confirm(mission: str, request: FaultRequest, arguments: list[str], entries: list[dict[str, Any]],
            when: str = "", from_stage: int | None = None) -> Confirmation:
    """Read the netsim's log entries for a command into what to print.

    Parameters
    ----------
    mission : str
    request : FaultRequest
    arguments : list of str
        The commands' arguments as published.
    entries : list of dict
        The entries the netsim added to its ``commands`` log since the command was published.
    when : str
        For ``add``: the window's words (:func:`window`).
    from_stage : int, optional
        For ``add``: the window's first stage (None: it started at once).

    Raises
    ------
    ScenarioError
        A clear that ended no fault (no fault of that name was in force).
    CoordinatorError
        The netsim refused the command, or logged other ones than it.
    """
    errors = [c["error"] for c in entries if "error" in c]
    if errors:
        raise CoordinatorError(f"mission {mission!r}: the netsim refused the command: {errors[0]}")
    mine = [c for c in entries if c.get("action") == request.action and c.get("argument") in arguments]
    if len(mine) < len(arguments):
        raise CoordinatorError(f"mission {mission!r}: the netsim logged other commands than this one")
    last = mine[-1]
    t = float(last.get("time", 0.0))
    if request.action is FaultAction.ADD:
        assert request.spec is not None
        warnings = []
        routed = last.get("routed_stage")
        if from_stage is not None and routed is not None and routed >= from_stage:
            warnings.append(f"mission {mission}: stage {from_stage} had begun when the netsim applied the fault (it was "
                            f"routing stage {routed}): it applies from then on, mid-stage")
        return Confirmation(f"mission {mission}: {request.describe} (name {request.spec['name']!r}) applied at "
                            f"t = {t:.3f} s, {when}", tuple(warnings))
    ended = last.get("cleared")
    name = request.names[0]
    if ended == 0 and name:
        raise _bad(f"no fault named {name!r} in force in mission {mission} (nothing cleared)", request.verb)
    count = "" if ended is None else f" ({ended} fault{'' if ended == 1 else 's'} ended)"
    return Confirmation(f"mission {mission}: {request.describe}{count} at t = {t:.3f} s, effective at once")
