"""The protocol's layers: wire values of the link status, the rounds' declarations as the
link and reliability layers read them, and the stage phases of one agent."""

from __future__ import annotations

import numpy as np
import pytest

from agent.algorithms import ROUNDS
from agent.chain_rounds import BestPathsRound, ChainRound
from agent.leader_round import LeaderRound
from agent.links import LinkStatus
from agent.protocol import RELIABLE, AgentProtocol, Committed, Phase
from agent.sensor import LatticeSensor
from agent.world import LatticeWorld
from planners import LatticeSpec

pytestmark = pytest.mark.unit


def test_link_status_keeps_the_wire_values() -> None:
    assert [int(s) for s in (LinkStatus.NONE, LinkStatus.DOWN, LinkStatus.UP)] == [-1, 0, 1]


def test_reliable_kinds_are_the_protocols_and_every_rounds() -> None:
    assert RELIABLE == {"beacon", "restart", "contingency_update", "chain_forward", "chain_backward",
                        "leader_sweep", "leader_sums"}


def test_rounds_by_name_and_the_rules_of_an_unknown_algorithm() -> None:
    for name, cls in (("optimal", ChainRound), ("best-paths", BestPathsRound), ("best-leader", LeaderRound)):
        assert ROUNDS.round_class(name) is cls and ROUNDS.rules(name) is cls
    with pytest.raises(ValueError, match="unknown algorithm"):
        ROUNDS.round_class("nope")
    assert ROUNDS.rules("nope") is ChainRound


def test_which_end_opens_a_link() -> None:
    """The chain rounds: the left end; best leader: the end further from the middle."""
    assert [ChainRound.opener(left, 7) for left in range(6)] == [0, 1, 2, 3, 4, 5]
    assert [LeaderRound.opener(left, 7) for left in range(6)] == [0, 1, 2, 4, 5, 6]
    assert [LeaderRound.opener(left, 6) for left in range(5)] == [0, 1, 2, 4, 5]  # a tie: the left end


def test_link_confirming_kinds_by_direction() -> None:
    assert ROUNDS.confirms_link("chain_forward", +1) and not ROUNDS.confirms_link("chain_forward", -1)
    assert ROUNDS.confirms_link("leader_sweep", +1) and ROUNDS.confirms_link("leader_sweep", -1)
    assert not any(ROUNDS.confirms_link(k, d) for k in ("chain_backward", "leader_sums", "beacon") for d in (-1, 1))


def _protocol(index: int, n_agents: int, synced: bool = True) -> AgentProtocol:
    spec = LatticeSpec(lookahead=2, min_separation=1, max_separation=4)
    world = LatticeWorld(spec, LatticeSensor(np.zeros((8, 12)), 0, spec))
    return AgentProtocol(index=index, n_agents=n_agents, algorithm="optimal", world=world,
                         position=np.array([5.0]), mission="m", synced=synced)


def test_a_lone_agent_plans_and_commits_at_once() -> None:
    p = _protocol(0, 1)
    assert p.phase is Phase.IDLE and p.committed
    [c] = p.begin_stage(0, now=0.0, budget_s=1.0)
    assert p.phase is Phase.COMMITTED and isinstance(c, Committed) and not c.contingency
    assert (c.left_link, c.right_link) == (LinkStatus.NONE, LinkStatus.NONE)
    assert p.next_wake() is None


def test_a_restarted_agent_waits_for_rejoin_then_senses_its_link() -> None:
    p = _protocol(1, 2, synced=False)
    assert p.phase is Phase.UNSYNCED and not p.synced and p.committed
    assert p.begin_stage(0, 0.0, 1.0) == [] and p.counters["unsynced_stage_start"] == 1
    assert p.rejoin(3, np.array([5.0]), p.contingency)
    assert p.phase is Phase.IDLE and p.stage == 2
    assert p.begin_stage(3, 0.0, 1.0) == []  # the left end opens: wait for its beacon
    assert p.phase is Phase.SENSING and p.next_wake() == pytest.approx(0.25)
    [c] = p.tick(0.25)  # probe time: the link is down, and this agent alone flies its contingency
    assert p.phase is Phase.COMMITTED and c.contingency
    assert (c.left_link, c.right_link) == (LinkStatus.DOWN, LinkStatus.NONE)


def test_a_rejoined_agent_drops_what_is_left_of_the_stage_before() -> None:
    """Restarted and rejoined for stage 3, an agent still hears its neighbours' stage-2
    traffic: it is stale, not a crash."""
    from netsim.messages import ChainBackward

    spec = LatticeSpec(controls=(-1, 0, 1), lookahead=2, min_separation=1, max_separation=4)
    world = LatticeWorld(spec, LatticeSensor(np.zeros((8, 12)), 0, spec))
    p = AgentProtocol(index=1, n_agents=3, algorithm="optimal", world=world, position=np.array([5.0]),
                      mission="m", synced=False)
    assert p.rejoin(3, np.array([5.0]), np.full((2, 1), 5.0))
    late = ChainBackward(mission="m", sender=2, recipient=1, stage=2, seq=7, choice=0)
    assert [o for o in p.receive(late, 0.0) if isinstance(o, Committed)] == []
    assert p.counters["stale"] == 1
