"""Every command that plans checks its memory first: above ``--max-memory``, exit status 2 and one line.

Look-ahead 8 with three UAVs (5^8 paths a UAV) needs tens of GiB: each command must refuse it
at once, before planning or starting anything, and name the estimate, the limit and what to
reduce. A limit is always given, so no test depends on this machine's memory.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import replace
from pathlib import Path

import pytest
from _cli import one_line_error, run
from _coordinator_checks import write, write_json

import coordinator.cli.app as cli
from coordinator.experiments import load_experiment
from coordinator.experiments.runs import fly_run
from scenario.memory import MemoryLimit

pytestmark = pytest.mark.unit

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ESTIMATE = re.compile(r"needs about (\d+\.\d) GiB of memory")


def _l8_problem(tmp_path: Path) -> Path:
    rows = [[float((3 * r + c) % 7) for c in range(20)] for r in range(8)]
    return write_json(tmp_path, "l8.json", {"kind": "lattice", "positions": [4, 7, 10], "lookahead": 8,
                                            "min_separation": 1, "max_separation": 5,
                                            "field": {"x_min": 0, "rows": rows}})


def _l8_scenario(tmp_path: Path) -> Path:
    return write(tmp_path, "l8.toml", """
        [team]
        positions = [4, 7, 10]
        min_separation = 1
        max_separation = 5
        [lattice]
        lookahead = 8
        [lattice.random]
        seed = 1
        width = 20
        [mission]
        stages = 5
        """)


def _refusal(err: str, limit: str) -> str:
    line = one_line_error(err)
    assert line.startswith("coopsearch")
    assert f"more than the {limit} allowed (--max-memory)" in line
    assert "reduce the look-ahead or the number of UAVs" in line
    return line


def test_plan_refuses_look_ahead_8_for_3_uavs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "plan", _l8_problem(tmp_path), "--max-memory", "1G")
    assert code == 2 and out == ""
    line = _refusal(err, "1.0 GiB")
    assert "optimal for 3 UAVs at look-ahead 8 (5^8 = 390,625 paths a UAV)" in line
    m = ESTIMATE.search(line)
    assert m is not None and 24 < float(m.group(1)) < 100


def test_plan_refuses_a_tiny_plan_under_a_tinier_limit(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "plan", EXAMPLES / "problem.json", "--max-memory", "100K")
    assert code == 2 and out == ""
    assert "100.0 KiB allowed" in _refusal(err, "100.0 KiB")
    code, out, _ = run(capsys, "plan", EXAMPLES / "problem.json", "--max-memory", "64M")
    assert code == 0 and "team return" in out


@pytest.mark.parametrize("value", ["12X", "0", "lots"])
def test_a_bad_max_memory_is_one_line(capsys: pytest.CaptureFixture[str], value: str) -> None:
    code, _, err = run(capsys, "plan", EXAMPLES / "problem.json", "--max-memory", value)
    assert code == 2
    assert "--max-memory" in one_line_error(err) and "expected a size" in err


@pytest.mark.parametrize("algorithm", ["optimal", "best-leader"])
def test_simulate_refuses_before_the_first_stage(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                 algorithm: str) -> None:
    code, out, err = run(capsys, "simulate", _l8_scenario(tmp_path), "-a", algorithm, "--max-memory", "4G")
    assert code == 2 and out == ""
    line = _refusal(err, "4.0 GiB")
    if algorithm == "best-leader":  # small itself, but it may fall back to the optimum at any stage
        assert "best-leader (and the optimum it falls back to)" in line


@pytest.mark.parametrize("runtime", ["memory", "process", "docker"])
def test_mission_refuses_before_starting_anything(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  runtime: str) -> None:
    code, out, err = run(capsys, "mission", _l8_scenario(tmp_path), "--runtime", runtime, "--max-memory", "4G")
    assert code == 2 and out == ""
    line = _refusal(err, "4.0 GiB")
    assert line.count("GiB") >= 3 and "each of the 3 agents" in line  # the coordinator's share and each agent's


def test_a_hand_started_agent_refuses_before_connecting(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "agent", _l8_scenario(tmp_path), "--id", "1", "--connect", "tcp/127.0.0.1:9",
                       "--max-memory", "4G")
    assert code == 2
    assert "agent 1's planning for 3 UAVs at look-ahead 8" in _refusal(err, "4.0 GiB")


def test_a_plane_brute_force_is_checked_on_its_candidates(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = write(tmp_path, "plane.toml", """
        [plane]
        k = 30
        [plane.random]
        seed = 3
        n_vehicles = 4
        n_threats = 6
        n_targets = 10
        """)
    # Building the candidates fits in 4 MiB; the brute force's partial plans, counted on them, do not.
    code, out, err = run(capsys, "simulate", scenario, "-a", "brute-force", "--max-memory", "4M")
    assert code == 2 and out == ""
    line = one_line_error(err)
    assert "brute-force over 4 candidate sets of up to 30 candidates" in line and "4.0 MiB allowed" in line
    code, out, _ = run(capsys, "simulate", scenario, "-a", "brute-force", "--max-memory", "1G")
    assert code == 0


def test_a_sweep_run_over_the_limit_is_a_row_with_its_error(tmp_path: Path) -> None:
    shutil.copy(EXAMPLES / "field.csv", tmp_path / "field.csv")
    shutil.copy(EXAMPLES / "scenario.toml", tmp_path / "scenario.toml")
    (tmp_path / "experiment.toml").write_text('scenario = "scenario.toml"\n[axes]\nseed = [0]\n')
    spec = load_experiment(tmp_path / "experiment.toml").runs()[0]
    row = fly_run(replace(spec, memory=MemoryLimit(1 << 20, "--max-memory")))
    assert row["error"].startswith("MemoryLimitError: a mission of optimal for 4 UAVs at look-ahead 3")
    assert row["team_return"] is None and row["key"] == spec.key


def test_running_out_of_memory_all_the_same_is_one_line(monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    def exhausted(*args: object) -> None:
        raise MemoryError("Unable to allocate 9.31 GiB for an array with shape (1249661952,) and data type int64")

    monkeypatch.setattr(cli, "solve", exhausted)
    code, out, err = run(capsys, "plan", EXAMPLES / "problem.json", "--max-memory", "1G")
    assert code == 2 and out == ""
    line = one_line_error(err)
    assert line.startswith("coopsearch: error: out of memory: Unable to allocate 9.31 GiB") and "look-ahead" in line


def test_a_sweep_goes_on_past_a_run_over_the_limit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from coordinator.experiments import read_table

    shutil.copy(EXAMPLES / "field.csv", tmp_path / "field.csv")
    shutil.copy(EXAMPLES / "scenario.toml", tmp_path / "scenario.toml")
    (tmp_path / "experiment.toml").write_text('scenario = "scenario.toml"\n[axes]\nseed = [0, 1]\n')
    code, out, err = run(capsys, "sweep", tmp_path / "experiment.toml", "--out", tmp_path / "out", "--no-dask",
                         "--max-memory", "1M")
    assert code == 0 and "2 failed" in out, err
    rows = read_table(tmp_path / "out")
    assert all(r["error"].startswith("MemoryLimitError") and "1.0 MiB allowed" in r["error"] for r in rows)
