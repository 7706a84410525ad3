"""NetsimCore across missions: a netsim started by hand serves one mission after another."""

from __future__ import annotations

import numpy as np
import pytest

from netsim import messages as m
from netsim.core import NetsimCore
from netsim.faults import FaultSchedule, fault_from_dict
from netsim.linkmodel import LinkModel

pytestmark = pytest.mark.unit

MISSION = "reuse"
KEYS = m.Keyring.from_secret(bytes(range(32)), m.Party.NETSIM, 3)


def _stage(stage: int, positions: list[float], run: int = 0) -> bytes:
    """The stage positions of coordinator run ``run`` (each mission's coordinator draws one)."""
    pos = np.asarray(positions, dtype=np.float64)[:, None]
    msg = m.StagePositions(mission=MISSION, sender=m.COORDINATOR, stage=stage, seq=run, positions=pos)
    return m.encode(msg, KEYS.coordinator_key())


def _ack(src: int, dst: int, stage: int, seq: int) -> bytes:
    return m.encode(m.Ack(mission=MISSION, sender=src, recipient=dst, stage=stage, seq=seq, acked_seq=0), KEYS.agent_key(src))


def _fly(core: NetsimCore, t0: float, spread: float, run: int = 0) -> None:
    """Three stages of coordinator run ``run``; in the last the team spreads so that 0 and 1
    are out of range."""
    for k in range(3):
        core.on_stage(_stage(k, [0.0, spread if k == 2 else 2.0, 4.0], run), t0 + k)
        for seq in range(4):
            core.on_radio(0, _ack(0, 1, k, seq), t0 + k + 0.1)
            core.on_radio(1, _ack(1, 2, k, seq), t0 + k + 0.2)
    core.on_radio(2, b"not a message", t0 + 2.5)


def _core() -> NetsimCore:
    schedule = FaultSchedule((fault_from_dict({"kind": "loss", "p": 0.5}, "fault[0]", 3),))
    return NetsimCore(MISSION, LinkModel(3, 3.0, "lateral", schedule, seed=7), KEYS)


def test_every_mission_reports_what_a_fresh_netsim_would() -> None:
    fresh = _core()
    _fly(fresh, 0.0, 9.0)
    reused = _core()
    for i in range(3):
        _fly(reused, 100.0 * (i + 1), 9.0, run=i)
        assert reused.stats() == fresh.stats()


def test_the_second_mission_does_not_route_with_the_first_ones_positions() -> None:
    core = _core()
    _fly(core, 0.0, 9.0)  # the first mission ends spread out
    core.on_stage(_stage(0, [0.0, 2.0, 4.0], run=1), 50.0)
    assert core.stats()["totals"]["dropped_range"] == 0
    core.on_radio(0, _ack(0, 1, 0, 0), 50.1)
    assert core.stats()["totals"]["dropped_range"] == 0


def test_a_first_stage_message_that_overtakes_its_start_waits_for_the_positions() -> None:
    # Agents that came up before the netsim: none of their positions reached it.
    core = NetsimCore(MISSION, LinkModel(3, 3.0, "lateral", None, seed=7), KEYS)
    assert core.on_radio(0, _ack(0, 1, 0, 0), 0.1) == []  # held, not dropped for range
    assert core.stats()["totals"]["dropped_range"] == 0
    core.on_stage(_stage(0, [0.0, 2.0, 4.0]), 0.2)
    assert [dst for _, dst, _ in core.take_released()] == [1]
    assert core.stats()["totals"]["dropped_range"] == 0


def _command(action: m.FaultAction, argument: str) -> bytes:
    cmd = m.FaultCommand(mission=MISSION, sender=m.COORDINATOR, action=action, argument=argument)
    return m.encode(cmd, KEYS.coordinator_key())


def test_the_command_log_says_what_each_live_command_met() -> None:
    """A clear says how many faults it ended (0: no fault of that name), every command the stage
    the radio had routed traffic of (a window from there on has already begun)."""
    core = NetsimCore(MISSION, LinkModel(3, 3.0, "lateral"), KEYS)
    core.on_fault(_command(m.FaultAction.ADD, '{"kind": "loss", "p": 0.5, "name": "lossy"}'), 0.0)
    _fly(core, 1.0, 2.0)  # stages 0..2
    core.on_fault(_command(m.FaultAction.CLEAR, "nosuchname"), 4.0)
    core.on_fault(_command(m.FaultAction.CLEAR, "lossy"), 4.1)
    core.on_fault(_command(m.FaultAction.CLEAR, "lossy"), 4.2)  # already ended
    log = core.stats()["commands"]
    assert [(c["action"], c["argument"], c.get("cleared"), c["routed_stage"]) for c in log] == [
        ("add", '{"kind": "loss", "p": 0.5, "name": "lossy"}', None, -1),
        ("clear", "nosuchname", 0, 2), ("clear", "lossy", 1, 2), ("clear", "lossy", 0, 2)]


def test_replayed_stage_positions_are_refused() -> None:
    """Stages go forward within a coordinator's run: its own stages again, and stage 0 of a run
    before, are replays (which would reset or rewind the radio); a new run's stage 0 starts a
    new mission."""
    core = _core()
    _fly(core, 0.0, 2.0, run=7)  # stages 0..2
    for replay in (_stage(0, [0.0, 2.0, 4.0], run=7), _stage(1, [0.0, 2.0, 4.0], run=7),
                   _stage(2, [0.0, 2.0, 4.0], run=7), _stage(3, [0.0, 2.0, 4.0], run=6)):
        assert core.on_stage(replay, 3.0) is None
    assert core.refused()["stale_stage"] == 4 and core.stage_clock == 2
    assert core.on_stage(_stage(3, [0.0, 2.0, 4.0], run=7), 3.0) is not None  # the next stage
    assert core.on_stage(_stage(0, [0.0, 2.0, 4.0], run=8), 10.0) is not None  # another mission
    assert core.stage_clock == 0
    assert core.on_stage(_stage(0, [0.0, 2.0, 4.0], run=7), 11.0) is None  # the mission before's
