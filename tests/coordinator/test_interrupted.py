"""Interrupted missions: the report of the stages flown so far and exit status 130, on Ctrl-C
and on SIGTERM (handled as Ctrl-C)."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from _cli import run

from coordinator.cli.interrupts import Terminated, sigterm_interrupts
from coordinator.mission.stage_clock import StageClock

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "scenario.toml"


def _interrupt_after(monkeypatch: pytest.MonkeyPatch, stages: int) -> None:
    """Ctrl-C as the coordinator finishes stage ``stages - 1`` (after its record is kept)."""
    finish = StageClock._finish

    def finish_then_interrupt(self: StageClock) -> None:
        finish(self)
        if len(self.records) == stages:
            raise KeyboardInterrupt

    monkeypatch.setattr(StageClock, "_finish", finish_then_interrupt)


@pytest.mark.memory
def test_ctrl_c_writes_the_report_of_the_stages_flown(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    _interrupt_after(monkeypatch, 3)
    code, out, err = run(capsys, "mission", SCENARIO, "--runtime", "memory", "--stages", "8", "--json",
                         "--report", tmp_path / "report.json")
    assert code == 130
    assert err.strip() == "coopsearch: interrupted"
    report = json.loads(out)
    assert report["interrupted"] is True
    assert report["stages"] == 3 and len(report["trajectory"]) == 4 and len(report["stage_latency_s"]) == 3
    assert len(report["centralised"]["trajectory"]) == 4 and report["matches_centralised"]
    assert report["messages"]["totals"]["sent"] > 0  # the netsim's counts so far
    assert json.loads((tmp_path / "report.json").read_text()) == report


@pytest.mark.memory
def test_ctrl_c_prints_the_partial_table(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    _interrupt_after(monkeypatch, 2)
    code, out, err = run(capsys, "mission", SCENARIO, "--runtime", "memory", "--stages", "8")
    assert code == 130 and "coopsearch: interrupted" in err
    assert ", 2 stages," in out
    assert out.rstrip().endswith("interrupted: the report covers the 2 stage(s) flown of 8")


@pytest.mark.memory
def test_a_finished_mission_says_it_was_not_interrupted(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "mission", SCENARIO, "--runtime", "memory", "--stages", "2", "--json")
    assert code == 0 and json.loads(out)["interrupted"] is False


@pytest.mark.unit
def test_sigterm_raises_an_interrupt_inside_the_block_only() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated), sigterm_interrupts():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(10)  # the handler's exception ends the sleep at once
        raise AssertionError("SIGTERM did not interrupt")
    assert signal.getsignal(signal.SIGTERM) == before
    assert issubclass(Terminated, KeyboardInterrupt)
