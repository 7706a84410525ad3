"""The pure radio: range, faults, determinism, counters."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _scale import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from netsim.errors import NetsimError
from netsim.faults import BurstLoss, Delay, Duplicate, FaultSchedule, LinkDown, Loss, Partition, Reorder, Window
from netsim.linkmodel import COUNTERS, LinkModel

pytestmark = pytest.mark.unit


def lm(n=4, r=1.0, metric="lateral", faults=(), seed=0, positions=None):
    model = LinkModel(n, r, metric, FaultSchedule(tuple(faults)), seed)
    for i, p in enumerate(positions if positions is not None else [[i, 0.0] for i in range(n)]):
        model.set_position(i, p)
    return model


def test_lateral_range_is_inclusive_and_ignores_y():
    m = lm(positions=[[0, 0], [1, 100], [2.5, 0], [2.5 + 1 + 1e-12, 0]])
    assert m.route(0, 1, 0, 0.0, 10).delivered  # exactly at range, y ignored
    v = m.route(0, 2, 0, 0.0, 10)
    assert not v.delivered and v.reason == "range"
    assert m.route(2, 3, 0, 0.0, 10).delivered  # rounding tolerance
    s = m.stats()
    assert s["totals"]["dropped_range"] == 1 and s["totals"]["delivered"] == 2


def test_euclidean_range():
    m = lm(3, 2.0, "euclidean", positions=[[0, 0], [1.2, 1.6], [2.0, 0.1]])
    assert m.distance(0, 1) == pytest.approx(2.0)
    assert m.route(0, 1, 0, 0.0, 1).delivered
    assert m.route(0, 2, 0, 0.0, 1).reason == "range"


def test_unknown_position_is_out_of_range():
    m = LinkModel(2, 10.0)
    m.set_position(0, [0.0])
    assert m.route(0, 1, 0, 0.0, 1).reason == "range"
    assert m.distance(0, 1) == math.inf


def test_argument_checks():
    with pytest.raises(NetsimError):
        LinkModel(0, 1.0)
    with pytest.raises(NetsimError):
        LinkModel(2, -1.0)
    with pytest.raises(NetsimError):
        LinkModel(2, 1.0, "manhattan")
    m = LinkModel(2, 1.0)
    with pytest.raises(NetsimError):
        m.set_position(2, [0.0])
    with pytest.raises(NetsimError):
        m.set_position(0, [np.nan])
    with pytest.raises(NetsimError):
        m.route(0, 0, 0, 0.0, 1)
    with pytest.raises(NetsimError):
        m.route(0, 5, 0, 0.0, 1)
    with pytest.raises(NetsimError):  # faults naming agents outside the team
        LinkModel(2, 1.0, faults=FaultSchedule((LinkDown(a=0, b=3),)))


def test_link_down_one_or_both_directions_and_window():
    m = lm(r=10, faults=[LinkDown(a=0, b=1, bidirectional=False,
                                  window=Window(from_stage=2, until_stage=4))])
    assert m.route(0, 1, 1, 0.0, 1).delivered
    assert m.route(0, 1, 2, 0.0, 1).reason == "fault"
    assert m.route(1, 0, 2, 0.0, 1).delivered
    assert m.route(0, 1, 3, 0.0, 1).reason == "fault"
    assert m.route(0, 1, 4, 0.0, 1).delivered
    events = [(e["event"], e["stage"]) for e in m.applied()]
    assert events == [("start", 2), ("end", 4)]
    assert m.stats()["faults"][0]["dropped"] == 2


def test_time_window_and_partition():
    m = lm(r=10, faults=[Partition(groups=(frozenset({0, 1}),),
                                   window=Window(from_time=1.0, until_time=2.0))])
    assert m.route(0, 2, 0, 0.5, 1).delivered
    assert m.route(0, 2, 0, 1.0, 1).reason == "fault"
    assert m.route(2, 3, 0, 1.5, 1).delivered and m.route(0, 1, 0, 1.5, 1).delivered
    assert m.route(3, 1, 0, 1.9, 1).reason == "fault"
    assert m.route(0, 2, 0, 2.0, 1).delivered
    assert [(e["event"], e["time"]) for e in m.applied()] == [("start", 1.0), ("end", 2.0)]


def test_loss_rate_and_counters():
    m = lm(r=10, faults=[Loss(p=0.3)], seed=7)
    n = 20000
    lost = sum(not m.route(0, 1, 0, 0.0, 5).delivered for _ in range(n))
    assert abs(lost / n - 0.3) < 0.02
    t = m.stats()["totals"]
    assert t["dropped_fault"] == t["dropped_loss"] == lost
    assert t["sent"] == n and t["delivered"] == n - lost and t["bytes"] == 5 * n
    assert t["bytes_delivered"] == 5 * (n - lost)


def test_burst_loss_is_bursty():
    m = lm(r=10, faults=[BurstLoss(p_enter=0.05, p_exit=0.25, a=0, b=1)], seed=3)
    fates = [m.route(0, 1, 0, 0.0, 1).delivered for _ in range(20000)]
    loss = 1 - np.mean(fates)
    assert abs(loss - 0.05 / 0.30) < 0.03  # stationary bad-state probability
    # bursts: P(lost | previous lost) >> P(lost)
    pairs = [(a, b) for a, b in zip(fates, fates[1:]) if not a]
    assert np.mean([not b for _, b in pairs]) > 0.6
    assert all(m.route(0, 2, 0, 0.0, 1).delivered for _ in range(100))  # other links: no loss
    # bidirectional by default: the reverse direction suffers too, with its own chain
    assert sum(not m.route(1, 0, 0, 0.0, 1).delivered for _ in range(2000)) > 100


def test_delay_jitter_duplicate_reorder():
    m = lm(r=10, faults=[Delay(delay_s=0.01, jitter_s=0.002)], seed=1)
    ds = [m.route(0, 1, 0, 0.0, 1).delays[0] for _ in range(500)]
    assert min(ds) >= 0.01 and max(ds) <= 0.012 and np.std(ds) > 0
    assert m.stats()["totals"]["delayed"] == 500

    m = lm(r=10, faults=[Duplicate(p=0.25, gap_s=0.001)], seed=1)
    vs = [m.route(0, 1, 0, 0.0, 1) for _ in range(4000)]
    dups = sum(v.duplicated for v in vs)
    assert abs(dups / 4000 - 0.25) < 0.03
    assert all(v.delays == (0.0, 0.001) for v in vs if v.duplicated)
    t = m.stats()["totals"]
    assert t["duplicated"] == dups and t["delivered"] == 4000 and t["delayed"] == 0

    m = lm(r=10, faults=[Reorder(p=0.5, max_delay_s=0.01)], seed=1)
    ds = [m.route(0, 1, 0, 0.0, 1).delays[0] for _ in range(1000)]
    held = [d for d in ds if d > 0]
    assert 400 < len(held) < 600 and max(held) <= 0.01


def test_faults_on_one_link_only():
    m = lm(r=10, faults=[Loss(p=1.0, a=0, b=1, bidirectional=False)])
    assert not m.route(0, 1, 0, 0.0, 1).delivered
    assert m.route(1, 0, 0, 0.0, 1).delivered and m.route(0, 2, 0, 0.0, 1).delivered


def _fates(model, links, k=200):
    return [(l, model.route(*l, 0, 0.0, 1).delays) for _ in range(k) for l in links]


def test_determinism_and_independent_link_substreams():
    faults = [Loss(p=0.4), Delay(delay_s=0.0, jitter_s=0.01), Duplicate(p=0.3)]
    a, b = lm(r=10, faults=faults, seed=11), lm(r=10, faults=faults, seed=11)
    assert _fates(a, [(0, 1), (1, 2)]) == _fates(b, [(0, 1), (1, 2)])
    assert a.stats() == b.stats()
    # extra traffic on other links does not change the draws of link 0->1
    c, d = lm(r=10, faults=faults, seed=11), lm(r=10, faults=faults, seed=11)
    only = [v for l, v in _fates(c, [(0, 1)])]
    mixed = [v for l, v in _fates(d, [(0, 1), (2, 3), (3, 0)]) if l == (0, 1)]
    assert only == mixed
    e = lm(r=10, faults=faults, seed=12)
    assert [v for l, v in _fates(e, [(0, 1)])] != only


@settings(max_examples=examples(60), deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3), st.integers(0, 5),
                          st.integers(0, 100)), max_size=60),
       st.floats(0, 1), st.floats(0, 1), st.integers(0, 2**32))
def test_counter_invariants(msgs, p_loss, p_dup, seed):
    m = lm(r=1.5, faults=[Loss(p=p_loss), Duplicate(p=p_dup),
                          LinkDown(a=0, b=1, window=Window(from_stage=3))], seed=seed)
    expected = {c: 0 for c in COUNTERS}
    for src, dst, stage, nbytes in msgs:
        if src == dst:
            continue
        v = m.route(src, dst, stage, 0.0, nbytes)
        expected["sent"] += 1
        expected["bytes"] += nbytes
        if v.delivered:
            expected["delivered"] += 1
            expected["duplicated"] += len(v.delays) - 1
            expected["bytes_delivered"] += nbytes * len(v.delays)
            expected["delayed"] += v.delays[0] > 0
        else:
            key = {"range": "dropped_range"}.get(v.reason, "dropped_fault")
            expected[key] += 1
            expected["dropped_loss"] += v.reason == "loss"
    s = m.stats()
    assert s["totals"] == expected
    for part in ("per_stage", "per_link"):
        for c in COUNTERS:
            assert sum(x[c] for x in s[part].values()) == expected[c]
    t = s["totals"]
    assert t["sent"] == t["delivered"] + t["dropped_range"] + t["dropped_fault"]
    assert json.loads(json.dumps(s)) == s


def test_live_faults_and_clear():
    m = lm(r=10)
    i = m.add_fault(LinkDown(a=0, b=1, name="ld"), stage=2, now=1.0)
    assert m.route(0, 1, 2, 1.0, 1).reason == "fault"
    assert m.clear_faults("other") == 0
    assert m.clear_faults("ld", now=1.5) == 1
    assert m.route(0, 1, 2, 1.6, 1).delivered
    assert [(e["fault"], e["event"], e["time"]) for e in m.applied()] == [
        (i, "start", 1.0), (i, "end", 1.5)]
