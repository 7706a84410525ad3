"""``coopsearch fault`` against a netsim core in this process: what each command line asks of the
netsim, and what the command makes of the netsim's answer.

The command runs as the console script's entry point; its client session to the mission's
router is replaced by :class:`_Bus`, which hands the published commands to a
:class:`~netsim.core.NetsimCore` and answers the statistics query with that core's statistics
(the relay's queryable answers with the same, signed). The mission is a registry entry of this
process. So the command's whole path runs — registry, statistics, window, validation, the signed
command, the netsim's log — without a router.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _cli import one_line_error, run

from coordinator.cli import fault_commands
from coordinator.mission import registry
from netsim import messages as m
from netsim.core import NetsimCore
from netsim.faults import FAULT_KINDS, Window
from netsim.linkmodel import LinkModel

pytestmark = pytest.mark.unit

MISSION = "livecmd"
N = 4
#: The netsim's keys; the fault command signs as the coordinator, with its key (the registry's).
KEYS = m.Keyring.from_secret(bytes(range(1, 33)), m.Party.NETSIM, N)
KEY = KEYS.coordinator_key()


class _Bus:
    """Stands in for the command's Zenoh session: publishes into ``core``, queries its stats."""

    core: Any = None  # the netsim of the test (the fixture sets it)
    configs: list[str | None] = []
    #: Called just before a published command reaches the netsim (the mission moving on meanwhile).
    before_command: Callable[[], None] | None = None

    def __init__(self, mission: str, endpoint: str, timeout_s: float, key: bytes | None = None,
                 config_file: str | None = None) -> None:
        assert (mission, key) == (MISSION, KEY)
        _Bus.configs.append(config_file)
        self.t = 100.0

    def publish_fault(self, payload: bytes) -> None:
        if _Bus.before_command is not None:
            _Bus.before_command()
        self.t += 0.01
        assert self.core.on_fault(payload, self.t) is None

    def query_stats(self, timeout: float = 2.0) -> dict[str, Any]:
        return json.loads(json.dumps(self.core.stats()))

    def __enter__(self) -> _Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def _fly(core: NetsimCore, stages: range) -> None:
    """These stages start, and agent 0 sends agent 1 a message in each."""
    for k in stages:
        pos = np.arange(N, dtype=np.float64)[:, None]
        core.on_stage(m.encode(m.StagePositions(mission=MISSION, sender=m.COORDINATOR, stage=k, positions=pos), KEY),
                      float(k))
        ack = m.Ack(mission=MISSION, sender=0, recipient=1, stage=k, seq=1, acked_seq=0)
        core.on_radio(0, m.encode(ack, KEYS.agent_key(0)), k + 0.5)


def _register(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, *, can_disconnect: bool) -> None:
    d = tmp_path / "runtime"
    d.mkdir(mode=0o700)
    monkeypatch.setenv("COOPSEARCH_RUNTIME_DIR", str(d))
    path = registry.register(MISSION, "tcp/127.0.0.1:1", KEY)
    entry = json.loads(path.read_text())
    entry["can_disconnect"] = can_disconnect  # what a container mission records
    path.write_text(json.dumps(entry))
    assert registry.lookup(MISSION)["pid"] == os.getpid()


@pytest.fixture
def netsim(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[NetsimCore]:
    """A netsim at stage 5 of a mission of :data:`N` agents, in containers, that ``coopsearch
    fault`` reaches."""
    core = NetsimCore(MISSION, LinkModel(N, 10.0, "lateral"), KEYS)
    _fly(core, range(6))
    _register(tmp_path, monkeypatch, can_disconnect=True)
    monkeypatch.setattr(_Bus, "core", core)
    monkeypatch.setattr(_Bus, "configs", [])
    monkeypatch.setattr(_Bus, "before_command", None)
    monkeypatch.setattr(fault_commands, "_FaultBus", _Bus)
    yield core


def _fault(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    return run(capsys, "fault", MISSION, *argv)


def _specs(core: NetsimCore) -> list[dict[str, Any]]:
    return [f["spec"] for f in core.stats()["faults"]]


#: A command line for every kind of a schedule file, and the fault it must give the netsim.
EVERY_KIND = [
    (["link-down", "2", "1", "--one-way"], {"kind": "link_down", "a": 2, "b": 1, "bidirectional": False,
                                            "name": "link-1-2"}),
    (["partition", "0,1", "2"], {"kind": "partition", "groups": [[0, 1], [2]], "name": "partition"}),
    (["loss", "0.25", "--link", "3", "2", "--one-way"], {"kind": "loss", "p": 0.25, "a": 3, "b": 2,
                                                         "bidirectional": False, "name": "loss-2-3"}),
    (["burst-loss", "0.1", "0.4", "--loss-good", "0.01", "--loss-bad", "0.9"],
     {"kind": "burst_loss", "p_enter": 0.1, "p_exit": 0.4, "loss_good": 0.01, "loss_bad": 0.9, "name": "burst-loss"}),
    (["delay", "0.02", "--jitter", "0.01"], {"kind": "delay", "delay_s": 0.02, "jitter_s": 0.01, "name": "delay"}),
    (["duplicate", "0.3", "--gap", "0.004", "--link", "0", "1"],
     {"kind": "duplicate", "p": 0.3, "gap_s": 0.004, "a": 0, "b": 1, "bidirectional": True, "name": "duplicate-0-1"}),
    (["reorder", "0.2", "0.01", "--link", "1", "2"],
     {"kind": "reorder", "p": 0.2, "max_delay_s": 0.01, "a": 1, "b": 2, "bidirectional": True, "name": "reorder-1-2"}),
    (["crash", "3", "--for-stages", "2"], {"kind": "crash", "agent": 3, "name": "crash-3", "until_stage": 8}),
    (["disconnect", "netsim", "--for-stages", "1"], {"kind": "disconnect", "netsim": True, "name": "disconnect-netsim",
                                                     "until_stage": 7}),
]


def test_every_kind_of_a_schedule_file_can_be_injected_live(netsim: NetsimCore,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    for argv, _ in EVERY_KIND:
        code, out, err = _fault(capsys, *argv)
        assert code == 0 and err == "", (argv, err)
        assert out.startswith(f"mission {MISSION}: ") and "from stage 6" in out, out
    want = [{**spec, "from_stage": 6} for _, spec in EVERY_KIND]
    assert _specs(netsim) == want
    assert {s["kind"] for s in _specs(netsim)} == set(FAULT_KINDS)


def test_a_clear_that_ends_no_fault_is_an_error(netsim: NetsimCore, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _fault(capsys, "clear", "nosuchname")
    assert (code, out) == (2, "")
    assert one_line_error(err) == (f"coopsearch: error: command line: clear: no fault named 'nosuchname' in force "
                                   f"in mission {MISSION} (nothing cleared)")
    code, out, err = _fault(capsys, "link-up", "1", "2")
    assert code == 2 and "no fault named 'link-1-2'" in one_line_error(err)

    assert _fault(capsys, "loss", "0.1")[0] == 0
    code, out, err = _fault(capsys, "clear", "loss")
    assert code == 0 and err == "" and "(1 fault ended)" in out, out
    assert _fault(capsys, "clear", "loss")[0] == 2  # ended already
    code, out, _ = _fault(capsys, "clear")  # every fault: none left is no error
    assert code == 0 and "(0 faults ended)" in out, out
    log = netsim.stats()["commands"]
    assert [(c["argument"], c["cleared"]) for c in log if c["action"] == "clear"] == [
        ("nosuchname", 0), ("link-1-2", 0), ("loss", 1), ("loss", 0), ("", 0)]


def test_a_window_the_mission_has_reached_is_refused(netsim: NetsimCore, capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--from-stage", "3"], ["--from-stage", "5"], ["--now", "--until-stage", "5"],
                 ["--from-stage", "2", "--for-stages", "2"]):
        code, out, err = _fault(capsys, "loss", "0.1", *argv)
        assert (code, out) == (2, ""), argv
        line = one_line_error(err)
        assert "has begun already (the netsim is routing stage 5)" in line, line
    assert netsim.stats()["commands"] == []
    code, out, err = _fault(capsys, "loss", "0.1", "--from-stage", "6", "--until-stage", "8")
    assert code == 0 and err == "" and "from stage 6 until stage 8" in out


def test_a_fault_the_mission_overtook_applies_from_then_on_with_a_warning(
        netsim: NetsimCore, capsys: pytest.CaptureFixture[str]) -> None:
    _Bus.before_command = lambda: _fly(netsim, range(6, 7))  # stage 6 reaches the netsim first
    code, out, err = _fault(capsys, "link-down", "0", "1")
    assert code == 0 and "from stage 6" in out, err
    assert one_line_error(err) == (f"coopsearch: warning: mission {MISSION}: stage 6 had begun when the netsim "
                                   "applied the fault (it was routing stage 6): it applies from then on, mid-stage")
    assert netsim.stats()["commands"][0]["routed_stage"] == 6


def test_the_netsim_refusing_a_fault_is_named_once(netsim: NetsimCore, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _fault(capsys, "link-down", "1", str(N + 3))
    assert code == 2
    assert one_line_error(err) == f"coopsearch: error: command line: link-down: agent index {N + 3} out of range for {N} agents"


def _doubled(line: str) -> bool:
    parts = line.split(": ")
    return any(b == a or b.startswith(a + " ") for a, b in zip(parts, parts[1:]))


@pytest.mark.parametrize("argv", [
    ["link-down", "1"], ["link-down", "2", "2"], ["partition", "0,1"], ["partition", "0,1", ","],
    ["link-up", "1", "2", "--for-stages", "2"], ["clear", "x", "--name", "y"], ["loss", "0.1", "--now", "--from-stage", "3"],
    ["loss", "0.1", "--timeout", "0"], ["loss", "0.1", "--name", ""], ["loss", "0.1", "--from-stage", "-1"],
    ["loss", "0.1", "--one-way"], ["partition", "0", "1", "--link", "0", "1"], ["link-down", "1", "2", "--jitter", "1"],
    ["loss", "0.1", "--gap", "1"], ["reorder", "0.1"], ["burst-loss", "0.1", "2"], ["disconnect", "netsim"],
])
def test_an_error_names_what_is_wrong_once(netsim: NetsimCore, capsys: pytest.CaptureFixture[str],
                                           argv: list[str]) -> None:
    code, out, err = _fault(capsys, *argv)
    line = one_line_error(err)
    assert (code, out) == (2, "") and not _doubled(line), line
    assert re.match(r"coopsearch: error: command line: \S", line), line


def test_a_disconnect_needs_a_mission_in_containers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    _register(tmp_path, monkeypatch, can_disconnect=False)
    code, out, err = _fault(capsys, "disconnect", "2", "--for-stages", "2")
    assert (code, out) == (2, "")
    assert "does not run in containers" in one_line_error(err)


def test_the_zenoh_config_goes_to_the_session(netsim: NetsimCore, capsys: pytest.CaptureFixture[str]) -> None:
    assert _fault(capsys, "loss", "0.1", "--zenoh-config", "client.json5")[0] == 0
    assert _fault(capsys, "clear", "loss")[0] == 0
    assert _Bus.configs == ["client.json5", None]


def test_the_coordinator_takes_on_live_crashes_and_disconnects() -> None:
    from coordinator.mission.crashes import NETSIM_PART, DownPlan, live_command

    crashes, disconnects = DownPlan([]), DownPlan([])
    for spec in ({"kind": "crash", "agent": 1, "name": "c", "from_stage": 2},
                 {"kind": "disconnect", "agent": 2, "name": "d2", "from_stage": 3, "until_stage": 5},
                 {"kind": "disconnect", "netsim": True, "name": "dn", "from_stage": 6, "until_stage": 7},
                 {"kind": "loss", "p": 0.5}, {"kind": "crash", "agent": N}):  # the radio's; out of the team
        live_command(m.FaultAction.ADD, json.dumps(spec), N, crashes, disconnects)
    assert crashes.windows == [(1, Window(from_stage=2), "c")]
    assert disconnects.windows == [(2, Window(3, 5), "d2"), (NETSIM_PART, Window(6, 7), "dn")]
    live_command(m.FaultAction.CLEAR, "d2", N, crashes, disconnects)
    assert [w[2] for w in disconnects.windows] == ["dn"]
    # a runtime without containers (no disconnect plan) takes on no disconnect
    live_command(m.FaultAction.ADD, json.dumps({"kind": "disconnect", "agent": 0}), N, crashes, None)
    assert len(crashes.windows) == 1
    live_command(m.FaultAction.CLEAR, "", N, crashes, disconnects)
    assert crashes.windows == [] and disconnects.windows == []
