"""Link states per stage and link: the netsim's per-stage, per-link counters and their reading."""

from __future__ import annotations

import pytest

from coordinator.mission.analysis import LinkState, link_states, segments
from coordinator.mission.stage_clock import StageRecord
from netsim.faults import FaultSchedule
from netsim.linkmodel import LinkModel

pytestmark = pytest.mark.unit


def _record(stage: int, links: dict[int, tuple[int, int]], missing: list[int] | None = None) -> StageRecord:
    return StageRecord(stage, 0.0, links=links, missing=list(missing or []))


def test_per_stage_link_counts_each_stage_and_link_apart() -> None:
    schedule = FaultSchedule.from_toml_dict(
        {"fault": [{"kind": "link_down", "a": 1, "b": 2, "from_stage": 1, "until_stage": 2}]}, 3)
    model = LinkModel(3, comm_range=2.0, faults=schedule)
    for agent, x in enumerate((0.0, 1.0, 2.0)):
        model.set_position(agent, [x])
    for stage in (0, 1):
        model.route(1, 2, stage, 0.0, 10)
        model.route(0, 2, stage, 0.0, 5)
    got = model.stats()["per_stage_link"]
    assert got["0"]["1->2"] == {"sent": 1, "delivered": 1, "bytes": 10, "bytes_delivered": 10}
    assert got["1"]["1->2"] == {"sent": 1, "dropped_fault": 1, "bytes": 10}
    assert got["1"]["0->2"] == {"sent": 1, "delivered": 1, "bytes": 5, "bytes_delivered": 5}
    assert "2->1" not in got["0"] and "2" not in got
    assert sum(c["sent"] for per in got.values() for c in per.values()) == model.stats()["totals"]["sent"]


def test_link_states_read_cuts_and_the_cause_of_the_drops() -> None:
    up, down = (1, 1), (0, 0)
    records = [
        _record(0, {0: (-1, 1), 1: (1, 1), 2: (1, 1), 3: (1, -1)}),        # all up
        _record(1, {0: (-1, 0), 1: (0, 1), 2: (1, 0), 3: (0, -1)}),        # 0-1 fault, 2-3 range
        _record(2, {0: (-1, 1), 1: (1, 1), 2: (1, 0)}, missing=[3]),       # 3 silent: plain down
        _record(3, {0: (-1, 1), 1: up, 2: down, 3: (0, -1)}),              # 1-2 and 2-3 cut, no drops
    ]
    stats = {"per_stage_link": {
        "1": {"1->0": {"sent": 3, "dropped_fault": 3}, "2->3": {"sent": 2, "dropped_range": 2},
              "3->2": {"sent": 1, "dropped_range": 1, "dropped_fault": 0}},
        "2": {"0->1": {"sent": 2, "dropped_fault": 2}},  # a drop on a link still up: up
    }}
    got = link_states(records, 4, stats)
    assert got == [
        [LinkState.UP] * 3,
        [LinkState.FAULT, LinkState.UP, LinkState.RANGE],
        [LinkState.UP, LinkState.UP, LinkState.DOWN],
        [LinkState.UP, LinkState.DOWN, LinkState.DOWN],
    ]
    # Up exactly where segments() does not cut.
    for states, seg in zip(got, segments(records, 4)):
        cuts = {b for _, b in seg["segments"][:-1]}
        assert [s is LinkState.UP for s in states] == [a not in cuts for a in range(3)]
    assert link_states(records, 4, {}) == [[LinkState.DOWN if s is not LinkState.UP else s for s in row]
                                           for row in got]
