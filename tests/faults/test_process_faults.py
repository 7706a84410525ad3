"""One short real-process mission per fault kind: ``coopsearch mission --json --faults F.toml``.

Each mission (N = 4..7, 8 stages, a 1 s deadline) must complete, report its fault (the
netsim's ``faults.applied`` log, the coordinator's crash events), keep every spacing in the
band where the fault is stage-aligned, and leave no agent or netsim process behind. A
restarted agent must be flying its own plans again within two stages of its restart.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from _faults_common import write_faults
from _process_common import MissionRun, gaps_ok, lattice_files

from coordinator.mission import SpawnedTeam, StageRecord, run_mission
from scenario import load_scenario

pytestmark = pytest.mark.processes

STAGES = 8
DEADLINE_S = 1.0

# name -> (N, faults, stage-aligned?)
CASES: dict[str, tuple[int, list[dict[str, Any]], bool]] = {
    "link_down": (5, [{"kind": "link_down", "a": 1, "b": 2, "from_stage": 2, "until_stage": 5}], True),
    "partition": (7, [{"kind": "partition", "groups": [[0, 1, 2], [3, 4]], "from_stage": 1, "until_stage": 6}],
                  True),
    "loss_30": (6, [{"kind": "loss", "p": 0.3}], False),
    "delay": (4, [{"kind": "delay", "delay_s": 0.02, "jitter_s": 0.03, "from_stage": 2, "until_stage": 6}], False),
    "crash": (6, [{"kind": "crash", "agent": 2, "from_stage": 5}], True),
    "crash_restart": (7, [{"kind": "crash", "agent": 3, "from_stage": 2, "until_stage": 4}], True),
}


def _started(report: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return [e for e in report["faults"]["applied"] if e["kind"] == kind and e["event"] == "start"]


def _cuts(report: dict[str, Any], stage: int) -> list[int]:
    """Left ends of the links cut at ``stage`` (from the report's segments)."""
    seg = report["segments"][stage]["segments"]
    return [s[1] for s in seg[:-1]]


@pytest.mark.parametrize("name", list(CASES))
def test_fault_kind_in_real_processes(tmp_path: Path, name: str) -> None:
    n, faults, aligned = CASES[name]
    scenario = lattice_files(tmp_path, n, stages=STAGES, seed=n)
    run = MissionRun(scenario, stages=STAGES, deadline_s=DEADLINE_S, faults=faults, seed=7, tag=name[:4],
                     runtime_dir=tmp_path)
    try:
        run.start()
        report = run.wait(timeout_s=120)
        stray = run.stray()
    finally:
        run.cleanup()
    assert not stray, f"processes left behind: {stray}"
    assert report["stages"] == STAGES and len(report["trajectory"]) == STAGES + 1
    f = faults[0]
    kind = f["kind"]
    starts = _started(report, kind)
    assert starts, f"no start of the {kind} fault in faults.applied: {report['faults']['applied']}"
    if "from_stage" in f:
        assert starts[0]["stage"] == f["from_stage"]
    if "until_stage" in f:
        ends = [e for e in report["faults"]["applied"] if e["kind"] == kind and e["event"] == "end"]
        assert ends and ends[0]["stage"] == f["until_stage"]
    if aligned:
        assert report["violations"] == [], report["violations"]
        assert gaps_ok(report)
        assert all(not s["disagreeing_links"] for s in report["segments"])
    totals = report["messages"]["totals"]
    assert totals["sent"] == totals["delivered"] + totals["dropped_range"] + totals["dropped_fault"]
    effects = report["faults"]["effects"][0]
    events = [e["event"] for e in report["faults"]["coordinator"]]

    if kind == "link_down":
        for k in range(STAGES):
            assert _cuts(report, k) == ([1] if 2 <= k < 5 else []), k
        assert effects["dropped"] > 0
    elif kind == "partition":
        for k in range(STAGES):
            assert _cuts(report, k) == ([2, 4] if 1 <= k < 6 else []), k
    elif name == "loss_30":
        assert effects["dropped"] > 0 and effects["dropped"] == totals["dropped_fault"]
        # Roughly 30 % of what was offered (a loose band: retransmissions are offered too).
        assert 0.2 < effects["dropped"] / totals["sent"] < 0.4
    elif kind == "delay":
        assert effects["delayed"] > 0 and totals["dropped_fault"] == 0
    elif name == "crash":
        assert any(e.startswith("agent 2 crashed") for e in events), events
        assert {int(k) for k, v in report["missing_commits"].items() if 2 in v} == set(range(5, STAGES))
        assert report["contingency_stages"]["2"] == list(range(5, STAGES))
        assert not report["processes"]["restarted"]
    else:  # crash and restart
        assert any(e.startswith("agent 3 crashed") for e in events), events
        assert any(e.startswith("agent 3 restarted") for e in events), events
        assert len(report["processes"]["restarted"]) == 1
        # Back within two stages of the restart: no contingency from until_stage + 2 on.
        assert max(report["contingency_stages"]["3"]) <= f["until_stage"] + 1
        assert all(3 not in v for k, v in report["missing_commits"].items() if int(k) >= f["until_stage"])


def test_a_restarted_agent_is_rejoined_once(tmp_path: Path) -> None:
    faults = [{"kind": "crash", "agent": 1, "from_stage": 2, "until_stage": 3}]
    run = MissionRun(lattice_files(tmp_path, 4, stages=6, seed=2), stages=6, deadline_s=DEADLINE_S, faults=faults,
                     tag="rj", runtime_dir=tmp_path)
    try:
        run.start()
        report = run.wait(timeout_s=120)
    finally:
        run.cleanup()
    # Rejoins after the crash only: under load an agent's token-triggered Hello can also arrive
    # just after stage 0 started, which the coordinator answers with a rejoin before stage 1.
    rejoined = [e for e in report["faults"]["coordinator"]
                if e["event"] == "agent 1 rejoined" and e["stage"] >= faults[0]["from_stage"]]
    assert [e["stage"] for e in rejoined] == [3], report["faults"]["coordinator"]


def test_stages_with_a_crashed_agent_do_not_wait_for_its_deadline(tmp_path: Path) -> None:
    """A SIGKILLed agent's liveliness token is gone in milliseconds: its neighbours read their
    links down at once and the coordinator ends each stage with the last live commit, far
    below the deadline (5 s; half of it is the bound, for a loaded machine)."""
    deadline_s, stages = 5.0, 4
    scenario = lattice_files(tmp_path, 3, stages=stages, seed=3)
    faults = write_faults(tmp_path / "crash.toml", [{"kind": "crash", "agent": 1, "from_stage": 1}])
    records: list[StageRecord] = []
    report = run_mission(load_scenario(scenario), "optimal", team=SpawnedTeam(), stages=stages, budget_s=deadline_s,
                         faults=faults, on_stage=records.append)
    assert [r.missing for r in records] == [[], [1], [1], [1]]
    assert [r.gone for r in records[1:]] == [[1]] * 3
    for r in records[1:]:
        assert r.finished_at is not None and r.finished_at - r.started_at < deadline_s / 2, (r.stage, r.finished_at)
    assert report.violations() == []
