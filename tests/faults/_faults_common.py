"""Shared pieces of the fault tests: random lattice cases, fault schedules, independent checks,
and an instrumented in-memory mission that counts what the radio and the agents really did.

Everything here checks the system from the outside: spacings are recomputed from the flown
trajectory, message counts from what the agents' transports sent and their handlers received.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hypothesis import strategies as st

from agent.runner import AgentRunner
from coordinator.mission import Flight, MemoryTeam, StageRecord, TeamSetup, fly
from netsim.faults import Fault, FaultSchedule, fault_from_dict
from netsim.linkmodel import LinkModel, Verdict
from netsim.memory import MemoryNetwork
from netsim.messages import peek_header
from netsim.transport import Handler, Node, PeerHandler
from planners import LatticeSpec
from scenario.world import LatticeTeam

#: Slack on the stage deadline: a few network hops of the memory network, and float rounding.
DEADLINE_SLACK_S = 1e-3

#: Kinds whose windows start and end at stage boundaries in the safe class.
SAFE_KINDS = ("link_down", "partition", "crash")
LOSSY_KINDS = ("loss", "burst_loss", "delay", "duplicate", "reorder")

#: Measured tallies, printed by ``conftest.py`` at the end of the run: name -> counter.
TALLY: dict[str, Counter] = {}
#: Measured violations outside the safe class: (tally name, case repro, what the pair saw).
MEASURED: list[tuple[str, str, str]] = []
#: Stages flown per in-memory property test (the issue asks for >= 5,000 in total).
STAGES_FLOWN: Counter = Counter()


# --------------------------------------------------------------------------- cases


@dataclass
class Case:
    """One random lattice mission and its fault schedule (everything needed to replay it)."""

    spec: LatticeSpec
    field: np.ndarray
    positions: np.ndarray
    stages: int
    algorithm: str
    comm_range: float
    faults: list[dict[str, Any]]
    seed: int
    field_seed: int

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    def schedule(self) -> FaultSchedule:
        """The faults as a schedule (validated like a TOML file would be)."""
        return FaultSchedule(tuple(fault_from_dict(f, f"fault[{i}]", self.n) for i, f in enumerate(self.faults)))

    def kwargs(self) -> dict[str, Any]:
        """Arguments of :func:`coordinator.mission.run_lattice_memory_mission`."""
        return dict(spec=self.spec, field=self.field, x_min=0, positions=self.positions, algorithm=self.algorithm,
                    stages=self.stages, comm_range=self.comm_range, faults=self.schedule(), seed=self.seed)

    def repro(self) -> str:
        """A paste-able description for failure messages and bug reports."""
        s = self.spec
        return (f"LatticeSpec(controls={s.controls}, lookahead={s.lookahead}, min_separation={s.min_separation}, "
                f"max_separation={s.max_separation}); positions={self.positions.tolist()}; stages={self.stages}; "
                f"algorithm={self.algorithm!r}; comm_range={self.comm_range}; seed={self.seed}; "
                f"field=random_field({self.field_seed}, {self.field.shape}); faults={self.faults}")


def random_field(seed: int, shape: tuple[int, int]) -> np.ndarray:
    """A field of returns quantised to 1/64 (exact sums, so ties are decided by the tie rule)."""
    return np.round(np.random.default_rng(seed).normal(size=shape) * 64) / 64


CONTROLS = ((-2, -1, 0, 1, 2), (-1, 0, 1), (0, -1, 1), (-2, 0, 2))


@st.composite
def lattice_case(draw: st.DrawFn, *, faults: Callable[..., st.SearchStrategy] | None = None,
                 stages: tuple[int, int] = (4, 14), short_range: bool = False) -> Case:
    """A random lattice mission, N = 2..8, L = 1..4, under the schedule ``faults(n, stages, band)`` draws."""
    n = draw(st.integers(2, 8), label="n")
    lookahead = draw(st.integers(1, 4), label="L")
    controls = draw(st.sampled_from(CONTROLS))
    lo = draw(st.integers(0, 2))
    hi = draw(st.integers(lo + 2, lo + 5))
    spec = LatticeSpec(controls=controls, lookahead=lookahead, min_separation=lo, max_separation=hi)
    gaps = draw(st.lists(st.integers(lo + 1, hi - 1), min_size=n - 1, max_size=n - 1))
    margin = draw(st.integers(0, 6))
    x0 = draw(st.integers(0, 6))
    pos = np.concatenate([[x0], x0 + np.cumsum(gaps, dtype=np.int64)]).astype(np.int64)
    k = draw(st.integers(*stages), label="stages")
    width = int(pos[-1]) + 1 + margin
    field_seed = draw(st.integers(0, 2**31 - 1))
    algorithm = draw(st.sampled_from(("optimal", "best-leader", "best-paths")))
    comm_range: float = float(hi)
    if short_range:
        # Anything from "nobody hears anybody" to "just below the band's top".
        comm_range = draw(st.sampled_from((0.5, float(lo + 1), hi - 0.5, hi - 1.0, float(hi))))
    sched = draw(faults(n, k, spec)) if faults is not None else []
    seed = draw(st.integers(0, 2**16))
    return Case(spec, random_field(field_seed, (k + lookahead + 1, width)), pos, k, algorithm, comm_range,
                sched, seed, field_seed)


@st.composite
def stage_window(draw: st.DrawFn, stages: int, open_end: bool = True) -> dict[str, int]:
    """``from_stage``/``until_stage`` keys (either may be absent) inside or just past the mission."""
    w: dict[str, int] = {}
    start = draw(st.one_of(st.none(), st.integers(0, stages - 1)))
    if start is not None:
        w["from_stage"] = start
    end = draw(st.one_of(st.none(), st.integers((start or 0) + 1, stages + 1))) if open_end else \
        draw(st.integers((start or 0) + 1, stages + 1))
    if end is not None:
        w["until_stage"] = end
    return w


@st.composite
def time_window(draw: st.DrawFn, stages: int) -> dict[str, float]:
    """``from_time``/``until_time`` in virtual seconds: starts and ends anywhere inside stages."""
    start = draw(st.floats(0.0, 1.2 * stages, allow_nan=False))
    length = draw(st.floats(0.001, 3.0, allow_nan=False))
    return {"from_time": start, "until_time": start + length}


@st.composite
def _pair(draw: st.DrawFn, n: int) -> tuple[int, int]:
    if n == 2 or draw(st.integers(0, 4)) > 0:  # mostly chain links, sometimes any pair
        a = draw(st.integers(0, n - 2))
        b = a + 1
    else:
        a, b = draw(st.lists(st.integers(0, n - 1), min_size=2, max_size=2, unique=True))
    return (b, a) if draw(st.booleans()) else (a, b)


@st.composite
def _groups(draw: st.DrawFn, n: int) -> list[list[int]]:
    labels = draw(st.lists(st.integers(0, 3), min_size=n, max_size=n))
    groups: dict[int, list[int]] = {}
    for i, g in enumerate(labels):
        if g < 3:  # label 3: left out, i.e. in the implicit "everyone unlisted" group
            groups.setdefault(g, []).append(i)
    return list(groups.values()) or [[0]]


@st.composite
def safe_fault(draw: st.DrawFn, n: int, stages: int) -> dict[str, Any]:
    """One fault of the provably safe class: stage-aligned link down (one way too), partition, crash."""
    kind = draw(st.sampled_from(SAFE_KINDS))
    w = draw(stage_window(stages))
    if kind == "link_down":
        a, b = draw(_pair(n))
        return {"kind": kind, "a": a, "b": b, "bidirectional": draw(st.booleans()), **w}
    if kind == "partition":
        return {"kind": kind, "groups": draw(_groups(n)), **w}
    return {"kind": "crash", "agent": draw(st.integers(0, n - 1)), **w}


def safe_schedule(n: int, stages: int, spec: LatticeSpec) -> st.SearchStrategy:
    """0..4 safe faults."""
    return st.lists(safe_fault(n, stages), max_size=4)


@st.composite
def lossy_fault(draw: st.DrawFn, n: int, stages: int) -> dict[str, Any]:
    """One fault outside the safe class: random loss/delay/duplication/reordering, or a
    link-down or partition starting and ending at arbitrary times."""
    kind = draw(st.sampled_from(LOSSY_KINDS + ("link_down_timed", "partition_timed")))
    if kind.endswith("_timed"):
        w: dict[str, Any] = draw(time_window(stages))
        if kind == "link_down_timed":
            a, b = draw(_pair(n))
            return {"kind": "link_down", "a": a, "b": b, "bidirectional": draw(st.booleans()), **w}
        return {"kind": "partition", "groups": draw(_groups(n)), **w}
    w = draw(st.one_of(stage_window(stages), time_window(stages), st.just({})))
    link: dict[str, int] = {}
    if draw(st.booleans()):
        a, b = draw(_pair(n))
        link = {"a": a, "b": b}
    prob = st.floats(0.0, 0.6, allow_nan=False)
    if kind == "loss":
        return {"kind": kind, "p": draw(prob), **link, **w}
    if kind == "burst_loss":
        return {"kind": kind, "p_enter": draw(st.floats(0.0, 0.3)), "p_exit": draw(st.floats(0.1, 1.0)),
                "loss_bad": draw(st.floats(0.5, 1.0)), **link, **w}
    if kind == "delay":
        return {"kind": kind, "delay_s": draw(st.floats(0.0, 0.4)), "jitter_s": draw(st.floats(0.0, 0.3)),
                **link, **w}
    if kind == "duplicate":
        return {"kind": kind, "p": draw(prob), "gap_s": draw(st.floats(0.0, 0.05)), **link, **w}
    return {"kind": "reorder", "p": draw(prob), "max_delay_s": draw(st.floats(0.0, 0.3)), **link, **w}


def lossy_schedule(n: int, stages: int, spec: LatticeSpec) -> st.SearchStrategy:
    """1..4 faults, at least one outside the safe class, possibly mixed with safe ones."""
    return st.tuples(st.lists(lossy_fault(n, stages), min_size=1, max_size=3),
                     st.lists(safe_fault(n, stages), max_size=1)).map(lambda t: t[0] + t[1])


# --------------------------------------------------------------------------- checks


def band_violations(trajectory: np.ndarray, spec: LatticeSpec) -> list[tuple[int, int, int]]:
    """``(stage, left agent, spacing)`` wherever ``A_lo < x_{n+1} - x_n < A_hi`` fails after a stage."""
    traj = np.asarray(trajectory, dtype=np.int64)
    out = []
    for k in range(1, traj.shape[0]):
        for a in range(traj.shape[1] - 1):
            gap = int(traj[k, a + 1] - traj[k, a])
            if not spec.min_separation < gap < spec.max_separation:
                out.append((k - 1, a, gap))
    return out


def bad_steps(trajectory: np.ndarray, spec: LatticeSpec) -> list[tuple[int, int, int]]:
    """``(stage, agent, step)`` wherever a UAV moved by something that is not a control."""
    traj = np.asarray(trajectory, dtype=np.int64)
    steps = np.diff(traj, axis=0)
    return [(k, a, int(steps[k, a])) for k in range(steps.shape[0]) for a in range(steps.shape[1])
            if int(steps[k, a]) not in spec.controls]


def late_stages(records: list[StageRecord], budget_s: float) -> list[tuple[int, float, float | None]]:
    """Stages that ended after ``1.5 * budget`` or whose last commit came after the agents' deadline."""
    out = []
    for r in records:
        dur = (r.finished_at or math.inf) - r.started_at
        commit = None if r.last_commit_at is None else r.last_commit_at - r.started_at
        if dur > budget_s * 1.5 + DEADLINE_SLACK_S or (commit is not None and commit > budget_s + DEADLINE_SLACK_S):
            out.append((r.stage, dur, commit))
    return out


def crashed_at(faults: list[dict[str, Any]], stage: int) -> set[int]:
    """Agents whose stage-aligned crash window contains ``stage``."""
    out = set()
    for f in faults:
        if f["kind"] == "crash" and f.get("from_stage", 0) <= stage < f.get("until_stage", math.inf):
            out.add(f["agent"])
    return out


def explain_stage(rec: StageRecord, agents: list[int]) -> str:
    """What each of ``agents`` saw and did in stage ``rec`` (for bug reports)."""
    parts = []
    for a in agents:
        links = rec.links.get(a)
        view = "no commit" if a in rec.missing else f"links(left,right)={links}"
        plan = rec.plans.get(a)
        parts.append(f"UAV {a}: {view}, contingency={rec.contingency.get(a)}, attempt={rec.attempt.get(a)}, "
                     f"detail={rec.detail.get(a)!r}, plan={None if plan is None else plan[:, 0].tolist()}")
    return "; ".join(parts)


# --------------------------------------------------------------------------- instrumented mission


class RecordingLinkModel(LinkModel):
    """A :class:`LinkModel` that keeps every verdict it returns, in routing order."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.verdicts: list[tuple[int, int, int, Verdict]] = []

    def route(self, src: int, dst: int, stage: int, now: float, nbytes: int) -> Verdict:
        verdict = super().route(src, dst, stage, now, nbytes)
        self.verdicts.append((stage, src, dst, verdict))
        return verdict


@dataclass
class RadioLog:
    """What the agents' transports sent and their handlers received, in order."""

    sent: list[tuple[int, str, int, int]] = field(default_factory=list)  # (stage, kind, src, dst)
    received: Counter = field(default_factory=Counter)  # (stage, kind, src, dst) -> copies


class ProxyTransport:
    """Forwards everything to the agent's own transport (subclasses see the radio first)."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner
        self.node = inner.node
        self.mission = inner.mission

    def send_radio(self, dst: int, payload: bytes) -> None:
        self._inner.send_radio(dst, payload)

    def publish(self, channel: str, payload: bytes) -> None:
        self._inner.publish(channel, payload)

    def now(self) -> float:
        return self._inner.now()

    def call_later(self, delay: float, fn: Callable[[], None]) -> Any:
        return self._inner.call_later(delay, fn)

    def close(self) -> None:
        self._inner.close()


class CountingTransport(ProxyTransport):
    """Transport proxy of one agent: records each radio payload it sends, forwards everything."""

    def __init__(self, inner: Any, log: RadioLog) -> None:
        super().__init__(inner)
        self._log = log

    def send_radio(self, dst: int, payload: bytes) -> None:
        h = peek_header(payload)
        self._log.sent.append((h.stage, h.kind, self.node.id, dst))
        self._inner.send_radio(dst, payload)



def _counting_handler(me: int, inner: Handler, log: RadioLog) -> Handler:
    def handler(channel: str, payload: bytes) -> None:
        if channel == "radio":
            h = peek_header(payload)
            log.received[(h.stage, h.kind, h.sender, me)] += 1
        inner(channel, payload)
    return handler


@dataclass
class Instrumented:
    """Outcome of :func:`run_instrumented`."""

    trajectory: np.ndarray
    records: list[StageRecord]
    netsim: dict[str, Any]
    verdicts: list[tuple[int, int, int, Verdict]]
    log: RadioLog
    undeliverable: int


class InstrumentedTeam(MemoryTeam):
    """A :class:`MemoryTeam` whose link model keeps its verdicts and whose agents' transports
    count what they send and receive (same event order, same result)."""

    def __init__(self, case: Case, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.case = case
        self.log = RadioLog()
        self.link: RecordingLinkModel | None = None

    def network(self, setup: TeamSetup) -> MemoryNetwork:
        w = setup.world
        self.link = RecordingLinkModel(w.n_vehicles, w.comm_range, w.metric, setup.faults, setup.seed)
        return MemoryNetwork(self.mission, latency=self.latency_s, link=self.link)

    def attach_agent(self, index: int, runner: AgentRunner) -> Any:
        assert self.net is not None
        peer: PeerHandler = runner.peer
        return CountingTransport(self.net.attach(Node.agent(index), _counting_handler(index, runner.handle, self.log),
                                                 peer), self.log)


#: Selects radio messages to lose at their sender: ``(stage, kind, sender, recipient)``.
DropRule = Callable[[int, str, int, int], bool]


class DroppingTransport(ProxyTransport):
    """Transport proxy of one agent: the radio messages ``drop`` selects never leave it."""

    def __init__(self, inner: Any, drop: DropRule, dropped: Counter) -> None:
        super().__init__(inner)
        self._drop = drop
        self._dropped = dropped

    def send_radio(self, dst: int, payload: bytes) -> None:
        h = peek_header(payload)
        if self._drop(h.stage, h.kind, self.node.id, dst):
            self._dropped[(h.stage, h.kind, self.node.id, dst)] += 1
            return
        self._inner.send_radio(dst, payload)



class DroppingTeam(MemoryTeam):
    """A :class:`MemoryTeam` whose agents lose exactly the radio messages ``drop`` selects
    (every copy, restarted processes too), counted in :attr:`dropped`."""

    def __init__(self, drop: DropRule, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.drop = drop
        self.dropped: Counter = Counter()

    def attach_agent(self, index: int, runner: AgentRunner) -> Any:
        return DroppingTransport(super().attach_agent(index, runner), self.drop, self.dropped)


def run_dropping(case: Case, drop: DropRule, *, budget_s: float = 1.0) -> tuple[Flight, Counter]:
    """Fly ``case`` on a :class:`DroppingTeam`: the flight, and what was dropped."""
    world = LatticeTeam.of(case.spec, case.field, 0, case.positions, stages=case.stages, comm_range=case.comm_range)
    team = DroppingTeam(drop, algorithm=case.algorithm)
    flight = fly(team, TeamSetup(world, case.stages, faults=case.schedule(), seed=case.seed), case.algorithm,
                 budget_s=budget_s)
    return flight, team.dropped


def run_instrumented(case: Case, *, mission: str = "memory", budget_s: float = 1.0,
                     latency_s: float = 1e-4) -> Instrumented:
    """Fly ``case`` as :func:`coordinator.mission.run_lattice_memory_mission` does, on an
    :class:`InstrumentedTeam`."""
    world = LatticeTeam.of(case.spec, case.field, 0, case.positions, stages=case.stages, comm_range=case.comm_range)
    team = InstrumentedTeam(case, latency_s=latency_s, algorithm=case.algorithm)
    flight = fly(team, TeamSetup(world, case.stages, mission=mission, faults=case.schedule(), seed=case.seed),
                 case.algorithm, budget_s=budget_s)
    assert team.link is not None and team.net is not None
    return Instrumented(flight.trajectory, flight.records, flight.netsim, team.link.verdicts, team.log,
                        team.net.undeliverable)


def verdict_counts(verdicts: list[tuple[int, int, int, Verdict]]) -> dict[int, Counter]:
    """Per stage, the link model's counters recomputed from its verdicts."""
    out: dict[int, Counter] = {}
    for stage, _src, _dst, v in verdicts:
        c = out.setdefault(stage, Counter())
        c["sent"] += 1
        if v.delivered:
            c["delivered"] += 1
            c["copies"] += len(v.delays)
            c["duplicated"] += len(v.delays) - 1
            c["delayed"] += v.delays[0] > 0.0
        elif v.reason == "range":
            c["dropped_range"] += 1
        else:
            c["dropped_fault"] += 1
            c["dropped_loss"] += v.reason == "loss"
    return out


def fault_objects(case: Case) -> list[Fault]:
    """The case's faults as parsed objects."""
    return list(case.schedule())


# --------------------------------------------------------------------------- files


def write_scenario(directory: Any, *, positions: list[int], spec: LatticeSpec, field: np.ndarray, stages: int,
                   comm_range: float | None = None, name: str = "scenario") -> Any:
    """Write ``<name>.toml`` and ``<name>.csv`` (a lattice scenario, x_min = 0); returns the TOML path."""
    from pathlib import Path

    d = Path(directory)
    csv = d / f"{name}.csv"
    csv.write_text("\n".join(",".join(repr(float(v)) for v in row) for row in field) + "\n", encoding="utf-8")
    toml = d / f"{name}.toml"
    toml.write_text(
        "[team]\n"
        f"positions = {[int(p) for p in positions]}\n"
        f"min_separation = {spec.min_separation}\n"
        f"max_separation = {spec.max_separation}\n"
        + (f"comm_range = {float(comm_range)!r}\n" if comm_range is not None else "")
        + "\n[lattice]\n"
        f"controls = {list(spec.controls)}\n"
        f"lookahead = {spec.lookahead}\n"
        f'field = "{csv.name}"\n'
        "\n[mission]\n"
        f"stages = {stages}\n",
        encoding="utf-8")
    return toml


def write_faults(path: Any, faults: list[dict[str, Any]]) -> Any:
    """Write a ``[[fault]]`` schedule file; returns its path."""
    from pathlib import Path

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, float):
            return repr(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return str(v)

    p = Path(path)
    p.write_text("".join("[[fault]]\n" + "".join(f"{k} = {value(v)}\n" for k, v in f.items()) + "\n"
                         for f in faults), encoding="utf-8")
    return p
