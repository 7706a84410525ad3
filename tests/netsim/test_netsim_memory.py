"""The in-memory discrete-event network."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from _scale import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from netsim import messages as m
from netsim.errors import TransportError
from netsim.faults import Delay, Duplicate, FaultSchedule, LinkDown, Loss, Reorder, Window
from netsim.linkmodel import LinkModel
from netsim.memory import MemoryNetwork
from netsim.transport import Node, Transport

pytestmark = pytest.mark.memory

MISSION = "mem"
LAT = 1e-4


_SEQ = itertools.count()


def ack(src, dst, stage=0, seq=None, key=None):
    """An Ack from ``src`` to ``dst``: a new transmission (sequence number) unless ``seq`` is
    given (the netsim routes each transmission once)."""
    seq = next(_SEQ) if seq is None else seq
    return m.encode(m.Ack(mission=MISSION, sender=src, recipient=dst, stage=stage, seq=seq,
                          acked_seq=seq), key)


def telemetry(i, x, key=None):
    return m.encode(m.Telemetry(mission=MISSION, sender=i, position=[float(x), 0.0]), key)


class Team:
    """N agents and a coordinator on one network, recording every delivery."""

    def __init__(self, positions, comm_range=1.5, faults=(), seed=0, keys=None, link=None):
        self.net = MemoryNetwork(MISSION, len(positions), comm_range, "lateral",
                                 FaultSchedule(tuple(faults)), seed, LAT, keys, link)
        self.log: list[tuple[float, str, int, str, bytes]] = []
        self.peers: list[tuple[str, str, int, bool]] = []
        self.agents = [self.net.attach(Node.agent(i), self._h("agent", i), self._p(f"a{i}"))
                       for i in range(len(positions))]
        self.coord = self.net.attach(Node.coordinator(), self._h("coordinator", 0),
                                     self._p("c"))
        for i, x in enumerate(positions):
            self.agents[i].publish("telemetry", telemetry(i, x, keys and keys.agent_key(i)))
        self.net.run_until_idle()

    def start(self, stage=0, deadline_s=1.0, key=None):
        """What the coordinator does to start a stage: the netsim's clock (every position),
        then the StageStart to the agents."""
        n = self.net.link.n_agents
        where = np.array([self.net.link.position(i, stage) for i in range(n)], dtype=float)
        self.coord.publish("clock", m.encode(m.StagePositions(mission=MISSION, sender=m.COORDINATOR,
                                                              stage=stage, positions=where), key))
        self.coord.publish("stage", m.encode(m.StageStart(mission=MISSION, sender=m.COORDINATOR,
                                                          stage=stage, deadline_s=deadline_s), key))

    def _h(self, role, i):
        return lambda ch, p: self.log.append((self.net.now(), role, i, ch, p))

    def _p(self, who):
        return lambda role, i, alive: self.peers.append((who, role, i, alive))

    def radio(self):
        return [(i, m.decode(p)) for _, role, i, ch, p in self.log if ch == "radio"]


def test_transports_implement_the_seam():
    t = Team([0, 1])
    assert isinstance(t.agents[0], Transport) and isinstance(t.coord, Transport)


def test_range_drops_counted_exactly():
    t = Team([0, 1, 2, 5], comm_range=1.5)
    for a in range(4):
        for b in range(4):
            if a != b:
                t.agents[a].send_radio(b, ack(a, b))
    t.net.run_until_idle()
    got = sorted((i, msg.sender) for i, msg in t.radio())
    assert got == [(0, 1), (1, 0), (1, 2), (2, 1)]
    s = t.net.stats()
    assert s["totals"]["sent"] == 12 and s["totals"]["delivered"] == 4
    assert s["totals"]["dropped_range"] == 8 and s["totals"]["dropped_fault"] == 0
    assert s["per_link"]["0->2"]["dropped_range"] == 1 and s["per_link"]["0->1"]["delivered"] == 1
    assert s["per_stage"]["0"]["sent"] == 12
    assert s["positions"]["3"] == [5.0, 0.0]
    json.dumps(s)


def test_latency_and_fault_delays_in_virtual_time():
    t = Team([0, 1, 2], comm_range=10, faults=[Delay(delay_s=0.05, a=0, b=1)])
    t0 = t.net.now()
    t.agents[0].send_radio(1, ack(0, 1))
    t.agents[0].send_radio(2, ack(0, 2))
    t.net.run_until_idle()
    arrivals = {i: when for when, _, i, ch, _ in t.log if ch == "radio"}
    assert arrivals[2] == pytest.approx(t0 + 2 * LAT)
    assert arrivals[1] == pytest.approx(t0 + 2 * LAT + 0.05)
    assert t.net.stats()["totals"]["delayed"] == 1


def test_reorder_lets_later_messages_overtake():
    t = Team([0, 1], comm_range=10, faults=[Reorder(p=0.5, max_delay_s=0.01)], seed=4)
    for k in range(200):
        t.agents[0].send_radio(1, ack(0, 1, seq=k))
        t.net.run_until(t.net.now() + 1e-4)
    t.net.run_until_idle()
    seqs = [msg.seq for _, msg in t.radio()]
    assert sorted(seqs) == list(range(200)) and seqs != sorted(seqs)


class RecordingLink(LinkModel):
    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.verdicts = []

    def route(self, *a, **kw):
        v = super().route(*a, **kw)
        self.verdicts.append(v)
        return v


def test_loss_and_duplication_counts_equal_link_model_decisions():
    faults = FaultSchedule((Loss(p=0.3), Duplicate(p=0.2, gap_s=1e-3)))
    link = RecordingLink(3, 10.0, "lateral", faults, seed=5)
    t = Team([0, 1, 2], link=link)
    for k in range(3000):
        src = k % 3
        t.agents[src].send_radio((src + 1) % 3, ack(src, (src + 1) % 3, seq=k))
    t.net.run_until_idle()
    arrivals = len(t.radio())
    assert arrivals == sum(len(v.delays) for v in link.verdicts)
    s = t.net.stats()["totals"]
    assert s["duplicated"] == sum(v.duplicated for v in link.verdicts) > 300
    assert s["dropped_loss"] == sum(v.reason == "loss" for v in link.verdicts) > 600
    assert s["delivered"] + s["duplicated"] == arrivals


def _random_mission(seed, faults):
    """A few stages of chatter with stage starts, telemetry and random sends."""
    rng = np.random.default_rng(seed)
    t = Team(list(rng.uniform(0, 4, 5)), comm_range=2.0, faults=faults, seed=seed)
    for stage in range(6):
        t.start(stage)
        for k in range(20):
            a, b = rng.choice(5, 2, replace=False)
            t.agents[a].send_radio(int(b), ack(int(a), int(b), stage, k))
        t.net.run_until(t.net.now() + 0.01)
        for i in range(5):
            t.agents[i].publish("telemetry", telemetry(i, rng.uniform(0, 4)))
    t.net.run_until_idle()
    return [(when, role, i, ch, p) for when, role, i, ch, p in t.log], t.net.stats()


def test_determinism():
    faults = [Loss(p=0.2), Duplicate(p=0.1), Reorder(p=0.3, max_delay_s=0.005),
              LinkDown(a=0, b=1, window=Window(from_stage=2, until_stage=4)),
              Delay(delay_s=0.001, jitter_s=0.001, window=Window(from_time=0.02))]
    log1, s1 = _random_mission(3, faults)
    log2, s2 = _random_mission(3, faults)
    assert log1 == log2 and s1 == s2
    assert s1["totals"]["dropped_fault"] > 0 and s1["applied"]
    log3, _ = _random_mission(4, faults)
    assert log3 != log1


def test_control_channels_and_roles():
    t = Team([0, 1])
    t.log.clear()
    t.start(1, deadline_s=2.0)
    t.agents[1].publish("commit", m.encode(m.Commit(mission=MISSION, sender=1, stage=1,
                                                    plan=[[1.0, 0.0]], contingency=False)))
    t.agents[0].publish("hello", m.encode(m.Hello(mission=MISSION, sender=0, pid=1)))
    t.net.run_until_idle()
    seen = sorted((role, i, ch) for _, role, i, ch, _ in t.log)
    assert seen == [("agent", 0, "stage"), ("agent", 1, "stage"), ("coordinator", 0, "commit"),
                    ("coordinator", 0, "hello")]
    with pytest.raises(TransportError, match="cannot publish"):
        t.agents[0].publish("stage", b"")
    with pytest.raises(TransportError, match="no radio"):
        t.coord.send_radio(0, ack(0, 1))
    with pytest.raises(TransportError, match="does not match"):
        t.agents[0].send_radio(1, ack(1, 0))  # forged sender
    with pytest.raises(TransportError, match="does not match"):
        t.agents[0].send_radio(1, ack(0, 0))  # recipient differs from dst
    with pytest.raises(TransportError, match="invalid payload"):
        t.agents[0].send_radio(1, b"junk")
    with pytest.raises(TransportError):
        t.net.attach(Node.agent(0), lambda c, p: None)
    with pytest.raises(TransportError):
        t.net.attach(Node.agent(7), lambda c, p: None)


def test_broadcast_goes_to_everyone_in_range():
    t = Team([0, 1, 2, 9], comm_range=1.0)
    t.agents[1].send_radio(m.BROADCAST, ack(1, m.BROADCAST))
    t.net.run_until_idle()
    assert sorted(i for i, _ in t.radio()) == [0, 2]
    assert t.net.stats()["totals"]["sent"] == 3


def test_liveliness_timers_and_close():
    t = Team([0, 1])
    assert ("a0", "agent", 1, True) in t.peers and ("a1", "agent", 0, True) in t.peers
    assert ("a0", "netsim", 0, True) in t.peers and ("a0", "coordinator", 0, True) in t.peers
    fired = []
    t.agents[0].call_later(0.5, lambda: fired.append(("a", t.net.now())))
    h = t.agents[0].call_later(0.2, lambda: fired.append(("cancelled", 0)))
    t.agents[1].call_later(0.3, lambda: fired.append(("closed", 0)))
    h.cancel()
    t.agents[1].close()
    t.agents[0].send_radio(1, ack(0, 1))
    start = t.net.now()
    t.net.run_until_idle()
    assert fired == [("a", pytest.approx(start + 0.5))]
    assert ("a0", "agent", 1, False) in t.peers and t.net.undeliverable == 1
    with pytest.raises(TransportError, match="closed"):
        t.agents[1].publish("telemetry", telemetry(1, 0))
    t.net.call_later(0.1, lambda: t.net.call_later(0.1, lambda: None))
    assert t.net.run_until(t.net.now() + 0.15) == 1 and t.net.pending == 1
    with pytest.raises(TransportError, match="not idle"):
        def rearm():
            t.net.call_later(1.0, rearm)
        rearm()
        t.net.run_until_idle(max_events=50)


def test_netsim_rejections_and_authentication():
    keys = m.Keyring.from_secret(b"k" * 32, m.Party.NETSIM, 2)
    t = Team([0, 1], comm_range=10, keys=keys)
    t.agents[0].send_radio(1, ack(0, 1))  # unsigned: refused by the netsim
    t.agents[0].send_radio(1, ack(0, 1, key=keys.agent_key(0)))  # signed by agent 0: delivered
    t.net.run_until_idle()
    [(dst, delivered)] = t.radio()
    assert dst == 1 and delivered.sender == 0
    # Re-signed for its recipient: what agent 1 verifies, and no longer agent 0's MAC.
    [payload] = [p for _, _, _, ch, p in t.log if ch == "radio"]
    agent1 = m.Keyring.from_secret(b"k" * 32, m.Party.AGENT, 2, 1)
    assert m.verify(payload, agent1.delivery_key(1)) and not m.verify(payload, keys.agent_key(0))
    core = t.net.core
    assert core.on_radio(0, b"\x93garbage", 0.0) == []  # refused before decoding
    assert core.on_radio(1, ack(0, 1, key=keys.agent_key(0)), 0.0) == []  # on agent 1's key: not its MAC
    assert core.on_radio(1, ack(1, 0, key=keys.agent_key(0)), 0.0) == []  # agent 0 signing as agent 1
    other = m.encode(m.Ack(mission="other", sender=0, recipient=1, acked_seq=0), keys.agent_key(0))
    assert core.on_radio(0, other, 0.0) == []
    t.agents[0].publish("telemetry", telemetry(0, 7.0))  # unsigned: position unchanged
    t.net.run_until_idle()
    s = t.net.stats()
    assert s["rejected"] == {"mac": 5, "mission": 1}
    assert s["refused_by_sender"] == {"0": 3, "1": 2}
    assert s["authenticated"] and s["positions"]["0"] == [0.0, 0.0]


def test_live_fault_commands():
    t = Team([0, 1], comm_range=10)
    add = m.FaultCommand(mission=MISSION, sender=m.COORDINATOR, action="add",
                         argument=json.dumps({"kind": "link_down", "a": 0, "b": 1, "name": "x"}))
    t.coord.publish("fault", m.encode(add))
    t.net.run_until_idle()
    t.agents[0].send_radio(1, ack(0, 1))
    t.net.run_until_idle()
    assert t.radio() == []
    bad = m.FaultCommand(mission=MISSION, sender=m.COORDINATOR, action="add",
                         argument='{"kind": "loss", "p": 3}')
    t.coord.publish("fault", m.encode(bad))
    t.coord.publish("fault", m.encode(m.FaultCommand(mission=MISSION, sender=m.COORDINATOR,
                                                     action="clear", argument="x")))
    t.net.run_until_idle()
    t.agents[0].send_radio(1, ack(0, 1))
    t.net.run_until_idle()
    assert len(t.radio()) == 1
    s = t.net.stats()
    assert [e["event"] for e in s["applied"]] == ["start", "end"]
    assert s["rejected"] == {"fault_command": 1} and "probability" in s["commands"][1]["error"]


def test_mission_clock_starts_at_first_stage_start():
    t = Team([0, 1], comm_range=10, faults=[LinkDown(a=0, b=1, window=Window(until_time=0.5))])
    t.net.run_until(3.0)  # before the mission starts, mission time stays 0: the fault holds
    t.agents[0].send_radio(1, ack(0, 1))
    t.net.run_until_idle()
    assert t.radio() == []
    t.start(0)
    t.net.run_until(t.net.now() + 0.6)
    t.agents[0].send_radio(1, ack(0, 1))
    t.net.run_until_idle()
    assert len(t.radio()) == 1


def test_chain_round_trips_every_stage():
    """A chain round trip per stage (2 (N-1) radio messages) plus stage control, N = 7: every
    message delivered, each link once each way a stage. (How fast: ``make bench``, section
    transport.)"""
    n, stages = 7, 100
    t = Team(list(range(n)), comm_range=1.0)
    agents, coord = t.agents, t.coord
    msgs = [[[ack(a, b, 0, k) for b in range(n)] for a in range(n)] for k in range(stages)]
    stage = [0]

    def on_agent(i):
        def h(ch, p):
            if ch == "stage":
                if i == 0:
                    agents[0].send_radio(1, msgs[stage[0]][0][1])
            else:
                src = m.peek_header(p).sender
                if src == i - 1 and i < n - 1:
                    agents[i].send_radio(i + 1, msgs[stage[0]][i][i + 1])
                elif (src == i - 1 and i == n - 1) or (src == i + 1 and i > 0):
                    agents[i].send_radio(i - 1, msgs[stage[0]][i][i - 1])
        return h

    for i, a in enumerate(agents):
        a._handler = on_agent(i)
    stage_msgs = [m.encode(m.StageStart(mission=MISSION, sender=m.COORDINATOR, stage=k,
                                        deadline_s=1.0)) for k in range(stages)]
    for k in range(stages):
        stage[0] = k
        before = t.net.stats()["totals"]["delivered"]
        coord.publish("stage", stage_msgs[k])
        t.net.run_until_idle()
        assert t.net.stats()["totals"]["delivered"] - before == 2 * (n - 1), k
    s = t.net.stats()
    assert s["totals"]["sent"] == s["totals"]["delivered"] == stages * 2 * (n - 1)
    # the chain: out along 0 -> 1 -> ... -> N-1 and back, once per stage, on every link
    assert {k: v["delivered"] for k, v in s["per_link"].items()} == {
        **{f"{i}->{i + 1}": stages for i in range(n - 1)}, **{f"{i + 1}->{i}": stages for i in range(n - 1)}}


_link = st.one_of(st.just({}), st.tuples(st.integers(0, 3), st.integers(0, 3)).filter(
    lambda ab: ab[0] != ab[1]).map(lambda ab: {"a": ab[0], "b": ab[1]}))
_window = st.fixed_dictionaries({}, optional={"from_stage": st.integers(0, 3),
                                              "until_time": st.floats(0.001, 0.05)})
_fault = st.one_of(
    st.builds(lambda l, w, p: {"kind": "loss", "p": p, **l, **w}, _link, _window,
              st.floats(0, 1)),
    st.builds(lambda l, w, p: {"kind": "duplicate", "p": p, "gap_s": 1e-4, **l, **w}, _link,
              _window, st.floats(0, 1)),
    st.builds(lambda l, w, d: {"kind": "delay", "delay_s": d, "jitter_s": d, **l, **w}, _link,
              _window, st.floats(0, 0.01)),
    st.builds(lambda l, w, p: {"kind": "reorder", "p": p, "max_delay_s": 0.01, **l, **w},
              _link, _window, st.floats(0, 1)),
    st.builds(lambda w, p: {"kind": "burst_loss", "p_enter": p, "p_exit": 0.5, **w}, _window,
              st.floats(0, 1)),
    st.builds(lambda w: {"kind": "partition", "groups": [[0, 1]], **w}, _window),
    st.builds(lambda w, a: {"kind": "crash", "agent": a, **w}, _window, st.integers(0, 3)),
)


@settings(max_examples=examples(40), deadline=None)
@given(st.lists(_fault, max_size=5), st.integers(0, 2**31),
       st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3), st.integers(0, 5)),
                min_size=1, max_size=80))
def test_reported_counts_equal_link_model_decisions_under_random_faults(faults, seed, sends):
    schedule = FaultSchedule.from_toml_dict({"fault": faults}, n_agents=4)
    link = RecordingLink(4, 2.0, "lateral", schedule, seed=seed)
    t = Team([0, 1, 2, 3.5], link=link)
    t.start(0)
    t.net.run_until_idle()
    for k, (a, b, stage) in enumerate(sends):
        if a != b:
            t.agents[a].send_radio(b, ack(a, b, stage, k))
            t.net.run_until(t.net.now() + 1e-3)
    t.net.run_until_idle()
    v = link.verdicts
    s = t.net.stats()
    tot = s["totals"]
    assert len(t.radio()) == sum(len(x.delays) for x in v) == tot["delivered"] + tot["duplicated"]
    assert tot["dropped_range"] == sum(x.reason == "range" for x in v)
    assert tot["dropped_fault"] == sum(x.reason in ("fault", "loss") for x in v)
    assert tot["delayed"] == sum(x.delayed for x in v)
    effects = sum(f["dropped"] for f in s["faults"])
    assert effects == tot["dropped_fault"]
    json.dumps(s)


def _core(n: int = 2, comm_range: float = 2.0):
    from netsim.core import NetsimCore
    return NetsimCore(MISSION, LinkModel(n, comm_range, "lateral"))


def _at(i: int, x: float, stage: int) -> bytes:
    return m.encode(m.Telemetry(mission=MISSION, sender=i, stage=stage, position=[float(x)]))


def _start(core, stage: int, **moved: float) -> bytes:
    """The coordinator's StagePositions for ``stage``: the positions the netsim knows for it
    (latest at or before), except agents ``a<i>=x`` moved to ``x``."""
    n = core.link.n_agents
    where = [list(core.link.position(i, stage)) for i in range(n)]
    for name, x in moved.items():
        where[int(name[1:])] = [x]
    return m.encode(m.StagePositions(mission=MISSION, sender=m.COORDINATOR, stage=stage,
                                     positions=np.array(where, dtype=float)))


def test_a_next_stage_message_waits_for_the_positions_of_its_stage():
    """An early link probe (stage k+1, sent on committing k) is routed with the stage-(k+1)
    positions: held until both ends' telemetry for k+1 is in, then judged by it."""
    core = _core()
    core.on_telemetry(0, _at(0, 0.0, 0), 0.0)
    core.on_telemetry(1, _at(1, 1.0, 0), 0.0)
    core.on_stage(_start(core, 0), 0.0)
    assert core.on_radio(0, ack(0, 1, stage=0), 0.1) == [(0.0, 1)]  # its stage: at once
    core.on_telemetry(0, _at(0, 0.0, 1), 0.2)  # agent 0 committed stage 0, agent 1 not yet
    assert core.on_radio(0, ack(0, 1, stage=1, seq=1), 0.3) == []  # held: 1's stage-1 place unknown
    assert core.on_radio(0, ack(0, 1, stage=3, seq=2), 0.3) == [(0.0, 1)]  # no agent's: at once
    assert core.take_released() == []
    core.on_telemetry(1, _at(1, 5.0, 1), 0.4)  # now out of range in stage 1
    assert core.take_released() == []  # routed, and dropped for range
    s = core.stats()
    assert s["per_stage"]["1"]["dropped_range"] == 1 and s["per_stage"]["1"]["sent"] == 1
    assert s["kinds"]["per_stage"]["1"] == {"ack": 1}
    # In range: released, in the order sent, once the late end's telemetry arrives.
    core.on_telemetry(0, _at(0, 5.0, 2), 0.5)
    core.on_stage(_start(core, 1), 0.6)
    held = [ack(0, 1, stage=2, seq=3), ack(0, 1, stage=2, seq=4)]
    assert [core.on_radio(0, p, 0.7) for p in held] == [[], []]
    core.on_telemetry(1, _at(1, 6.0, 2), 0.8)
    assert core.take_released() == [(0.0, 1, held[0]), (0.0, 1, held[1])]


def test_a_probe_waits_even_when_the_netsim_has_not_seen_its_stage_start():
    """The netsim's StageStart can come after the agents' (another link into the router):
    agents then run stage 1 and probe stage 2 while the netsim's clock still says 0. The
    probe is judged by the stage-2 positions all the same, not by the stage-1 ones."""
    core = _core()
    for i in (0, 1):
        core.on_telemetry(i, _at(i, float(i), 0), 0.0)
    core.on_stage(_start(core, 0), 0.0)
    for i in (0, 1):
        core.on_telemetry(i, _at(i, float(i), 1), 0.1)  # both committed stage 0
    # StageStart 1 reaches the agents, not yet the netsim; agent 1 commits stage 1 at 1.0 and
    # probes stage 2 before its telemetry (which comes next on its link).
    p = ack(1, 0, stage=2, seq=1)
    assert core.on_radio(1, p, 0.2) == []
    core.on_telemetry(1, _at(1, 1.0, 2), 0.3)
    assert core.take_released() == []  # agent 0's stage-2 place is still unknown
    core.on_telemetry(0, _at(0, 4.0, 2), 0.4)  # 3 apart in stage 2: out of range (2.0)
    assert core.take_released() == []
    s = core.stats()
    # Judged by stage-1 positions (0 and 1) it would have been delivered.
    assert s["per_stage"]["2"]["dropped_range"] == 1 and s["per_stage"]["2"]["sent"] == 1


def _one_held_probe():
    """Agents 0 and 1 at 0 and 1 in stage 0; agent 0 has committed (at 0 in stage 1), agent
    1 not yet; agent 0's stage-1 probe to agent 1 is held. Returns (core, probe)."""
    core = _core()
    for i in (0, 1):
        core.on_telemetry(i, _at(i, float(i), 0), 0.0)
    core.on_stage(_start(core, 0), 0.0)
    core.on_telemetry(0, _at(0, 0.0, 1), 0.1)
    p = ack(0, 1, stage=1, seq=1)
    assert core.on_radio(0, p, 0.2) == []  # held: agent 1's stage-1 place unknown
    return core, p


def test_the_stage_start_says_where_everyone_is():
    """The router hands the netsim samples of different links in no causal order: a UAV's
    telemetry can come after the stage start its commit triggered. The coordinator's
    StagePositions says where every UAV is, so the stage's messages are judged by that."""
    core, p = _one_held_probe()
    core.on_stage(_start(core, 1, a1=3.0), 0.3)  # agent 1 moved to 3.0; its telemetry is late
    assert core.take_released() == []  # 3 apart: out of range (2.0), not judged by 1.0
    assert core.on_radio(1, ack(1, 0, stage=1, seq=2), 0.4) == []  # dropped too
    core.on_telemetry(1, _at(1, 3.0, 1), 0.5)  # the late telemetry changes nothing
    s = core.stats()
    assert s["per_stage"]["1"]["dropped_range"] == 2 and s["per_stage"]["1"]["sent"] == 2
    assert s["rejected"] == {}
    # Stage positions that do not fit the team are refused, and change nothing.
    bad = [m.encode(m.StagePositions(mission=MISSION, sender=m.COORDINATOR, stage=2,
                                     positions=np.zeros((3, 1)))),
           m.encode(m.StagePositions(mission=MISSION, sender=m.COORDINATOR, stage=2,
                                     positions=np.zeros((2, 2)))),
           m.encode(m.StagePositions(mission=MISSION, sender=0, stage=2, positions=np.zeros((2, 1)))),
           _at(0, 0.0, 2)]
    for payload in bad:
        assert core.on_stage(payload, 0.6) is None
    assert core.stats()["rejected"] == {"stage_positions": 4}
    assert core.stage_clock == 1


def test_held_messages_go_at_the_start_of_their_stage():
    """A neighbour that never reports its next position (it crashed, or is late) does not
    keep a message forever: the stage's start routes it with the positions known."""
    core, p = _one_held_probe()
    core.on_stage(_start(core, 1), 0.3)
    assert core.take_released() == [(0.0, 1, p)]  # agent 1 still at 1.0: in range


def test_the_memory_network_delivers_held_messages():
    t = Team([0, 1], comm_range=10)
    core = t.net.core
    core.on_stage(_start(core, 0), 0.0)
    t.agents[0].publish("telemetry", m.encode(m.Telemetry(mission=MISSION, sender=0, stage=1,
                                                          position=[0.0, 0.0])))
    t.net.run_until_idle()
    t.agents[0].send_radio(1, ack(0, 1, stage=1))
    t.net.run_until_idle()
    assert t.radio() == []
    t.agents[1].publish("telemetry", m.encode(m.Telemetry(mission=MISSION, sender=1, stage=1,
                                                          position=[1.0, 0.0])))
    t.net.run_until_idle()
    assert len(t.radio()) == 1


def _commit(i: int, stage: int, plan: list[float], sender: int | None = None, key: bytes | None = None) -> bytes:
    return m.encode(m.Commit(mission=MISSION, sender=i if sender is None else sender, recipient=m.COORDINATOR,
                             stage=stage, plan=np.array(plan, dtype=float)[:, None], contingency=False), key)


def test_a_commit_tells_the_netsim_where_its_uav_will_be():
    """An agent's commit of stage k is its telemetry for k+1 (row 0 of the plan): it releases
    the held early probes, which are then judged by the new positions."""
    core, p = _one_held_probe()
    assert core.on_commit(1, _commit(1, 0, [4.0, 5.0]), 0.3) is not None  # 4 apart: out of range
    assert core.take_released() == []
    assert list(core.link.position(1, 1)) == [4.0] and core.link.latest_stage(1) == 1
    s = core.stats()
    assert s["per_stage"]["1"]["dropped_range"] == 1 and s["rejected"] == {}
    core, p = _one_held_probe()
    core.on_commit(1, _commit(1, 0, [2.0, 3.0]), 0.3)  # 2 apart: in range (2.0 is the range)
    assert core.take_released() == [(0.0, 1, p)]


def test_commits_that_do_not_fit_are_refused_and_change_nothing():
    core, p = _one_held_probe()
    bad = {"commit": [_commit(1, 0, [1.0], sender=0),  # on agent 1's key, signed as agent 0
                      _at(1, 1.0, 1)],  # not a commit
           "commit_dimension": [m.encode(m.Commit(mission=MISSION, sender=1, recipient=m.COORDINATOR, stage=0,
                                                  plan=np.zeros((2, 2)), contingency=False))]}
    for payload in bad["commit"] + bad["commit_dimension"]:
        assert core.on_commit(1, payload, 0.3) is None
    assert core.on_commit(5, _commit(5, 0, [1.0]), 0.3) is None  # no agent 5 in a team of 2
    assert core.stats()["rejected"] == {"commit": 3, "commit_dimension": 1}
    assert core.take_released() == [] and core.link.latest_stage(1) == 0


def test_the_memory_network_reads_positions_from_commits():
    """On the memory network as in the relay: a commit reaches the coordinator and tells the
    netsim the UAV's next position."""
    t = Team([0, 1], comm_range=10)
    t.start(0)
    t.net.run_until_idle()
    t.agents[0].publish("commit", m.encode(m.Commit(mission=MISSION, sender=0, recipient=m.COORDINATOR, stage=0,
                                                    plan=np.array([[3.0, 0.0], [4.0, 0.0]]), contingency=False)))
    t.net.run_until_idle()
    core = t.net.core
    assert core.link.latest_stage(0) == 1 and list(core.link.position(0, 1)) == [3.0, 0.0]
    assert core.link.latest_stage(1) == 0
    assert [ch for _, role, _, ch, _ in t.log if role == "coordinator"] == ["commit"]
