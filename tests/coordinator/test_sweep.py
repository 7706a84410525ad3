"""Sweeps: the experiment file, one run against the same mission flown alone, resume, errors, Dask."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest
from _cli import one_line_error, run

from coordinator.experiments import DaskEngine, LoopEngine, load_experiment, read_table, run_sweep
from coordinator.experiments.runs import RunSpec, fly_run

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: The smallest experiment file, exactly as the format's documentation gives it.
SMALLEST = '''scenario = "scenario.toml"
[axes]
algorithm = ["optimal", "best-leader"]
seed = [0, 1, 2]
loss = [0.0, 0.3]
'''
TIMING = ("wall_s",)


@pytest.fixture
def smallest(tmp_path: Path) -> Path:
    shutil.copy(EXAMPLES / "field.csv", tmp_path / "field.csv")
    # The example scenario, flying 8 of its 20 stages: every row still has losses, commits, a return.
    text = (EXAMPLES / "scenario.toml").read_text()
    (tmp_path / "scenario.toml").write_text(text.replace("stages = 20", "stages = 8", 1))
    path = tmp_path / "experiment.toml"
    path.write_text(SMALLEST)
    return path


def _untimed(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


@pytest.mark.unit
def test_the_smallest_experiment_expands_in_order(smallest: Path) -> None:
    specs = load_experiment(smallest).runs()
    assert [(s.algorithm, s.seed, s.loss) for s in specs] == [
        (a, s, p) for a in ("optimal", "best-leader") for s in (0, 1, 2) for p in (0.0, 0.3)]
    assert len({s.key for s in specs}) == 12
    assert specs[0].faults_toml() is None
    assert specs[1].faults_toml() == '[[fault]]\nkind = "loss"\np = 0.3\n'
    assert load_experiment(smallest).runs() == specs, "the same file gives the same runs"


@pytest.mark.memory
def test_each_row_equals_the_mission_flown_alone(smallest: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "sweep", smallest, "--out", tmp_path / "out", "--no-dask", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["runs"] == 12 and summary["failed"] == 0
    rows = read_table(tmp_path / "out")
    assert [r["index"] for r in rows] == list(range(12))
    for spec, row in zip(load_experiment(smallest).runs(), rows, strict=True):
        argv: list[object] = ["mission", tmp_path / "scenario.toml", "--in-memory", "--algorithm", spec.algorithm,
                              "--seed", spec.seed, "--json"]
        if spec.faults_toml() is not None:
            faults = tmp_path / f"faults-{spec.index}.toml"
            faults.write_text(spec.faults_toml() or "")
            argv += ["--faults", faults]
        code, out, err = run(capsys, *argv)
        assert code == 0, err
        alone = json.loads(out)
        assert row["team_return"] == alone["team_return"]
        assert row["centralised_return"] == alone["centralised"]["team_return"]
        assert row["matches_centralised"] == alone["matches_centralised"]
        assert row["violations"] == len(alone["violations"])
        assert row["messages_sent"] == alone["messages"]["totals"]["sent"]
        assert row["messages_delivered"] == alone["messages"]["totals"]["delivered"]
        assert row["bytes"] == alone["messages"]["totals"]["bytes"]
    assert any(r["messages_dropped"] for r in rows if r["loss"] > 0)
    assert not any(r["messages_dropped"] for r in rows if r["loss"] == 0)
    # The table's figure, from the command line.
    code, _, err = run(capsys, "sweep-plot", tmp_path / "out", "-o", tmp_path / "sweep.png")
    assert code == 0, err
    assert (tmp_path / "sweep.png").stat().st_size > 20_000
    code, _, err = run(capsys, "sweep-plot", tmp_path, "-o", tmp_path / "none.png")
    assert code == 2 and "no sweep table" in one_line_error(err)


class _Interrupted(LoopEngine):
    """A loop that is interrupted (Ctrl-C) after ``after`` runs."""

    def __init__(self, after: int) -> None:
        self.after = after

    def run(self, specs: Sequence[RunSpec], on_row: Callable[[dict[str, Any]], None]) -> None:
        for i, spec in enumerate(specs):
            if i == self.after:
                raise KeyboardInterrupt
            on_row(fly_run(spec))


@pytest.mark.memory
def test_resume_runs_only_the_missing_rows(smallest: Path, tmp_path: Path) -> None:
    specs = load_experiment(smallest).runs()
    with pytest.raises(KeyboardInterrupt):
        run_sweep(specs, tmp_path / "cut", _Interrupted(5))
    assert len(read_table(tmp_path / "cut")) == 5, "Ctrl-C keeps every finished row"
    resumed = run_sweep(specs, tmp_path / "cut", LoopEngine(), resume=True)
    assert (resumed.ran, resumed.skipped) == (7, 5)
    whole = run_sweep(specs, tmp_path / "whole", LoopEngine())
    assert _untimed(read_table(tmp_path / "cut")) == _untimed(read_table(tmp_path / "whole"))
    assert whole.ran == 12
    again = run_sweep(specs, tmp_path / "cut", LoopEngine(), resume=True)
    assert (again.ran, again.skipped) == (0, 12)


@pytest.mark.memory
def test_a_run_that_raises_is_a_row_with_its_error(smallest: Path, tmp_path: Path) -> None:
    good = load_experiment(smallest).runs()[:2]
    broken = RunSpec("this is = not [ a scenario", *[getattr(good[0], f) for f in (
        "algorithm", "seed", "loss", "crash_rate", "link_down_rate", "runtime", "n_vehicles", "lookahead", "stages",
        "comm_range")], index=2, key="broken")
    result = run_sweep([*good, broken], tmp_path / "out", LoopEngine())
    assert result.failed == 1
    rows = read_table(tmp_path / "out")
    assert [r["error"] is None for r in rows] == [True, True, False]
    assert rows[2]["error"].startswith("ScenarioError") and rows[2]["team_return"] is None


@pytest.mark.memory
def test_random_faults_are_drawn_from_the_seed(tmp_path: Path) -> None:
    (tmp_path / "gen.toml").write_text('[generator]\nn_vehicles = 5\nlookahead = 3\nstages = 12\n'
                                       '[axes]\nseed = [4, 5]\ncrash_rate = [0.1]\nlink_down_rate = [0.05]\n')
    specs = load_experiment(tmp_path / "gen.toml").runs()
    assert specs[0].faults_toml() != specs[1].faults_toml()
    assert "crash" in (specs[0].faults_toml() or "") + (specs[1].faults_toml() or "")
    a = run_sweep(specs, tmp_path / "a", LoopEngine()).rows
    b = run_sweep(specs, tmp_path / "b", LoopEngine()).rows
    assert _untimed(a) == _untimed(b)
    assert all(r["error"] is None for r in a) and any(r["contingency_stages"] for r in a)


@pytest.mark.unit
@pytest.mark.parametrize(("text", "needle"), [
    ('scenario = "scenario.toml"\n[axes]\nwind = [1, 2]\n', "unknown axis 'wind'"),
    ('scenario = "scenario.toml"\n[axes]\nseed = []\n', "non-empty list"),
    ('scenario = "scenario.toml"\n[axes]\nloss = [0.1, 1.5]\n', "1.5 is not a probability"),
    ('scenario = "scenario.toml"\n[axes]\nalgorithm = ["greedy"]\n', "'greedy' is not one of"),
    ('scenario = "scenario.toml"\n[axes]\nstages = [30]\n', "stages = 30"),
    ('scenario = "scenario.toml"\n[axes]\nn_vehicles = [40]\n', "n_vehicles = 40"),
    ('scenario = "nowhere.toml"\n[axes]\nseed = [0]\n', "cannot read the scenario"),
    ('[axes]\nseed = [0]\n', "exactly one base"),
    ('scenario = "scenario.toml"\n', "[axes]"),
    ('scenario = "scenario.toml"\nthreads = 4\n[axes]\nseed = [0]\n', "unknown key 'threads'"),
])
def test_a_bad_experiment_is_one_line_before_anything_runs(smallest: Path, tmp_path: Path, text: str, needle: str,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    smallest.write_text(text)
    code, out, err = run(capsys, "sweep", smallest, "--out", tmp_path / "out", "--no-dask")
    assert code == 2
    assert needle in one_line_error(err)
    assert not (tmp_path / "out").exists(), "nothing ran"


@pytest.mark.unit
def test_an_unreachable_scheduler_is_one_line(smallest: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, _, err = run(capsys, "sweep", smallest, "--out", tmp_path / "out", "--scheduler", f"tcp://127.0.0.1:{port}",
                       "--scheduler-timeout", "1")
    assert code == 1  # a runtime failure, not bad input
    assert f"tcp://127.0.0.1:{port}" in one_line_error(err)


@pytest.mark.unit
def test_a_used_output_directory_needs_resume(smallest: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "runs.jsonl").write_text('{"key": "x"}\n')
    code, _, err = run(capsys, "sweep", smallest, "--out", tmp_path / "out", "--no-dask")
    assert code == 2 and "--resume" in one_line_error(err)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """A real ``dask scheduler`` and two ``dask worker`` processes on loopback."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--dashboard-address", ":0", "--no-show"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                           "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.processes
def test_a_local_cluster_and_a_real_scheduler_give_the_loops_table(smallest: Path, tmp_path: Path,
                                                                    dask_cluster: str) -> None:
    specs = load_experiment(smallest).runs()
    local = run_sweep(specs, tmp_path / "local", DaskEngine(workers=2)).rows
    remote = run_sweep(specs, tmp_path / "remote", DaskEngine(scheduler=dask_cluster)).rows
    assert all(r["error"] is None for r in local)
    assert _untimed(remote) == _untimed(local)
    # and the loop's (each of whose rows the memory tests check against the mission flown alone)
    assert _untimed(run_sweep(specs[:4], tmp_path / "loop", LoopEngine()).rows) == _untimed(local[:4])
