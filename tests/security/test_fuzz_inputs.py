"""Fuzzing the inputs of the agent, the netsim and the coordinator (issue 5, "bad input").

``tests/netsim/test_netsim_messages.py`` already fuzzes :func:`netsim.messages.decode` and
``peek_header`` (random bytes, mutated encodings, hostile msgpack structures). What it cannot
see is what happens *after* decoding: a message that is well-formed and correctly signed (a
team member's bug, or anyone holding the mission key) can still be nonsense to its receiver.
These tests drive the real receivers with such input:

* :meth:`AgentRunner.handle` (radio and stage channels, every phase of a stage, every
  algorithm), and the stages that follow, since bad state can crash a UAV later, in a timer;
* :meth:`NetsimCore.on_radio`, ``on_telemetry``, ``on_fault``, ``on_stage``;
* :meth:`StageClock.handle` (the coordinator).

Invariants: nothing raises; input that does not decode (or fails the MAC) is counted exactly
once under a reason; an agent still commits every stage by its deadline.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _scale import examples
from _security_harness import (
    AGENT_INBOUND_KINDS,
    KEY,
    MISSION,
    POSITIONS,
    SPEC,
    WRONG_KEY,
    FakeTransport,
    Team,
    hostile_message,
    make_agent,
    mutate_bytes,
    one_key,
    total,
)
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from coordinator.mission.stage_clock import StageClock
from netsim import messages as m
from netsim.core import NetsimCore
from netsim.errors import MessageError
from netsim.linkmodel import LinkModel
from netsim.transport import Node
from scenario.world import LatticeTeam

pytestmark = pytest.mark.unit

FUZZ = settings(max_examples=examples(150), deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
ALGORITHMS = ("optimal", "best-paths", "best-leader")


def _decodes(payload: bytes, key: bytes | None = KEY) -> bool:
    try:
        m.decode(payload, key)
    except MessageError:
        return False
    return True


def feed(team: Team, channel: str, payload: bytes) -> None:
    """Hand one payload to the runner; an undecodable one must be counted exactly once."""
    before = total(team.runner.rejected)
    team.runner.handle(channel, payload)
    if not team.runner.done and not _decodes(payload):
        assert total(team.runner.rejected) == before + 1, (channel, payload[:40])


def commits(team: Team) -> dict[int, m.Commit]:
    """The agent's commits so far, by stage."""
    out = {}
    for ch, payload in team.transport.published:
        if ch == "commit":
            c = m.decode(payload, KEY)
            out[c.stage] = c
    return out


def to_phase(team: Team, phase: int, algorithm: str) -> int:
    """Drive the agent to ``phase``: 0 before any stage, 1 stage 0 begun, 2 links up too.

    Returns the current stage (-1 in phase 0).
    """
    if phase >= 1:
        team.stage_start(0, algorithm)
    if phase >= 2:
        team.links_up(0)
    return 0 if phase else -1


def fly_on(team: Team, stage: int, algorithm: str, up: tuple[bool, bool]) -> None:
    """Finish ``stage`` by its deadline, then fly two more stages, with the left/right link
    up or (no beacon) down: stored state from hostile input is used in later stages."""
    p = team.protocol
    # Past the deadline: the harness's (1 s), or a longer one an authentic hostile StageStart
    # set; one of more than a minute is not waited for (the next stage supersedes it below).
    end, waited = team.transport.t + 2.0, True
    if p.st is not None and not p.committed and p.st.deadline > end:
        waited = p.st.deadline <= end + 60.0
        end = p.st.deadline + 1e-3 if waited else end
    team.transport.advance(end)
    if team.runner.done:  # an authentic Shutdown got through: nothing more to fly
        return
    if stage >= 0 and waited:
        assert p.committed, "the agent did not commit by the deadline"
    for k in (stage + 1, stage + 2):
        if team.runner.done:
            return
        team.stage_start(k, algorithm)
        mine = team.beacons_of(k)
        for peer, ok in zip((team.index - 1, team.index + 1), up):
            if ok:
                team.runner.handle("radio", team.signed(m.Beacon(
                    mission=MISSION, sender=peer, recipient=team.index, stage=k,
                    seq=next(team.seq), contingency=np.full((SPEC.lookahead, 1), float(POSITIONS[peer])))))
                if peer in mine:
                    team.runner.handle("radio", team.signed(m.Ack(
                        mission=MISSION, sender=peer, recipient=team.index, stage=k,
                        seq=next(team.seq), acked_seq=mine[peer])))
        team.transport.advance(team.transport.t + 2.0)
        assert p.committed and p.stage == k, f"stage {k} not committed by its deadline"


# --- the agent -----------------------------------------------------------------------------


@FUZZ
@given(phase=st.integers(0, 2), algorithm=st.sampled_from(ALGORITHMS),
       inputs=st.lists(st.tuples(st.sampled_from(["radio", "stage", "telemetry"]),
                                 st.binary(max_size=200)), min_size=1, max_size=20))
def test_agent_random_bytes_are_counted(phase: int, algorithm: str, inputs: list) -> None:
    team = make_agent()
    to_phase(team, phase, algorithm)
    before = total(team.runner.rejected)
    for channel, data in inputs:
        feed(team, channel, data)
    assert total(team.runner.rejected) == before + len(inputs)
    fly_on(team, 0 if phase else -1, algorithm, (True, True))


@st.composite
def _mutated_signed(draw: st.DrawFn) -> tuple[str, bytes]:
    msg = draw(hostile_message(AGENT_INBOUND_KINDS, recipient=1))
    assume(msg is not None)
    data = draw(mutate_bytes(m.encode(msg)))
    how = draw(st.sampled_from(["resign", "resign", "wrong_key", "as_is"]))
    if how != "as_is":
        try:  # re-signing makes the mutation pass the MAC: the body checks must catch it
            data = m.sign(data, KEY if how == "resign" else WRONG_KEY)
        except MessageError:
            pass
    channel = "stage" if msg.KIND in ("stage_start", "shutdown", "rejoin") else "radio"
    return draw(st.sampled_from([channel, channel, "radio", "stage"])), data


@FUZZ
@given(phase=st.integers(0, 2), algorithm=st.sampled_from(ALGORITHMS),
       inputs=st.lists(_mutated_signed(), min_size=1, max_size=12))
def test_agent_mutated_encodings_never_crash(phase: int, algorithm: str, inputs: list) -> None:
    team = make_agent()
    stage = to_phase(team, phase, algorithm)
    for channel, data in inputs:
        feed(team, channel, data)
    fly_on(team, max(stage, team.protocol.stage), algorithm, (True, False))


RADIO_NONSENSE = st.lists(
    hostile_message(frozenset(m.MESSAGE_KINDS) - {"stage_start", "shutdown"},
                    senders=(0, 1, 2, 3, -1), stages=(0, 1)),
    min_size=1, max_size=12)


@FUZZ
@given(phase=st.integers(0, 2), algorithm=st.sampled_from(ALGORITHMS),
       up=st.tuples(st.booleans(), st.booleans()), inputs=RADIO_NONSENSE)
def test_agent_authentic_nonsense_never_crashes(phase: int, algorithm: str,
                                                up: tuple[bool, bool], inputs: list) -> None:
    """Correctly signed radio messages with hostile contents, from neighbours and others,
    in every phase of a stage; then two more stages with some links down."""
    team = make_agent()
    stage = to_phase(team, phase, algorithm)
    for msg in inputs:
        if msg is not None:
            feed(team, "radio", m.encode(msg, KEY))
    fly_on(team, stage, algorithm, up)


# An xfail(strict) fuzzer must find its bug on every run (derandomize), and quickly (no
# shrinking: the reproducer below is already minimal).
@settings(FUZZ, max_examples=examples(80), derandomize=True, report_multiple_bugs=False,
          phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(algorithm=st.sampled_from(ALGORITHMS),
       inputs=st.lists(hostile_message(frozenset({"stage_start", "shutdown", "rejoin"}),
                                       senders=(-1, -1, 0, 2), recipient=1,
                                       stages=(0, 1, 2, 100, m.MAX_SEQ)),
                       min_size=1, max_size=6))
def test_agent_authentic_control_nonsense_never_crashes(algorithm: str, inputs: list) -> None:
    """Correctly signed control messages (as only the coordinator can send) with hostile
    values: huge stages, tiny or huge deadlines, rejoins with wrong shapes; the neighbours
    answer every stage start, so the rounds really run."""
    team = make_agent()
    for msg in inputs:
        if msg is None:
            continue
        feed(team, "stage", m.encode(msg, KEY))
        if isinstance(msg, m.StageStart) and msg.mission == MISSION and msg.sender == m.COORDINATOR:
            team.links_up(msg.stage)
        team.transport.advance(team.transport.t + 0.5)


# Concrete reproducers of what the fuzzers found. Fixed ones stay as regression tests: no
# exception, the refusal is counted, and the agent still commits by the deadline.

COUNTED = ("bad_", "cannot_plan", "inconsistent")


def refusals(team: Team) -> int:
    """Inputs the agent refused as inconsistent with its state (protocol or runner)."""
    p = sum(v for k, v in team.protocol.counters.items() if k.startswith(COUNTED))
    return p + sum(v for k, v in team.runner.rejected.items() if k.startswith(COUNTED))


def test_repro_stage_start_beyond_the_field() -> None:
    """Fixed: IndexError from LatticeSensor.window when the round started in a timer."""
    team = make_agent()
    team.stage_start(10_000)
    team.runner.handle("radio", team.signed(m.Beacon(  # left link up, right stays silent
        mission=MISSION, sender=0, recipient=1, stage=10_000, seq=1,
        contingency=np.full((SPEC.lookahead, 1), 2.0))))
    team.runner.handle("radio", team.signed(m.Ack(
        mission=MISSION, sender=0, recipient=1, stage=10_000, seq=2,
        acked_seq=team.beacons_of(10_000)[0])))
    team.transport.advance(0.5)  # probe time: the round starts and senses the field
    team.transport.advance(2.0)
    assert refusals(team) >= 1 and 10_000 in commits(team) and commits(team)[10_000].contingency


def test_repro_stage_start_at_max_seq() -> None:
    """Fixed: a stage whose successor cannot be numbered is refused and counted."""
    team = make_agent()
    team.runner.handle("stage", m.encode(m.StageStart(
        mission=MISSION, sender=m.COORDINATOR, stage=m.MAX_SEQ, deadline_s=0.0), KEY))
    team.transport.advance(1.0)
    assert team.runner.rejected["stage_out_of_range"] == 1


def test_repro_beacon_contingency_of_wrong_shape() -> None:
    """Fixed: a stored neighbour contingency of the wrong length made LatticeWorld.roll raise
    in a later stage's timer, once that link was down."""
    team = make_agent()
    team.stage_start(0)
    team.links_up(0)
    team.runner.handle("radio", team.signed(m.Beacon(
        mission=MISSION, sender=2, recipient=1, stage=1, seq=999,  # held for stage 1
        contingency=np.zeros((SPEC.lookahead + 1, 1)))))
    team.transport.advance(5.0)
    team.stage_start(1)
    team.runner.handle("radio", team.signed(m.Beacon(  # left link up, right stays silent
        mission=MISSION, sender=0, recipient=1, stage=1, seq=1000,
        contingency=np.full((SPEC.lookahead, 1), 2.0))))
    mine = team.beacons_of(1)
    team.runner.handle("radio", team.signed(m.Ack(
        mission=MISSION, sender=0, recipient=1, stage=1, seq=1001, acked_seq=mine[0])))
    team.transport.advance(10.0)  # probe time: right link down -> _segment -> roll -> raise
    assert refusals(team) >= 1 and set(commits(team)) == {0, 1}


def test_repro_rejoin_of_wrong_shape() -> None:
    """Fixed: a Rejoin contingency of the wrong length was stored as is and made
    LatticeWorld.roll raise when a later stage committed it."""
    team = make_agent()
    team.runner.handle("stage", team.signed(m.Rejoin(
        mission=MISSION, sender=m.COORDINATOR, recipient=1, stage=1,
        position=np.array([5.0]), contingency=np.zeros((SPEC.lookahead + 3, 1)))))
    team.stage_start(1)
    team.transport.advance(5.0)  # no neighbour answers: isolated, flies the contingency
    team.stage_start(2)
    team.transport.advance(10.0)
    assert refusals(team) >= 1 and {1, 2} <= set(commits(team))


# --- the netsim ----------------------------------------------------------------------------

N = 4


def _core(metric: str = "lateral", key: bytes | None = KEY) -> NetsimCore:
    core = NetsimCore(MISSION, LinkModel(N, 3.0, metric), None if key is None else one_key(m.Party.NETSIM, N, key=key))
    for i in range(N):
        assert core.on_telemetry(i, m.encode(m.Telemetry(
            mission=MISSION, sender=i, position=np.array([2.0 * i, 0.0])), key)) is not None
    return core


def _ok_radio(src: int, dst: int, stage: int = 0, seq: int = 0) -> bytes:
    return m.encode(m.Ack(mission=MISSION, sender=src, recipient=dst, stage=stage, seq=seq,
                          acked_seq=0), KEY)


@FUZZ
@given(metric=st.sampled_from(["lateral", "euclidean"]),
       inputs=st.lists(st.tuples(st.integers(-2, N + 1), st.one_of(
           st.binary(max_size=120),
           st.builds(lambda s, d: _ok_radio(s, d), st.integers(0, N - 1), st.integers(-3, N)),
           hostile_message(senders=(0, 1, 2, 3, 9), stages=(0, 1)).map(
               lambda x: b"" if x is None else m.encode(x, KEY)),
       ), st.floats(0.0, 100.0)), min_size=1, max_size=25))
def test_netsim_on_radio_never_raises_and_counts(metric: str, inputs: list) -> None:
    core = _core(metric)
    for tx, payload, t in inputs:
        sent = core.link.stats()["totals"]["sent"]
        before = total(core.refused())
        out = core.on_radio(tx, payload, t)
        routed = core.link.stats()["totals"]["sent"] - sent
        if out or routed:
            assert total(core.refused()) == before
            # the netsim only peeks: a body the agent will refuse may pass, a bad MAC may not
            assert m.verify(payload, KEY), "routed an unauthenticated message"
        else:  # refused: counted exactly once, and never delivered
            assert total(core.refused()) == before + 1
        for delay, dst in out:
            assert math.isfinite(delay) and delay >= 0 and 0 <= dst < N and dst != tx


@st.composite
def _telemetry(draw: st.DrawFn) -> tuple[int, bytes]:
    agent = draw(st.integers(0, N - 1))
    dim = draw(st.integers(1, 3))
    pos = draw(st.lists(st.one_of(st.floats(-10, 10), st.floats(allow_nan=False, allow_infinity=False)),
                        min_size=dim, max_size=dim))
    stage = draw(st.integers(0, 3) | st.integers(0, m.MAX_SEQ))
    sender = draw(st.sampled_from([agent, agent, (agent + 1) % N]))
    msg = m.Telemetry(mission=MISSION, sender=sender, stage=stage, position=np.array(pos))
    return draw(st.sampled_from([agent, agent, N + 3])), m.encode(msg, KEY)


@FUZZ
@given(metric=st.sampled_from(["lateral", "euclidean"]),
       telemetry=st.lists(_telemetry(), min_size=1, max_size=8),
       sends=st.lists(st.tuples(st.integers(0, N - 1), st.integers(0, N - 1), st.integers(0, 4)),
                      min_size=1, max_size=10))
def test_netsim_on_telemetry_then_routing_never_raises(metric: str, telemetry: list,
                                                       sends: list) -> None:
    """Authentic telemetry with hostile positions (other dimensions, huge values, wrong
    sender or key, huge stages), then routing: nothing raises, refusals are counted."""
    core = _core(metric)
    for tx, payload in telemetry:
        before = total(core.refused())
        if core.on_telemetry(tx, payload) is None:
            assert total(core.refused()) == before + 1
    for src, dst, stage in sends:
        if src != dst:
            core.on_radio(src, _ok_radio(src, dst, stage), float(stage))


def test_repro_euclidean_dimension_mismatch() -> None:
    """Fixed: two authentic telemetries of different dimensions made LinkModel.distance raise
    NetsimError out of on_radio (the relay's catch-all hid it as ``internal_error``)."""
    core = NetsimCore(MISSION, LinkModel(2, 3.0, "euclidean"), one_key(m.Party.NETSIM, 2))
    core.on_telemetry(0, m.encode(m.Telemetry(mission=MISSION, sender=0, position=np.array([0.0, 0.0])), KEY))
    before = total(core.refused())
    core.on_telemetry(1, m.encode(m.Telemetry(mission=MISSION, sender=1, position=np.array([1.0])), KEY))
    core.on_radio(0, _ok_radio(0, 1), 0.0)
    assert total(core.refused()) >= before + 1


_json_leaf = st.one_of(st.none(), st.booleans(), st.integers(-5, 10), st.floats(allow_nan=True),
                       st.text(max_size=8))
_fault_spec = st.one_of(
    st.dictionaries(st.sampled_from(["kind", "a", "b", "p", "groups", "agent", "delay_s",
                                     "jitter_s", "from_stage", "until_stage", "from_time",
                                     "until_time", "name", "bidirectional", "gap_s",
                                     "max_delay_s", "p_enter", "p_exit", "loss_good", "loss_bad",
                                     "bogus"]),
                    st.one_of(_json_leaf, st.sampled_from(["loss", "link_down", "partition",
                                                           "delay", "crash", "reorder",
                                                           "duplicate", "burst_loss"]),
                              st.lists(st.lists(st.integers(-1, 5), max_size=3), max_size=3)),
                    max_size=6),
    st.recursive(_json_leaf, lambda c: st.lists(c, max_size=3) | st.dictionaries(
        st.text(max_size=4), c, max_size=3), max_leaves=8))


@FUZZ
@given(commands=st.lists(st.tuples(
    st.sampled_from(["add", "add", "clear"]),
    st.one_of(_fault_spec.map(lambda d: json.dumps(d, allow_nan=True)), st.text(max_size=30)),
    st.sampled_from([KEY, KEY, WRONG_KEY, None]), st.sampled_from([MISSION, MISSION, "other"]),
), min_size=1, max_size=10))
def test_netsim_on_fault_never_raises_and_counts(commands: list) -> None:
    core = _core()
    for action, argument, key, mission in commands:
        payload = m.encode(m.FaultCommand(mission=mission, sender=m.COORDINATOR, action=action,
                                          argument=argument[:4096]), key)
        before = total(core.refused())
        err = core.on_fault(payload, 1.0)
        assert (err is None) == (total(core.refused()) == before)
        if key is not KEY or mission != MISSION:
            assert err is not None
        # routing still works after whatever was accepted
        core.on_radio(0, _ok_radio(0, 1), 2.0)


@FUZZ
@given(payloads=st.lists(st.one_of(
    st.binary(max_size=80),
    hostile_message(frozenset({"stage_start", "shutdown", "commit"}), senders=(-1, 0)).map(
        lambda x: b"" if x is None else m.encode(x, KEY))), min_size=1, max_size=10))
def test_netsim_on_stage_never_raises(payloads: list) -> None:
    core = _core()
    for i, payload in enumerate(payloads):
        core.on_stage(payload, float(i))
        core.on_radio(0, _ok_radio(0, 1), float(i))


# --- the coordinator -----------------------------------------------------------------------


def _clock() -> tuple[StageClock, FakeTransport]:
    world = LatticeTeam.of(SPEC, np.zeros((3 + SPEC.lookahead + 1, 40)), 0, np.array(POSITIONS), stages=3)
    clock = StageClock(mission=MISSION, stages=3, world=world, budget_s=1.0, grace_s=0.5,
                       keys=one_key(m.Party.COORDINATOR, world.n_vehicles))
    tr = FakeTransport(MISSION, Node.coordinator())
    clock.bind(tr)
    clock.start()
    return clock, tr


@FUZZ
@given(inputs=st.lists(st.tuples(
    st.sampled_from(["commit", "hello", "telemetry", "radio"]),
    st.one_of(st.binary(max_size=80),
              hostile_message(frozenset({"commit", "hello", "telemetry", "stage_start"}),
                              senders=(-1, 0, 1, 2, 3), stages=(0, 1)).map(
                  lambda x: b"" if x is None else m.encode(x, KEY)))),
    min_size=1, max_size=15))
def test_coordinator_handle_never_raises_and_counts(inputs: list) -> None:
    clock, tr = _clock()
    for channel, payload in inputs:
        before = total(clock.rejected)
        clock.handle(channel, payload)
        if not _decodes(payload):
            assert total(clock.rejected) == before + 1
    tr.advance(10.0)  # every stage ends by its deadline whatever was committed
    assert clock.done and len(clock.records) == 3
    assert np.isfinite(np.stack(clock.trajectory)).all()
