"""Fault schedule parsing and windows."""

from __future__ import annotations

import json
import tomllib

import pytest

from netsim.errors import FaultError
from netsim.faults import (
    BurstLoss,
    Crash,
    Delay,
    Duplicate,
    FaultSchedule,
    LinkDown,
    Loss,
    Partition,
    Reorder,
    Window,
    fault_from_dict,
)

pytestmark = pytest.mark.unit

SCHEDULE = """
[[fault]]
kind = "link_down"
a = 2
b = 3
from_stage = 5
until_stage = 9

[[fault]]
kind = "link-down"
a = 0
b = 1
bidirectional = false
from_time = 1.5

[[fault]]
kind = "partition"
groups = [[0, 1], [4]]

[[fault]]
kind = "loss"
p = 0.3
name = "lossy"

[[fault]]
kind = "burst_loss"
a = 1
b = 2
p_enter = 0.1
p_exit = 0.5

[[fault]]
kind = "delay"
delay_s = 0.01
jitter_s = 0.002

[[fault]]
kind = "duplicate"
p = 0.2
gap_s = 0.001

[[fault]]
kind = "reorder"
p = 0.5
max_delay_s = 0.005

[[fault]]
kind = "crash"
agent = 4
from_stage = 3
until_stage = 6
"""


def test_parse_every_kind():
    s = FaultSchedule.from_toml_dict(tomllib.loads(SCHEDULE), n_agents=5)
    kinds = [type(f) for f in s]
    assert kinds == [LinkDown, LinkDown, Partition, Loss, BurstLoss, Delay, Duplicate, Reorder,
                     Crash]
    ld = s.faults[0]
    assert (ld.a, ld.b, ld.bidirectional) == (2, 3, True)
    assert ld.window == Window(from_stage=5, until_stage=9)
    assert s.faults[1].window.from_time == 1.5 and not s.faults[1].bidirectional
    assert s.faults[3].name == "lossy" and s.faults[3].a is None
    assert s.crashes() == [s.faults[8]]
    json.dumps(s.to_dicts())  # JSON-able for the report
    # to_dict is schedule-file form: it parses back to the same fault
    for f in s:
        assert fault_from_dict(f.to_dict(), n_agents=5) == f


def test_from_file(tmp_path):
    p = tmp_path / "f.toml"
    p.write_text(SCHEDULE)
    assert len(FaultSchedule.from_toml_file(p, 5)) == 9
    p.write_text("[[fault]\n")
    with pytest.raises(FaultError, match="not valid TOML"):
        FaultSchedule.from_toml_file(p)
    with pytest.raises(FaultError, match="missing"):
        FaultSchedule.from_toml_file(tmp_path / "missing.toml")


@pytest.mark.parametrize("table, text", [
    ({"kind": "nope"}, r"fault\[0\]\.kind: unknown kind"),
    ({}, r"fault\[0\]\.kind: required"),
    ({"kind": "loss"}, r"fault\[0\]\.p: required"),
    ({"kind": "loss", "p": 1.5}, r"fault\[0\]\.p: must be a probability"),
    ({"kind": "loss", "p": True}, r"fault\[0\]\.p: must be a probability"),
    ({"kind": "loss", "p": 0.1, "q": 1}, r"fault\[0\]\.q: unknown key"),
    ({"kind": "loss", "p": 0.1, "a": 1}, r"fault\[0\]\.b: a and b go together"),
    ({"kind": "link_down", "a": 1, "b": 1}, r"fault\[0\]\.b: a link needs two"),
    ({"kind": "link_down", "a": 1}, r"fault\[0\]\.b: required"),
    ({"kind": "link_down", "a": -1, "b": 2}, r"fault\[0\]\.a: must be an agent index"),
    ({"kind": "link_down", "a": 1, "b": 9}, r"fault\[0\]: agent index 9 out of range"),
    ({"kind": "delay", "delay_s": -1}, r"fault\[0\]\.delay_s: must be a finite number"),
    ({"kind": "delay", "delay_s": float("inf")}, r"fault\[0\]\.delay_s"),
    ({"kind": "partition", "groups": [[0, 1], [1, 2]]}, r"fault\[0\]\.groups: .*disjoint"),
    ({"kind": "partition", "groups": []}, r"fault\[0\]\.groups"),
    ({"kind": "crash", "agent": 1, "from_stage": 4, "until_stage": 4},
     r"fault\[0\]\.until_stage: must be greater"),
    ({"kind": "crash", "agent": 1, "from_stage": 1.5}, r"fault\[0\]\.from_stage: must be an"),
    ({"kind": "crash", "agent": 1, "name": 3}, r"fault\[0\]\.name"),
])
def test_errors_name_the_bad_key(table, text):
    with pytest.raises(FaultError, match=text):
        FaultSchedule.from_toml_dict({"fault": [table]}, n_agents=5)


def test_top_level_errors():
    with pytest.raises(FaultError, match="faults: unknown top-level key"):
        FaultSchedule.from_toml_dict({"faults": []})
    with pytest.raises(FaultError, match="array of tables"):
        FaultSchedule.from_toml_dict({"fault": {"kind": "loss"}})
    with pytest.raises(FaultError, match=r"fault\[1\]: must be a table"):
        FaultSchedule.from_toml_dict({"fault": [{"kind": "loss", "p": 0.1}, 3]})
    assert len(FaultSchedule.from_toml_dict({})) == 0


def test_windows_are_half_open():
    w = Window(from_stage=5, until_stage=9, from_time=1.0, until_time=2.0)
    assert not w.active(4, 1.5) and w.active(5, 1.5) and w.active(8, 1.0)
    assert not w.active(9, 1.5) and not w.active(6, 2.0) and not w.active(6, 0.99)
    assert Window().active(0, 0.0) and Window(from_stage=2).stage_aligned
    assert not Window(until_time=3.0).stage_aligned


def test_matching():
    ld = LinkDown(a=1, b=2, bidirectional=False)
    assert ld.matches(1, 2) and not ld.matches(2, 1) and not ld.matches(1, 3)
    assert LinkDown(a=1, b=2).matches(2, 1)
    p = Partition(groups=(frozenset({0, 1}), frozenset({4})))
    assert not p.matches(0, 1) and p.matches(1, 4) and p.matches(0, 2)
    assert not p.matches(2, 3)  # unlisted agents form one group together
    assert Crash(agent=3).matches(3, 0) and Crash(agent=3).matches(1, 3)
    assert not Crash(agent=3).matches(1, 2)
    assert Loss(p=0.1).matches(5, 6) and not Loss(p=0.1, a=0, b=1).matches(0, 2)


def test_two_faults_of_one_name_are_refused():
    cut = {"kind": "link_down", "a": 0, "b": 1, "name": "cut"}
    with pytest.raises(FaultError, match=r"^fault\[2\]\.name: 'cut' already names fault\[0\] "):
        FaultSchedule.from_toml_dict({"fault": [cut, {"kind": "loss", "p": 0.1}, {**cut, "a": 2, "b": 3}]})
    unnamed = {"kind": "loss", "p": 0.1}
    assert len(FaultSchedule.from_toml_dict({"fault": [unnamed, unnamed]})) == 2  # "" names nothing


def test_faults_on_links_of_non_neighbours_are_ineffective():
    schedule = FaultSchedule.from_toml_dict({"fault": [
        {"kind": "link_down", "a": 0, "b": 2}, {"kind": "link_down", "a": 2, "b": 1},
        {"kind": "loss", "p": 0.1}, {"kind": "delay", "delay_s": 0.1, "a": 3, "b": 0},
        {"kind": "partition", "groups": [[0, 2]]}, {"kind": "crash", "agent": 3}]}, n_agents=4)
    notes = schedule.ineffective()
    assert [n.partition(":")[0] for n in notes] == ["fault[0]", "fault[3]"]
    assert notes[0].startswith("fault[0]: link_down between agents 0 and 2 has no effect: they are not neighbours")
