"""When a stage ends: once every agent has committed or is known gone, else at its deadline.

The stage clock runs against a fake transport (a manual clock, timers in a list), so each test
says exactly which liveliness events and commits arrive; the memory test flies a whole mission
with a crashed agent on the in-memory network and reads the stage records' virtual durations.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from coordinator.mission import MemoryTeam, StageClock, run_mission
from netsim.messages import Commit, encode
from scenario import load_scenario
from scenario.world import team_world

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "scenario.toml"
BUDGET_S = 5.0
GRACE_S = 2.5


class _Timer:
    def __init__(self, due: float, fn: Callable[[], None]) -> None:
        self.due, self.fn, self.cancelled = due, fn, False

    def cancel(self) -> None:
        self.cancelled = True


class FakeTransport:
    """Publishes into a list; timers run when :meth:`advance` passes them."""

    def __init__(self) -> None:
        self.t = 0.0
        self.timers: list[_Timer] = []
        self.published: list[tuple[str, bytes]] = []

    def now(self) -> float:
        return self.t

    def publish(self, channel: str, payload: bytes) -> None:
        self.published.append((channel, payload))

    def call_later(self, delay: float, fn: Callable[[], None]) -> _Timer:
        timer = _Timer(self.t + delay, fn)
        self.timers.append(timer)
        return timer

    def advance(self, dt: float) -> None:
        """Move the clock by ``dt``, running every timer due meanwhile, in order."""
        end = self.t + dt
        while True:
            due = sorted((t for t in self.timers if not t.cancelled and t.due <= end), key=lambda t: t.due)
            if not due:
                break
            timer = due[0]
            self.timers.remove(timer)
            self.t = max(self.t, timer.due)
            timer.fn()
        self.t = end


def _clock(stages: int = 3) -> tuple[StageClock, FakeTransport]:
    world = team_world(load_scenario(SCENARIO, stages=stages))
    clock = StageClock(mission="m", stages=stages, world=world, budget_s=BUDGET_S, grace_s=GRACE_S)
    transport = FakeTransport()
    clock.bind(transport)  # type: ignore[arg-type]
    clock.peer("netsim", 0, True)
    for i in range(clock.n):
        clock.peer("agent", i, True)
    return clock, transport


def _commit(clock: StageClock, agent: int) -> None:
    assert clock.current is not None
    plan = clock.world.roll(clock.contingency[agent], 0)
    msg = Commit(mission="m", sender=agent, stage=clock.current.stage, plan=np.asarray(plan, dtype=np.float64),
                 contingency=False)
    clock.handle("commit", encode(msg, None))


def _commit_all_but(clock: StageClock, *silent: int) -> None:
    for i in range(clock.n):
        if i not in silent:
            _commit(clock, i)


@pytest.mark.unit
def test_a_stage_ends_once_the_silent_agent_is_known_gone() -> None:
    clock, tr = _clock()
    clock.start()
    tr.advance(0.01)
    _commit_all_but(clock, 2)
    assert not clock.records, "agent 2 is alive: its commit may still come"
    tr.advance(0.01)
    clock.peer("agent", 2, False)
    assert len(clock.records) == 1
    rec = clock.records[0]
    assert rec.missing == [2] and rec.gone == [2]
    assert rec.finished_at is not None and rec.finished_at - rec.started_at < 0.1 * BUDGET_S


@pytest.mark.unit
def test_a_stage_with_an_agent_already_gone_ends_with_the_last_live_commit() -> None:
    clock, tr = _clock()
    clock.peer("agent", 1, False)
    clock.start()
    tr.advance(0.02)
    _commit_all_but(clock, 1)
    assert [r.gone for r in clock.records] == [[1]]
    tr.advance(0.02)
    _commit_all_but(clock, 1)
    assert len(clock.records) == 2 and all(r.finished_at - r.started_at < 0.1 for r in clock.records)


@pytest.mark.unit
def test_a_team_all_gone_flies_its_contingencies_without_waiting() -> None:
    clock, tr = _clock(stages=3)
    for i in range(clock.n):
        clock.peer("agent", i, False)
    clock.start()
    tr.advance(0.0)
    assert clock.done and len(clock.records) == 3
    assert all(r.missing == list(range(clock.n)) for r in clock.records)


@pytest.mark.unit
def test_without_the_netsim_in_sight_absence_proves_nothing() -> None:
    """Our own session cut off sees every token go: the stage waits for its deadline."""
    clock, tr = _clock()
    clock.peer("netsim", 0, False)
    clock.peer("agent", 2, False)
    clock.start()
    _commit_all_but(clock, 2)
    tr.advance(BUDGET_S)
    assert not clock.records
    tr.advance(GRACE_S)
    assert len(clock.records) == 1 and clock.records[0].missing == [2] and clock.records[0].gone == []


@pytest.mark.unit
def test_an_agent_expected_back_is_waited_for_until_its_token_returns() -> None:
    """A disconnect fault's agent is off the network, not dead: its stages keep their deadline
    until it is back; then it is as any other agent."""
    clock, tr = _clock(stages=4)
    clock.expect_back([2])
    clock.peer("agent", 2, False)
    clock.start()
    _commit_all_but(clock, 2)
    tr.advance(BUDGET_S + GRACE_S)
    assert len(clock.records) == 1 and clock.records[0].gone == []
    clock.peer("agent", 2, True)  # back; and gone again: now it counts
    clock.peer("agent", 2, False)
    _commit_all_but(clock, 2)
    assert len(clock.records) == 2 and clock.records[1].gone == [2]


@pytest.mark.unit
def test_a_token_that_comes_back_is_waited_for_again() -> None:
    clock, tr = _clock()
    clock.peer("agent", 0, False)
    clock.peer("agent", 0, True)
    clock.start()
    _commit_all_but(clock, 0)
    tr.advance(1.0)
    assert not clock.records
    _commit(clock, 0)
    assert len(clock.records) == 1 and clock.records[0].missing == []


@pytest.mark.memory
def test_stages_with_a_crashed_agent_end_long_before_the_deadline(tmp_path: Path) -> None:
    """In memory (virtual time): the stages of the crash window end with the live agents'
    commits; the fault-free stages are untouched."""
    faults = tmp_path / "faults.toml"
    faults.write_text('[[fault]]\nkind = "crash"\nagent = 1\nfrom_stage = 2\nuntil_stage = 5\n')
    records = []
    report = run_mission(load_scenario(SCENARIO), "optimal", team=MemoryTeam(), stages=7, budget_s=BUDGET_S,
                         faults=faults, on_stage=records.append)
    assert [r.missing for r in records] == [[], [], [1], [1], [1], [], []]
    assert [r.gone for r in records] == [[], [], [1], [1], [1], [], []]
    for r in records:
        assert r.finished_at is not None and r.finished_at - r.started_at < 0.1 * BUDGET_S, r.stage
    assert report.violations() == []
