"""Per-party keys against a team member: no agent signs as another, nor into another's inbox;
the netsim routes each transmission once."""

from __future__ import annotations

import numpy as np
import pytest
from _security_harness import MISSION, POSITIONS, SPEC, FakeTransport, _field, total

from agent.protocol import AgentProtocol
from agent.runner import AgentRunner
from agent.sensor import LatticeSensor
from agent.world import LatticeWorld
from coordinator.mission.stage_clock import StageClock
from netsim import messages as m
from netsim.core import MAX_TRANSMISSIONS_PER_STAGE, Inbound, NetsimCore
from netsim.linkmodel import LinkModel
from netsim.transport import Node
from scenario.world import LatticeTeam

pytestmark = pytest.mark.unit

SECRET = bytes(range(7, 39))
N = len(POSITIONS)


def _keys(party: m.Party, agent: int | None = None) -> m.Keyring:
    return m.Keyring.from_secret(SECRET, party, N, agent)


def _ack(sender: int, recipient: int, *, stage: int = 0, seq: int = 1, key: bytes) -> bytes:
    return m.encode(m.Ack(mission=MISSION, sender=sender, recipient=recipient, stage=stage, seq=seq, acked_seq=0),
                    key)


def _core() -> NetsimCore:
    core = NetsimCore(MISSION, LinkModel(N, 100.0, "lateral"), _keys(m.Party.NETSIM))
    where = np.array(POSITIONS, dtype=float)[:, None]
    core.on_stage(m.encode(m.StagePositions(mission=MISSION, sender=m.COORDINATOR, stage=0, positions=where),
                           _keys(m.Party.COORDINATOR).coordinator_key()), 0.0)
    return core


def test_an_agent_cannot_sign_as_another() -> None:
    """Agent 2 holds only its own keys: what it signs as agent 0 is refused by the netsim (on
    either agent's radio key) and by the coordinator (commits, hellos)."""
    two = _keys(m.Party.AGENT, 2)
    core = _core()
    assert core.on_radio(2, _ack(2, 1, key=two.agent_key(2)), 0.1)  # its own: routed
    assert core.on_radio(0, _ack(0, 1, seq=2, key=two.agent_key(2)), 0.1) == []  # on agent 0's key
    assert core.on_radio(2, _ack(0, 1, seq=3, key=two.agent_key(2)), 0.1) == []  # on its own, as agent 0
    assert core.refused() == {"mac": 1, "sender_mismatch": 1}
    assert core.stats()["refused_by_sender"] == {"0": 1}

    world = LatticeTeam.of(SPEC, np.zeros((3 + SPEC.lookahead + 1, 40)), 0, np.array(POSITIONS), stages=3)
    clock = StageClock(mission=MISSION, stages=3, world=world, budget_s=1.0, keys=_keys(m.Party.COORDINATOR))
    tr = FakeTransport(MISSION, Node.coordinator())
    clock.bind(tr)
    clock.start()
    plan = np.full((SPEC.lookahead, 1), float(POSITIONS[0]))
    commit = m.Commit(mission=MISSION, sender=0, recipient=m.COORDINATOR, stage=0, plan=plan, contingency=False)
    hello = m.Hello(mission=MISSION, sender=0, recipient=m.COORDINATOR, pid=99)
    clock.handle("commit", m.encode(commit, two.agent_key(2)))
    clock.handle("hello", m.encode(hello, two.agent_key(2)))
    assert clock.rejected == {"mac": 2} and 0 not in clock.current.plans and 0 not in clock.hellos
    clock.handle("commit", m.encode(commit, _keys(m.Party.AGENT, 0).agent_key(0)))  # agent 0's own
    assert 0 in clock.current.plans


def _agent(index: int) -> tuple[AgentRunner, FakeTransport]:
    world = LatticeWorld(SPEC, LatticeSensor(_field(), 0, SPEC))
    proto = AgentProtocol(index=index, n_agents=N, algorithm="optimal", world=world,
                          position=np.array([float(POSITIONS[index])]), mission=MISSION)
    runner = AgentRunner(proto, keys=_keys(m.Party.AGENT, index))
    tr = FakeTransport(MISSION, Node.agent(index))
    runner.bind(tr)
    return runner, tr


def test_an_agent_accepts_on_its_inbox_only_what_the_netsim_delivered_to_it() -> None:
    """Captured radio traffic put straight into an inbox (a wormhole), or re-signed by another
    agent with its own delivery key, is refused; the netsim's delivery is taken."""
    runner, _ = _agent(1)
    start = m.StageStart(mission=MISSION, sender=m.COORDINATOR, stage=0, deadline_s=1.0)
    runner.handle("stage", m.encode(start, _keys(m.Party.AGENT, 0).agent_key(0)))  # not the control key
    assert runner.rejected == {"mac": 1} and runner.protocol.stage < 0
    runner.handle("stage", m.encode(start, _keys(m.Party.COORDINATOR).control_key()))
    assert runner.protocol.stage == 0

    captured = _ack(0, 1, key=_keys(m.Party.AGENT, 0).agent_key(0))  # as agent 0 sent it
    runner.handle("radio", captured)
    runner.handle("radio", m.resign(captured, _keys(m.Party.AGENT, 2).delivery_key(2)))  # agent 2's forgery
    assert runner.rejected == {"mac": 3}
    core = _core()
    [(_, dst)] = core.on_radio(0, captured, 0.1)
    runner.handle("radio", core.delivery(captured, dst))
    assert runner.rejected == {"mac": 3} and total(runner.protocol.counters) > 0


def test_the_netsim_routes_each_transmission_once() -> None:
    """The same bytes again are a replay; the retransmission (its copy number one up) is new;
    a message of a stage long past is stale; a sender's transmissions in a stage are bounded."""
    zero = _keys(m.Party.AGENT, 0).agent_key(0)
    core = _core()
    first = m.Ack(mission=MISSION, sender=0, recipient=1, stage=0, seq=5, acked_seq=0)
    assert core.on_radio(0, m.encode(first, zero), 0.1)
    assert core.on_radio(0, m.encode(first, zero), 0.2) == []
    assert core.on_radio(0, m.encode(first.retransmission(), zero), 0.3)
    assert core.refused() == {"replay": 1}
    where = np.array(POSITIONS, dtype=float)[:, None]
    c_key = _keys(m.Party.COORDINATOR).coordinator_key()
    for k in (1, 2, 3):
        core.on_stage(m.encode(m.StagePositions(mission=MISSION, sender=m.COORDINATOR, stage=k, positions=where),
                               c_key), float(k))
    assert core.on_radio(0, _ack(0, 1, stage=0, seq=6, key=zero), 3.1) == []  # three stages ago
    assert core.refused()["stale"] == 1
    routed = sum(bool(core.on_radio(0, _ack(0, 1, stage=3, seq=s, key=zero), 3.2))
                 for s in range(MAX_TRANSMISSIONS_PER_STAGE + 3))
    assert routed == MAX_TRANSMISSIONS_PER_STAGE and core.refused()["flood"] == 3
    assert core.on_radio(1, _ack(1, 0, stage=3, seq=0, key=_keys(m.Party.AGENT, 1).agent_key(1)), 3.3)  # others route


def test_forged_bytes_are_refused_before_any_decoding() -> None:
    """What the netsim screens: the MAC under the key the key expression names, and nothing of
    the bytes is parsed first (garbage and a valid encoding under another key fare alike)."""
    core = _core()
    ack = _ack(0, 1, key=_keys(m.Party.AGENT, 1).agent_key(1))
    for payload in (b"\x93garbage", b"", ack):
        assert core.screen(Inbound.RADIO, 0, payload) == "mac"
    assert core.screen(Inbound.RADIO, 9, ack) == "sender_mismatch"
    assert core.screen(Inbound.RADIO, 1, ack) is None
    assert core.screen(Inbound.STAGE, None, ack) == "mac"  # stage positions: the coordinator's key
