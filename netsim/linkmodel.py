"""The radio: which message gets through, when, how often (pure: no I/O, no clock).

**Range.** Agents ``a`` and ``b`` can talk when ``distance(a, b) <= comm_range`` (with a
relative tolerance of 1e-9 for floating-point rounding), where the distance is

* ``"lateral"``: ``|x_a - x_b|`` with ``x = position[0]`` (the lattice world, where the paper's
  connectivity depends on the relative lateral distance), or
* ``"euclidean"``: ``||p_a - p_b||`` (the plane world).

An agent whose position is not yet known (no telemetry) is out of range of everyone.

**Faults** (:mod:`netsim.faults`) apply themselves, in schedule order, to in-range messages:
each active fault that matches says what it does (:meth:`~netsim.faults.Fault.apply`). A
``link_down``/``partition``/``crash`` drops (reason ``"fault"``); ``loss``/``burst_loss`` drop at
random (reason ``"loss"``, counted in ``dropped_fault`` too); the first drop decides. The delays
of ``delay`` and ``reorder`` add up; the first ``duplicate`` that fires adds a copy. Stage
windows use the message's stage; time windows the ``now`` passed in (seconds since mission
start).

**Determinism.** Randomness comes from one seed through per-link substreams
(``SeedSequence(seed, spawn_key=(src, dst))``): the draws of one link never depend on traffic
on another. Draws happen only when a random fault matches.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import NetsimError
from .faults import DropReason, Fault, FaultSchedule

__all__ = ["Verdict", "LinkModel", "COUNTERS", "METRICS"]

METRICS = ("lateral", "euclidean")
COUNTERS = ("sent", "delivered", "dropped_range", "dropped_fault", "dropped_loss",
            "duplicated", "delayed", "bytes", "bytes_delivered")
_SENT, _DELIV, _DR, _DF, _DL, _DUP, _DEL, _B, _BD = range(len(COUNTERS))
_REL_TOL = 1e-9


@dataclass(frozen=True)
class Verdict:
    """What the radio does with one message.

    Attributes
    ----------
    delays : tuple of float
        Extra delay (s, beyond transport latency) of each delivered copy: empty = dropped, one
        = delivered once, two = duplicated.
    reason : DropReason or None
        Why it was dropped (None if delivered).
    """

    delays: tuple[float, ...]
    reason: DropReason | None = None

    @property
    def delivered(self) -> bool:
        return bool(self.delays)

    @property
    def duplicated(self) -> bool:
        return len(self.delays) > 1

    @property
    def delayed(self) -> bool:
        """Whether a fault delayed the (first) delivery; a duplicate's gap is not a delay."""
        return bool(self.delays) and self.delays[0] > 0.0


_DELIVER = Verdict((0.0,))
_DROPPED = {reason: Verdict((), reason) for reason in DropReason}


@dataclass
class _Entry:
    fault: Fault
    index: int
    active: bool = False
    cleared: bool = False
    effects: dict[str, int] = field(
        default_factory=lambda: {"dropped": 0, "delayed": 0, "duplicated": 0})


class _Context:
    """A fault's view of one message's link (implements :class:`~netsim.faults.FaultContext`):
    the link's random stream (looked up on first use) and, for the fault at ``index``, its
    state on the link. One per routed message; the link model points it at each fault."""

    __slots__ = ("_model", "_src", "_dst", "_rng", "index")

    def __init__(self, model: LinkModel, src: int, dst: int) -> None:
        self._model, self._src, self._dst = model, src, dst
        self._rng: np.random.Generator | None = None
        self.index = -1

    def random(self) -> float:
        if self._rng is None:
            self._rng = self._model._rng(self._src, self._dst)
        return self._rng.random()

    def recall(self, default: Any) -> Any:
        return self._model._fault_state.get((self.index, self._src, self._dst), default)

    def remember(self, state: Any) -> None:
        self._model._fault_state[(self.index, self._src, self._dst)] = state


class LinkModel:
    """Range, faults and counters of the radio between ``n_agents`` agents.

    Parameters
    ----------
    n_agents : int
        Team size; agents are ``0 .. n_agents - 1``.
    comm_range : float
        Communication range (``inf`` for none).
    metric : {"lateral", "euclidean"}
        Distance used for the range (see the module docstring).
    faults : FaultSchedule, optional
        Scheduled faults; more may be added live with :meth:`add_fault`.
    seed : int
        Seed of every random draw.
    """

    def __init__(self, n_agents: int, comm_range: float, metric: str = "lateral",
                 faults: FaultSchedule | None = None, seed: int = 0) -> None:
        if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
            raise NetsimError(f"n_agents must be an int >= 1, got {n_agents!r}")
        if not isinstance(comm_range, (int, float)) or math.isnan(comm_range) or comm_range < 0:
            raise NetsimError(f"comm_range must be a number >= 0, got {comm_range!r}")
        if metric not in METRICS:
            raise NetsimError(f"metric must be one of {METRICS}, got {metric!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise NetsimError(f"seed must be an int >= 0, got {seed!r}")
        self.n_agents = n_agents
        self.comm_range = float(comm_range)
        self.metric = metric
        self.seed = seed
        self._limit = self.comm_range * (1.0 + _REL_TOL)
        self._pos: list[list[tuple[int, tuple[float, ...]]]] = [[] for _ in range(n_agents)]
        self._entries: list[_Entry] = []
        self._rngs: dict[tuple[int, int], np.random.Generator] = {}
        # Per (fault index, src, dst): what the fault remembers of the link (FaultContext).
        self._fault_state: dict[tuple[int, int, int], Any] = {}
        self._totals = [0] * len(COUNTERS)
        self._per_stage: dict[int, list[int]] = {}
        self._per_link: dict[tuple[int, int], list[int]] = {}
        # Per (stage, src, dst): what a figure of link states by stage needs (one list a busy link).
        self._per_stage_link: dict[tuple[int, int, int], list[int]] = {}
        self._applied: list[dict[str, Any]] = []
        self._clock = (0, 0.0)  # latest (stage, now) seen: the log's monotone clock
        self._schedule = faults
        if faults is not None:
            faults.validate(n_agents)
            for f in faults:
                self._entries.append(_Entry(f, len(self._entries)))

    def fresh(self) -> LinkModel:
        """A link model as this one was built: the same radio, schedule and seed, nothing seen yet
        (no positions, counters, live faults or random draws)."""
        return LinkModel(self.n_agents, self.comm_range, self.metric, self._schedule, self.seed)

    # --- positions ------------------------------------------------------------------------

    def _check_agent(self, agent: int, what: str = "agent") -> int:
        if isinstance(agent, bool) or not isinstance(agent, (int, np.integer)) \
                or not 0 <= agent < self.n_agents:
            raise NetsimError(f"{what} {agent!r} is not an agent index < {self.n_agents}")
        return int(agent)

    def set_position(self, agent: int, position: Sequence[float] | np.ndarray,
                     stage: int | None = None) -> None:
        """Record the true position (1-D, finite) of ``agent`` from ``stage`` on.

        Positions are kept per stage so that a message is routed with the positions of
        *its* stage: a UAV that has already committed and moved (its telemetry says
        stage k+1) is still where it was for the stage-k messages in flight. Without a
        stage the position replaces the agent's latest one.
        """
        agent = self._check_agent(agent)
        p = np.asarray(position, dtype=float)
        if p.ndim != 1 or p.size == 0 or not np.isfinite(p).all():
            raise NetsimError(f"position of agent {agent} must be a finite 1-D vector")
        hist = self._pos[agent]
        pos = tuple(p.tolist())  # floats: math on tuples beats numpy scalars
        if stage is None:
            stage = hist[-1][0] if hist else 0
        k = bisect.bisect_left(hist, stage, key=lambda e: e[0])
        if k < len(hist) and hist[k][0] == stage:
            hist[k] = (stage, pos)
        else:
            hist.insert(k, (stage, pos))

    def position(self, agent: int, stage: int | None = None) -> tuple[float, ...] | None:
        """Position of ``agent`` at ``stage`` (latest recorded at or before it; the
        earliest known if none is; the latest if ``stage`` is None); None if unknown."""
        hist = self._pos[self._check_agent(agent)]
        if not hist:
            return None
        if stage is None:
            return hist[-1][1]
        k = bisect.bisect_right(hist, stage, key=lambda e: e[0])
        return hist[max(k - 1, 0)][1]

    def latest_stage(self, agent: int) -> int | None:
        """The stage of the newest position recorded for ``agent`` (None if none is)."""
        hist = self._pos[self._check_agent(agent)]
        return hist[-1][0] if hist else None

    def distance(self, a: int, b: int, stage: int | None = None) -> float:
        """Distance between two agents at ``stage`` under the metric (``inf`` if unknown)."""
        pa, pb = self.position(a, stage), self.position(b, stage)
        if pa is None or pb is None:
            return math.inf
        if self.metric == "lateral":
            return abs(pa[0] - pb[0])
        if len(pa) != len(pb):
            return math.inf  # inconsistent telemetry: never in range (the netsim rejects it first)
        return math.dist(pa, pb)

    def in_range(self, a: int, b: int, stage: int | None = None) -> bool:
        """Whether ``a`` and ``b`` are within communication range of each other."""
        return self.distance(a, b, stage) <= self._limit

    # --- faults ---------------------------------------------------------------------------

    def add_fault(self, fault: Fault, stage: int | None = None, now: float | None = None) -> int:
        """Add a fault live (after the schedule's); returns its index in :meth:`stats`."""
        bad = [x for x in fault.agents() if x >= self.n_agents]
        if bad:
            raise NetsimError(f"fault names agent {bad[0]} of a team of {self.n_agents}")
        self._entries.append(_Entry(fault, len(self._entries)))
        self.tick(self._clock[0] if stage is None else stage,
                  self._clock[1] if now is None else now)
        return len(self._entries) - 1

    @property
    def routed_stage(self) -> int:
        """The latest stage of a message routed so far (-1 before the first): a fault added
        now with a window from this stage or an earlier one missed some of its messages."""
        return max(self._per_stage, default=-1)

    def clear_faults(self, name: str = "", stage: int | None = None,
                     now: float | None = None) -> int:
        """End now every fault called ``name`` (every fault if empty); returns how many it
        ended: those not cleared before, whether or not their window had begun or passed."""
        n = 0
        for e in self._entries:
            if not e.cleared and (not name or e.fault.name == name):
                e.cleared = True
                n += 1
        self.tick(self._clock[0] if stage is None else stage,
                  self._clock[1] if now is None else now)
        return n

    def tick(self, stage: int, now: float) -> None:
        """Advance the log's clock and record faults starting or ending (cheap; call often)."""
        stage = max(stage, self._clock[0])
        now = max(now, self._clock[1])
        self._clock = (stage, now)
        for e in self._entries:
            active = not e.cleared and e.fault.window.active(stage, now)
            if active != e.active:
                e.active = active
                self._applied.append({
                    "fault": e.index, "kind": e.fault.KIND, "name": e.fault.name,
                    "event": "start" if active else "end", "stage": stage, "time": now,
                    "spec": e.fault.to_dict()})

    def applied(self) -> list[dict[str, Any]]:
        """Every fault start/end observed, with its stage and time, in order."""
        return list(self._applied)

    def _rng(self, src: int, dst: int) -> np.random.Generator:
        rng = self._rngs.get((src, dst))
        if rng is None:
            rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(src, dst)))
            self._rngs[(src, dst)] = rng
        return rng

    def _apply_faults(self, src: int, dst: int, stage: int, now: float) -> Verdict:
        delay, dup_gap, effects = 0.0, None, []
        ctx = _Context(self, src, dst)
        for e in self._entries:
            f = e.fault
            if e.cleared or not f.window.active(stage, now) or not f.matches(src, dst):
                continue
            ctx.index = e.index
            effect = f.apply(ctx)
            if effect.drop is not None:
                e.effects["dropped"] += 1
                return _DROPPED[effect.drop]
            if effect.delay_s > 0.0:
                delay += effect.delay_s
                effects.append((e, "delayed"))
            if effect.copy_gap_s is not None and dup_gap is None:
                dup_gap = effect.copy_gap_s
                effects.append((e, "duplicated"))
        for e, what in effects:
            e.effects[what] += 1
        if dup_gap is None:
            return Verdict((delay,)) if delay > 0.0 else _DELIVER
        return Verdict((delay, delay + dup_gap))

    # --- routing --------------------------------------------------------------------------

    def route(self, src: int, dst: int, stage: int, now: float, nbytes: int) -> Verdict:
        """Decide the fate of one message ``src -> dst`` of ``nbytes`` bytes and count it.

        Parameters
        ----------
        src, dst : int
            Sender and recipient agent indices (different).
        stage : int
            The message's stage (selects stage-windowed faults and the per-stage counters).
        now : float
            Seconds since mission start (selects time-windowed faults).
        nbytes : int
            Size of the message, for the byte counters.
        """
        src, dst = self._check_agent(src, "src"), self._check_agent(dst, "dst")
        if src == dst:
            raise NetsimError(f"agent {src} cannot send a radio message to itself")
        if self._entries and (stage > self._clock[0] or now > self._clock[1]):
            self.tick(stage, now)
        if not self.in_range(src, dst, stage):
            verdict = _DROPPED[DropReason.RANGE]
        elif self._entries:
            verdict = self._apply_faults(src, dst, stage, now)
        else:
            verdict = _DELIVER
        link = self._per_link.get((src, dst))
        if link is None:
            link = self._per_link[(src, dst)] = [0] * len(COUNTERS)
        per_stage = self._per_stage.get(stage)
        if per_stage is None:
            per_stage = self._per_stage[stage] = [0] * len(COUNTERS)
        stage_link = self._per_stage_link.get((stage, src, dst))
        if stage_link is None:
            stage_link = self._per_stage_link[(stage, src, dst)] = [0] * len(COUNTERS)
        for c in (self._totals, link, per_stage, stage_link):
            c[_SENT] += 1
            c[_B] += nbytes
            if verdict.delays:
                c[_DELIV] += 1
                c[_BD] += nbytes * len(verdict.delays)
                if len(verdict.delays) > 1:
                    c[_DUP] += len(verdict.delays) - 1
                if verdict.delays[0] > 0.0:
                    c[_DEL] += 1
            elif verdict.reason is DropReason.RANGE:
                c[_DR] += 1
            else:
                c[_DF] += 1
                if verdict.reason is DropReason.LOSS:
                    c[_DL] += 1
        return verdict

    # --- statistics -----------------------------------------------------------------------

    @staticmethod
    def _named(c: Iterable[int]) -> dict[str, int]:
        return dict(zip(COUNTERS, c))

    def _stage_links(self) -> dict[str, dict[str, dict[str, int]]]:
        out: dict[str, dict[str, dict[str, int]]] = {}
        for (s, a, b), c in sorted(self._per_stage_link.items()):
            out.setdefault(str(s), {})[f"{a}->{b}"] = {k: n for k, n in zip(COUNTERS, c) if n}
        return out

    def stats(self) -> dict[str, Any]:
        """JSON-able statistics.

        Returns
        -------
        dict
            ``{"n_agents", "comm_range", "metric", "seed", "totals": {counter: n},
            "per_stage": {"<stage>": {...}}, "per_link": {"<src>-><dst>": {...}},
            "per_stage_link": {"<stage>": {"<src>-><dst>": {...}}},
            "faults": [{"index", "spec", "dropped", "delayed", "duplicated"}],
            "applied": [...], "positions": {"<agent>": [..] | None}}``. Counters: ``sent =
            delivered + dropped_range + dropped_fault``; ``dropped_loss`` is the random part
            of ``dropped_fault``; ``duplicated`` counts extra copies; ``delayed`` messages
            whose delivery was delayed by a fault; ``bytes`` offered, ``bytes_delivered``
            including copies. ``per_stage_link`` lists only the links that carried messages in
            a stage, and of each only its nonzero counters.
        """
        return {
            "n_agents": self.n_agents,
            "comm_range": self.comm_range if math.isfinite(self.comm_range) else None,
            "metric": self.metric,
            "seed": self.seed,
            "totals": self._named(self._totals),
            "per_stage": {str(s): self._named(c) for s, c in sorted(self._per_stage.items())},
            "per_link": {f"{a}->{b}": self._named(c)
                         for (a, b), c in sorted(self._per_link.items())},
            "per_stage_link": self._stage_links(),
            "faults": [{"index": e.index, "spec": e.fault.to_dict(), **e.effects}
                       for e in self._entries],
            "applied": self.applied(),
            "positions": {str(i): (list(h[-1][1]) if h else None)
                          for i, h in enumerate(self._pos)},
        }
