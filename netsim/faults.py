"""Fault specifications for the radio: what can go wrong, where, when, and what it does.

A fault is immutable data (its kind, keys and window). What it does to one message it
applies to is its :meth:`Fault.apply`: an :class:`Effect` (dropped, delayed, copied or
nothing), drawing from the message's link through a :class:`FaultContext` that the link model
provides. No I/O, no clock.

A schedule file is TOML with one ``[[fault]]`` table per fault::

    [[fault]]
    kind = "link_down"        # required, see below
    a = 2                     # link endpoints (agent indices)
    b = 3
    bidirectional = true      # default; false: only messages a -> b are affected
    from_stage = 5            # window, all bounds optional and combined with AND:
    until_stage = 9           #   from_stage <= stage < until_stage (half-open)
    # from_time = 1.5         #   from_time <= t < until_time, seconds since mission start
    # until_time = 4.0
    name = "ld23"             # optional label (live ``clear`` ends faults by name)

Kinds and their own keys:

``link_down``   ``a``, ``b``, ``bidirectional`` - every message on the link is dropped.
``partition``   ``groups = [[0, 1], [2, 3, 4]]`` - messages between groups are dropped; agents
                not listed form one further group together.
``loss``        ``p`` - each message is lost with probability p.
``burst_loss``  Gilbert-Elliott: ``p_enter`` (good -> bad per message), ``p_exit`` (bad -> good),
                ``loss_good`` (default 0), ``loss_bad`` (default 1).
``delay``       ``delay_s``, ``jitter_s`` (default 0): extra delay ``delay_s + U(0, jitter_s)``.
``duplicate``   ``p``, ``gap_s`` (default 0): with probability p a second copy follows after gap_s.
``reorder``     ``p``, ``max_delay_s``: with probability p a message is held ``U(0, max_delay_s)``
                so that later messages overtake it.
``crash``       ``agent``: its process is killed for the window (restart at its end, if bounded);
                the radio drops everything to and from it meanwhile. Killing the process is the
                coordinator's job (:meth:`FaultSchedule.crashes`).
``disconnect``  ``agent``, or ``netsim = true``: a real network fault, for the container runtime
                only: the part's container is taken off the mission network for the window and
                put back at its end. The radio applies nothing: the sessions break for real
                (:meth:`FaultSchedule.disconnects`).

``loss``, ``burst_loss``, ``delay``, ``duplicate`` and ``reorder`` apply to every link unless
``a`` and ``b`` are given. Errors raise :class:`~netsim.errors.FaultError` naming the bad key,
e.g. ``fault[2].p: must be a probability in [0, 1], got 1.5``; two faults of one name in a
schedule are an error too. :meth:`FaultSchedule.ineffective` lists the faults that can never
act (a link of two agents that are not neighbours), for the caller to warn about.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from os import PathLike
from typing import Any, ClassVar, NamedTuple, Protocol

from scenario.wording import counted

from .errors import FaultError

__all__ = [
    "DropReason",
    "Effect",
    "FaultContext",
    "Window",
    "Fault",
    "LinkDown",
    "Partition",
    "Loss",
    "BurstLoss",
    "Delay",
    "Duplicate",
    "Reorder",
    "Crash",
    "Disconnect",
    "FAULT_KINDS",
    "FaultSchedule",
    "fault_from_dict",
]


class DropReason(StrEnum):
    """Why the radio drops a message (the link model counts each apart)."""

    RANGE = "range"  # out of communication range: no fault involved
    FAULT = "fault"  # a fault cuts the link: link down, partition, crash
    LOSS = "loss"  # a random loss: loss, burst loss


class Effect(NamedTuple):
    """What one fault does to one message: drop it (``drop``, the rest then does not matter),
    or delay it by ``delay_s`` and/or have a copy follow ``copy_gap_s`` after it (None: no
    copy). ``Effect()`` does nothing. A NamedTuple: cheap to build, as delays are per message."""

    drop: DropReason | None = None
    delay_s: float = 0.0
    copy_gap_s: float | None = None


_NOTHING = Effect()
_CUT = Effect(drop=DropReason.FAULT)
_LOST = Effect(drop=DropReason.LOSS)


class FaultContext(Protocol):
    """What a fault sees of the message it applies to: that message's link, with its random
    stream and the fault's own state on it (provided by the link model)."""

    def random(self) -> float:
        """The next draw, uniform in [0, 1), of the link's own random stream."""

    def recall(self, default: Any) -> Any:
        """This fault's state on this link (``default`` until it remembers one)."""

    def remember(self, state: Any) -> None:
        """Keep ``state`` as this fault's state on this link, for its next message."""


@dataclass(frozen=True)
class Window:
    """When a fault is active: every given bound must hold (half-open intervals)."""

    from_stage: int | None = None
    until_stage: int | None = None
    from_time: float | None = None
    until_time: float | None = None

    def active(self, stage: int, now: float) -> bool:
        """Whether the window contains ``stage`` and time ``now`` (s since mission start)."""
        return ((self.from_stage is None or stage >= self.from_stage)
                and (self.until_stage is None or stage < self.until_stage)
                and (self.from_time is None or now >= self.from_time)
                and (self.until_time is None or now < self.until_time))

    @property
    def stage_aligned(self) -> bool:
        """Whether the window is bounded by stages only (starts and ends at stage boundaries)."""
        return self.from_time is None and self.until_time is None


@dataclass(frozen=True)
class Fault:
    """Base of every fault: a window and an optional name; ``a``/``b`` select one link."""

    KIND: ClassVar[str] = ""

    window: Window = field(default_factory=Window)
    name: str = ""
    a: int | None = None
    b: int | None = None
    bidirectional: bool = True

    def matches(self, src: int, dst: int) -> bool:
        """Whether a message ``src -> dst`` is subject to this fault."""
        if self.a is None:
            return True
        return (src == self.a and dst == self.b) or (
            self.bidirectional and src == self.b and dst == self.a)

    def agents(self) -> set[int]:
        """Agent indices this fault names (for validation against the team size)."""
        return {x for x in (self.a, self.b) if x is not None}

    def apply(self, ctx: FaultContext) -> Effect:
        """What this fault does to one message it matches while active.

        The link model calls it for every such message, in schedule order. A random fault
        draws from ``ctx`` only when it can act, and always in the same order: seeded runs
        depend on it.
        """
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        """The fault as a JSON-able dict in schedule-file form (for reports)."""
        d: dict[str, Any] = {"kind": self.KIND}
        for k, v in asdict(self).items():
            if k == "window":
                d.update({wk: wv for wk, wv in v.items() if wv is not None})
            elif v is not None and not (k == "name" and v == ""):
                d[k] = [sorted(g) for g in v] if k == "groups" else v
        if self.a is None:
            d.pop("bidirectional", None)
        return d


@dataclass(frozen=True)
class LinkDown(Fault):
    """The link a-b (or only a -> b) is down."""

    KIND: ClassVar[str] = "link_down"

    def apply(self, ctx: FaultContext) -> Effect:
        return _CUT


@dataclass(frozen=True)
class Partition(Fault):
    """The team is split into groups; no message crosses between groups."""

    KIND: ClassVar[str] = "partition"
    groups: tuple[frozenset[int], ...] = ()

    def _group(self, agent: int) -> int:
        for i, g in enumerate(self.groups):
            if agent in g:
                return i
        return -1  # the unlisted agents form one group of their own

    def matches(self, src: int, dst: int) -> bool:
        return self._group(src) != self._group(dst)

    def agents(self) -> set[int]:
        return set().union(*self.groups) if self.groups else set()

    def apply(self, ctx: FaultContext) -> Effect:
        return _CUT


@dataclass(frozen=True)
class Loss(Fault):
    """Independent loss with probability ``p``."""

    KIND: ClassVar[str] = "loss"
    p: float = 0.0

    def apply(self, ctx: FaultContext) -> Effect:
        if self.p > 0.0 and ctx.random() < self.p:
            return _LOST
        return _NOTHING


@dataclass(frozen=True)
class BurstLoss(Fault):
    """Gilbert-Elliott bursty loss: a two-state Markov chain per link, stepped per message."""

    KIND: ClassVar[str] = "burst_loss"
    p_enter: float = 0.0
    p_exit: float = 1.0
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def apply(self, ctx: FaultContext) -> Effect:
        bad = ctx.recall(False)  # the chain's state on this link: starts good
        bad = (ctx.random() >= self.p_exit) if bad else (ctx.random() < self.p_enter)
        ctx.remember(bad)
        if ctx.random() < (self.loss_bad if bad else self.loss_good):
            return _LOST
        return _NOTHING


@dataclass(frozen=True)
class Delay(Fault):
    """Extra delay ``delay_s + U(0, jitter_s)``."""

    KIND: ClassVar[str] = "delay"
    delay_s: float = 0.0
    jitter_s: float = 0.0

    def apply(self, ctx: FaultContext) -> Effect:
        extra = self.delay_s + (self.jitter_s * ctx.random() if self.jitter_s > 0.0 else 0.0)
        return Effect(delay_s=extra) if extra > 0.0 else _NOTHING


@dataclass(frozen=True)
class Duplicate(Fault):
    """With probability ``p`` the message is delivered twice, the copy ``gap_s`` later."""

    KIND: ClassVar[str] = "duplicate"
    p: float = 0.0
    gap_s: float = 0.0

    def apply(self, ctx: FaultContext) -> Effect:
        if self.p > 0.0 and ctx.random() < self.p:
            return Effect(copy_gap_s=self.gap_s)
        return _NOTHING


@dataclass(frozen=True)
class Reorder(Fault):
    """With probability ``p`` the message is held ``U(0, max_delay_s)``, so later ones pass it."""

    KIND: ClassVar[str] = "reorder"
    p: float = 0.0
    max_delay_s: float = 0.0

    def apply(self, ctx: FaultContext) -> Effect:
        if self.p > 0.0 and ctx.random() < self.p:
            extra = self.max_delay_s * ctx.random()
            if extra > 0.0:  # a hold of 0 s (max_delay_s = 0) delays nothing
                return Effect(delay_s=extra)
        return _NOTHING


@dataclass(frozen=True)
class Crash(Fault):
    """Agent ``agent`` is down for the window; the radio drops its traffic both ways."""

    KIND: ClassVar[str] = "crash"
    agent: int = 0

    def matches(self, src: int, dst: int) -> bool:
        return src == self.agent or dst == self.agent

    def agents(self) -> set[int]:
        return {self.agent}

    def apply(self, ctx: FaultContext) -> Effect:
        return _CUT


@dataclass(frozen=True)
class Disconnect(Fault):
    """Agent ``agent``'s container (or, with ``netsim``, the netsim's) is off the network for the
    window. Nothing for the radio to do: the network itself carries nothing to or from it."""

    KIND: ClassVar[str] = "disconnect"
    agent: int | None = None
    netsim: bool = False

    def matches(self, src: int, dst: int) -> bool:
        return False

    def agents(self) -> set[int]:
        return set() if self.agent is None else {self.agent}

    def apply(self, ctx: FaultContext) -> Effect:
        return _NOTHING

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        if not self.netsim:
            d.pop("netsim", None)
        return d


FAULT_KINDS: dict[str, type[Fault]] = {
    c.KIND: c for c in (LinkDown, Partition, Loss, BurstLoss, Delay, Duplicate, Reorder, Crash, Disconnect)
}

# kind -> {key: (parser, required)}; parsers raise ValueError with the message after the key.
_WINDOW_KEYS = ("from_stage", "until_stage", "from_time", "until_time")


def _int(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"must be an integer, got {v!r}")
    return v


def _index(v: Any) -> int:
    v = _int(v)
    if v < 0:
        raise ValueError(f"must be an agent index >= 0, got {v}")
    return v


def _nonneg(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise ValueError(f"must be a finite number >= 0, got {v!r}")
    return float(v)


def _prob(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
        raise ValueError(f"must be a probability in [0, 1], got {v!r}")
    return float(v)


def _bool(v: Any) -> bool:
    if not isinstance(v, bool):
        raise ValueError(f"must be true or false, got {v!r}")
    return v


def _name(v: Any) -> str:
    if not isinstance(v, str) or len(v) > 64:
        raise ValueError(f"must be a string of at most 64 characters, got {v!r}")
    return v


def _groups(v: Any) -> tuple[frozenset[int], ...]:
    if not isinstance(v, list) or not v or not all(isinstance(g, list) and g for g in v):
        raise ValueError("must be a non-empty list of non-empty lists of agent indices")
    groups = tuple(frozenset(_index(x) for x in g) for g in v)
    if sum(len(g) for g in groups) != len(set().union(*groups)):
        raise ValueError("groups must be disjoint")
    return groups


_LINK = {"a": (_index, False), "b": (_index, False), "bidirectional": (_bool, False)}
_KEYS: dict[str, dict[str, tuple[Any, bool]]] = {
    "link_down": {"a": (_index, True), "b": (_index, True), "bidirectional": (_bool, False)},
    "partition": {"groups": (_groups, True)},
    "loss": {**_LINK, "p": (_prob, True)},
    "burst_loss": {**_LINK, "p_enter": (_prob, True), "p_exit": (_prob, True),
                   "loss_good": (_prob, False), "loss_bad": (_prob, False)},
    "delay": {**_LINK, "delay_s": (_nonneg, True), "jitter_s": (_nonneg, False)},
    "duplicate": {**_LINK, "p": (_prob, True), "gap_s": (_nonneg, False)},
    "reorder": {**_LINK, "p": (_prob, True), "max_delay_s": (_nonneg, True)},
    "crash": {"agent": (_index, True)},
    "disconnect": {"agent": (_index, False), "netsim": (_bool, False)},
}
_COMMON = {"kind": (None, True), "name": (_name, False),
           "from_stage": (_index, False), "until_stage": (_index, False),
           "from_time": (_nonneg, False), "until_time": (_nonneg, False)}


def fault_from_dict(d: Mapping[str, Any], where: str = "fault",
                    n_agents: int | None = None) -> Fault:
    """Build one fault from its schedule-file table.

    Parameters
    ----------
    d : mapping
        The table, e.g. ``{"kind": "loss", "p": 0.3, "from_stage": 2}``.
    where : str
        Prefix for error messages (``fault[3]``).
    n_agents : int, optional
        Team size; agent indices must be below it.

    Raises
    ------
    FaultError
        Naming the bad key.
    """
    if not isinstance(d, Mapping):
        raise FaultError(f"{where}: must be a table, got {type(d).__name__}")
    kind = d.get("kind")
    if not isinstance(kind, str):
        raise FaultError(f"{where}.kind: required, one of {sorted(FAULT_KINDS)}")
    kind = kind.replace("-", "_")
    if kind not in FAULT_KINDS:
        raise FaultError(f"{where}.kind: unknown kind {kind!r}, expected one of "
                         f"{sorted(FAULT_KINDS)}")
    allowed = {**_COMMON, **_KEYS[kind]}
    values: dict[str, Any] = {}
    for key, raw in d.items():
        if key not in allowed:
            raise FaultError(f"{where}.{key}: unknown key for kind {kind!r} "
                             f"(allowed: {', '.join(sorted(allowed))})")
        parser = allowed[key][0]
        if parser is not None:
            try:
                values[key] = parser(raw)
            except ValueError as exc:
                raise FaultError(f"{where}.{key}: {exc}") from exc
    for key, (_, required) in allowed.items():
        if required and key not in d:
            raise FaultError(f"{where}.{key}: required for kind {kind!r}")
    if ("a" in values) != ("b" in values):
        raise FaultError(f"{where}.{'b' if 'a' in values else 'a'}: a and b go together")
    if "a" in values and values["a"] == values["b"]:
        raise FaultError(f"{where}.b: a link needs two different agents")
    for lo, hi in (("from_stage", "until_stage"), ("from_time", "until_time")):
        if lo in values and hi in values and values[hi] <= values[lo]:
            raise FaultError(f"{where}.{hi}: must be greater than {lo}")
    if kind == "disconnect" and ("agent" in values) == bool(values.get("netsim")):
        raise FaultError(f"{where}.agent: a disconnect names one part: agent = N, or netsim = true")
    window = Window(**{k: values.pop(k) for k in _WINDOW_KEYS if k in values})
    fault = FAULT_KINDS[kind](window=window, **values)
    if n_agents is not None:
        bad = sorted(x for x in fault.agents() if x >= n_agents)
        if bad:
            raise FaultError(f"{where}: agent index {bad[0]} out of range for {counted(n_agents, 'agent')}")
    return fault


@dataclass(frozen=True)
class FaultSchedule:
    """An ordered, immutable list of faults (order fixes the random draws: keep it stable)."""

    faults: tuple[Fault, ...] = ()

    def __iter__(self) -> Iterator[Fault]:
        return iter(self.faults)

    def __len__(self) -> int:
        return len(self.faults)

    @classmethod
    def from_toml_dict(cls, d: Mapping[str, Any], n_agents: int | None = None) -> FaultSchedule:
        """Build a schedule from a parsed TOML document ``{"fault": [table, ...]}``.

        Raises
        ------
        FaultError
            Naming the bad key.
        """
        if not isinstance(d, Mapping):
            raise FaultError("fault schedule: must be a table")
        for key in d:
            if key != "fault":
                raise FaultError(f"{key}: unknown top-level key (expected [[fault]] tables)")
        tables = d.get("fault", [])
        if not isinstance(tables, list):
            raise FaultError("fault: must be an array of tables ([[fault]])")
        faults = tuple(fault_from_dict(t, f"fault[{i}]", n_agents) for i, t in enumerate(tables))
        named: dict[str, int] = {}
        for i, f in enumerate(faults):
            if f.name and f.name in named:
                raise FaultError(f"fault[{i}].name: {f.name!r} already names fault[{named[f.name]}] "
                                 "(names are unique in a schedule: reports and live clears go by name)")
            named.setdefault(f.name, i)
        return cls(faults)

    @classmethod
    def from_toml_file(cls, path: str | PathLike[str],
                       n_agents: int | None = None) -> FaultSchedule:
        """Read a schedule file. Raises FaultError if unreadable, not TOML or invalid."""
        try:
            with open(path, "rb") as fh:
                doc = tomllib.load(fh)
        except OSError as exc:
            raise FaultError(f"{path}: {exc.strerror}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise FaultError(f"{path}: not valid TOML: {exc}") from exc
        try:
            return cls.from_toml_dict(doc, n_agents)
        except FaultError as exc:
            raise FaultError(f"{path}: {exc}") from exc

    def validate(self, n_agents: int) -> None:
        """Raise FaultError if a fault names an agent index ``>= n_agents``."""
        for i, f in enumerate(self.faults):
            bad = sorted(x for x in f.agents() if x >= n_agents)
            if bad:
                raise FaultError(f"fault[{i}]: agent index {bad[0]} out of range for "
                                 f"{counted(n_agents, 'agent')}")

    def ineffective(self) -> list[str]:
        """Why each fault that can never act has no effect, as ``fault[i]: ...`` lines.

        Only neighbours in the chain (agents ``n`` and ``n + 1``) exchange messages, so a fault
        on the link of two other agents applies to nothing. Legal, but surely not meant: the
        caller shows these as warnings.
        """
        out = []
        for i, f in enumerate(self.faults):
            if f.a is not None and f.b is not None and abs(f.a - f.b) != 1:
                out.append(f"fault[{i}]: {f.KIND} between agents {f.a} and {f.b} has no effect: they are not "
                           "neighbours, and only neighbours (agents n and n + 1) exchange messages")
        return out

    def crashes(self) -> list[Crash]:
        """The crash faults, for the process that kills and restarts agents."""
        return [f for f in self.faults if isinstance(f, Crash)]

    def disconnects(self) -> list[Disconnect]:
        """The disconnect faults, for the container runtime that takes parts off the network."""
        return [f for f in self.faults if isinstance(f, Disconnect)]

    def to_dicts(self) -> list[dict[str, Any]]:
        """The schedule in schedule-file form (JSON-able)."""
        return [f.to_dict() for f in self.faults]
