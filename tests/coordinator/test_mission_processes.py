"""``coopsearch mission`` with real processes: the netsim/router, N agents and the coordinator.

Every test runs the console script in a subprocess whose environment carries a fresh tag
(``COOPSEARCH_TEST_TAG``). Children inherit it, so the processes of *this* test are found in
``/proc`` by their environment even when other missions run on the machine at the same time;
after the command exits none of them may be alive, and ``finally`` kills (by pid) whatever a
failing test left behind.

Fault-free missions run with a long ``--deadline`` (the retransmission interval is 1 % of it),
so no message is retransmitted and the radio counts are exact: each stage must send what the
identical protocol code sends on the in-memory network, which is at least the documented
beacons and planning messages, each acknowledged (by an Ack or the chain's answer); and the netsim's per-kind counts
(``messages_by_kind``) must show exactly the documented planning messages per stage:
2(N-1) for the chain protocols, 4(N-1) for best leader.
"""

from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _wait import wait_until

from coordinator.central.lattice import simulate
from coordinator.mission import MemoryTeam, run_mission
from scenario import Scenario, load_scenario

pytestmark = pytest.mark.processes

DATA = Path(__file__).resolve().parent / "data"
COOPSEARCH = Path(sys.executable).with_name("coopsearch")
TAG_VAR = "COOPSEARCH_TEST_TAG"
ALGORITHMS = ("optimal", "best-leader", "best-paths")
SCENARIOS = ("mission_n7_l5.toml", "mission_n3_l3_csv.toml", "mission_n5_l4.toml")
#: Radio kinds of the planning round proper, and how many a fault-free stage sends per link.
PLANNING = {
    "optimal": (("chain_forward", "chain_backward"), 2),
    "best-paths": (("chain_forward", "chain_backward"), 2),
    "best-leader": (("leader_sweep", "leader_sums"), 4),
}
#: Stage deadline of fault-free missions: retransmissions (every 1 % of it) never happen.
LONG_DEADLINE = "120"
#: Upper bound on one ``coopsearch mission`` call (a hang fails instead of blocking the suite).
TIMEOUT_S = 180.0


# --------------------------------------------------------------------------- processes


def _tagged(tag: str) -> dict[int, str]:
    """Live (non-zombie) processes whose environment carries ``tag``: pid -> command line."""
    needle = f"{TAG_VAR}={tag}".encode()
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as fh:
                if needle not in fh.read().split(b"\0"):
                    continue
            with open(f"/proc/{entry}/stat") as fh:
                state = fh.read().rsplit(")", 1)[1].split()[0]
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:  # gone meanwhile, or not ours to read
            continue
        if state != "Z":
            found[int(entry)] = cmd
    return found


def _mission_processes(tag: str) -> dict[int, str]:
    """The tagged agent and netsim processes."""
    return {p: c for p, c in _tagged(tag).items() if "agent.main" in c or "netsim.relay" in c}


def _alive(pid: int, tag: str) -> bool:
    """Whether ``pid`` is still a live process of this test (a reused pid is someone else)."""
    return pid in _tagged(tag)


def _kill_tagged(tag: str) -> None:
    """Cleanup after a failure: SIGKILL, by pid, every live process this test started."""
    for pid in _tagged(tag):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


def _env(tag: str) -> dict[str, str]:
    return {**os.environ, TAG_VAR: tag}


@pytest.fixture
def tag():
    """A fresh process tag; every process it marks is killed after the test."""
    t = uuid.uuid4().hex
    try:
        yield t
    finally:
        _kill_tagged(t)


def coopsearch(tag: str, *args: str, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    """Run the console script with the tag in its environment."""
    assert COOPSEARCH.exists(), f"console script not installed next to {sys.executable}"
    return subprocess.run([str(COOPSEARCH), *args], capture_output=True, text=True, timeout=timeout,
                          env=_env(tag), stdin=subprocess.DEVNULL)


def _assert_gone(report: dict[str, Any], tag: str) -> None:
    procs = report["processes"]
    pids = [procs["netsim"], *procs["agents"]]
    assert all(isinstance(p, int) and p > 0 for p in pids), procs
    assert len(set(pids)) == len(pids), procs
    assert [p for p in pids if _alive(p, tag)] == []
    assert _tagged(tag) == {}


# --------------------------------------------------------------------------- checks


def _independent_returns(scenario: Scenario, trajectory: np.ndarray) -> list[float]:
    """``stage_returns`` recomputed from the field (row k+1 at the positions of row k+1)."""
    field = scenario.lattice.field
    out = []
    for k in range(1, trajectory.shape[0]):
        total = 0.0
        for x in trajectory[k]:
            total = total + float(field.rows[k, int(x) - field.x_min])
        out.append(total)
    return out


#: Agent protocol counters that fault-free missions produce normally: a message or an ack
#: arriving after its stage moved on, and the duplicates a retransmission causes.
BENIGN = {"protocol:stale", "protocol:stale_ack", "protocol:duplicate", "protocol:duplicate_ack"}


def _refusals(rejected: dict[str, Any], path: str = "") -> dict[str, int]:
    """Every positive refusal count of ``rejected`` (nested by process kind) but the benign."""
    out = {}
    for key, value in rejected.items():
        if isinstance(value, dict):
            out.update(_refusals(value, f"{path}{key}/"))
        elif value and key not in BENIGN:
            out[f"{path}{key}"] = value
    return out


def _kinds_per_stage(report: dict[str, Any]) -> dict[str, dict[str, int]]:
    kinds = report["messages_by_kind"]
    assert set(kinds) >= {"totals", "per_stage"}, kinds
    return kinds["per_stage"]


def _check_counts(report: dict[str, Any], memory: dict[str, Any], algorithm: str, n: int) -> None:
    stages = report["stages"]
    per = report["messages"]["per_stage"]
    assert len(per) == stages
    kinds, per_link = PLANNING[algorithm]
    planning = per_link * (n - 1)
    mem = memory["messages"]["per_stage"]
    for k, s in enumerate(per):
        # Beacons both ways and the round, each acknowledged by an Ack or by the answer (see
        # implied_acks in tests/agent/test_protocols_memory.py).
        if algorithm == "best-leader":
            implied = (n - 1) * 4 - (n % 2 == 0) + sum(2 * (v + 1) < n - 1 or 2 * v > n - 1 for v in range(n - 1))
        else:
            implied = (n - 1) * (3 + (k < stages - 1))
        floor = 2 * (2 * (n - 1) + planning) - implied
        assert s["dropped_range"] == 0 and s["dropped_fault"] == 0, (k, s)
        assert s["delivered"] == s["sent"], (k, s)
        assert s["bytes"] > 0, (k, s)
        assert s["sent"] >= floor, (k, s, floor)
        if k < stages - 1:
            assert s["sent"] == mem[k]["sent"], (k, s, mem[k])
        else:
            # What agents send after their commit (e.g. acks) may still be on its way when
            # the coordinator reads the netsim's counters at the end of the last stage.
            assert s["sent"] <= mem[k]["sent"], (k, s, mem[k])
    totals = report["messages"]["totals"]
    for c in ("sent", "delivered", "dropped_range", "dropped_fault", "bytes"):
        assert totals[c] == sum(s[c] for s in per), c
    by_kind = _kinds_per_stage(report)
    for k in range(stages):
        got = by_kind.get(str(k), {})
        for kind in kinds:  # every planning kind is used, and no copy was retransmitted
            assert got.get(kind, 0) > 0, (k, kind, got)
        assert sum(got.get(kind, 0) for kind in kinds) == planning, (k, got)
        assert got.get("beacon", 0) == 2 * (n - 1), (k, got)


def _memory_report(scenario: Scenario, algorithm: str) -> dict[str, Any]:
    return run_mission(scenario, algorithm, team=MemoryTeam(algorithm=algorithm), budget_s=float(LONG_DEADLINE)).to_json()


# --------------------------------------------------------------------------- fault-free missions


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("name", SCENARIOS)
def test_mission_matches_centralised(tag: str, name: str, algorithm: str) -> None:
    path = DATA / name
    scenario = load_scenario(path)
    n, stages = scenario.team.n_vehicles, scenario.mission.stages
    before = _mission_processes(tag)
    assert before == {}
    r = coopsearch(tag, "mission", str(path), "--algorithm", algorithm, "--deadline", LONG_DEADLINE, "--json")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    report = json.loads(r.stdout)
    _assert_gone(report, tag)

    assert report["algorithm"] == algorithm and report["transport"] == "zenoh"
    assert report["stages"] == stages
    assert report["matches_centralised"] is True
    assert report["first_divergence"] is None
    traj = np.asarray(report["trajectory"])
    assert traj.shape == (stages + 1, n)
    assert traj[0].tolist() == list(scenario.team.positions)
    cen = report["centralised"]
    assert report["trajectory"] == cen["trajectory"]
    assert report["stage_returns"] == cen["stage_returns"]
    assert report["team_return"] == cen["team_return"]
    # The reference itself: the centralised planner run here, not only the coordinator's copy.
    ref = simulate(scenario, algorithm)
    assert cen["trajectory"] == ref.trajectory.tolist()
    assert report["stage_returns"] == _independent_returns(scenario, traj)
    assert report["contingency_stages"] == {}
    assert report["missing_commits"] == {}
    assert _refusals(report["rejected"]) == {}, report["rejected"]
    lat = report["stage_latency_s"]
    assert len(lat) == stages and all(x is not None and x > 0 for x in lat)
    assert len(report["processes"]["agents"]) == n
    assert report["startup_s"] > 0 and report["wall_s"] > report["startup_s"]
    _check_counts(report, _memory_report(scenario, algorithm), algorithm, n)


def test_stages_beyond_the_file_reach_the_agents(tag: str) -> None:
    """``--stages`` longer than the file's flies on over the extended random field; every
    agent must sense it too (agents load the scenario themselves)."""
    path = DATA / "mission_n5_l4.toml"
    stages = load_scenario(path).mission.stages + 2
    r = coopsearch(tag, "mission", str(path), "--algorithm", "best-paths", "--stages", str(stages),
                   "--deadline", "1", "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    _assert_gone(report, tag)
    assert report["stages"] == stages
    assert report["missing_commits"] == {}
    assert report["contingency_stages"] == {}
    assert report["matches_centralised"] is True


# --------------------------------------------------------------------------- radio range


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_short_comm_range_drops_and_finishes(tag: str, algorithm: str) -> None:
    path = DATA / "mission_short_range.toml"
    scenario = load_scenario(path)
    assert scenario.team.comm_range < scenario.spec.max_separation
    stages = scenario.mission.stages
    r = coopsearch(tag, "mission", str(path), "--algorithm", algorithm, "--deadline", "1", "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    _assert_gone(report, tag)
    msgs = report["messages"]
    assert msgs["totals"]["dropped_range"] > 0
    # Stage 0 starts with vehicles 1 and 2 four apart: out of range in both directions.
    assert msgs["per_stage"][0]["dropped_range"] > 0
    assert len(report["trajectory"]) == stages + 1
    assert len(report["stage_latency_s"]) == stages
    assert _refusals(report["rejected"]) == {}, report["rejected"]


# --------------------------------------------------------------------------- bad input


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


BAD = {
    "malformed TOML": lambda tmp: ["mission", str(_write(tmp / "bad.toml", "[team]\npositions = [1, 2\n"))],
    "spacing outside the band": lambda tmp: ["mission", str(_write(
        tmp / "band.toml",
        "[team]\npositions = [3, 4]\nmin_separation = 1\nmax_separation = 5\n"
        "[lattice]\nlookahead = 2\n[lattice.random]\nseed = 1\nwidth = 10\n[mission]\nstages = 3\n"))],
    "unknown algorithm": lambda tmp: ["mission", str(DATA / "mission_n5_l4.toml"), "--algorithm", "greedy"],
    "stages too long for the field": lambda tmp: ["mission", str(DATA / "mission_n3_l3_csv.toml"),
                                                  "--stages", "100"],
    "missing scenario file": lambda tmp: ["mission", str(tmp / "absent.toml")],
    "non-positive deadline": lambda tmp: ["mission", str(DATA / "mission_n5_l4.toml"), "--deadline", "0"],
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_exit_2_one_line_no_processes(tag: str, tmp_path: Path, case: str) -> None:
    before = _mission_processes(tag)
    r = coopsearch(tag, *BAD[case](tmp_path), "--json", timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stdout == ""
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip("\n").splitlines()
    assert len(lines) == 1 and lines[0].startswith("coopsearch: error: "), r.stderr
    assert _mission_processes(tag) == before == {}
    assert _tagged(tag) == {}


# --------------------------------------------------------------------------- Ctrl-C


def _arg(cmd: str, flag: str) -> str:
    words = cmd.split()
    return words[words.index(flag) + 1]


@pytest.mark.parametrize("target", ["process", "group", "sigterm"])
def test_ctrl_c_mid_mission_reports_the_stages_flown_exits_130_and_leaves_nothing(tag: str, tmp_path: Path,
                                                                                target: str) -> None:
    """SIGINT to the coopsearch process (or, like a terminal's Ctrl-C, to its whole process
    group), or SIGTERM to it, once stage 0 has been flown: the JSON report of the stages flown
    so far, marked interrupted, exit 130, every child gone and its temporary directory too."""

    from netsim import keys
    from netsim.messages import peek_header
    from netsim.zenoh_transport import client_config, open_session

    text = (DATA / "mission_n5_l4.toml").read_text().replace("stages = 10", "stages = 2000")
    path = _write(tmp_path / "long.toml", text)
    proc = subprocess.Popen([str(COOPSEARCH), "mission", str(path), "--algorithm", "best-paths",
                             "--period", "0.05", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, env=_env(tag), start_new_session=True)
    pairs = f"{tempfile.gettempdir()}/coopsearch-pairs-{proc.pid}-*"
    session = None
    try:
        relay = wait_until(lambda: {c for c in _mission_processes(tag).values() if "netsim.relay" in c},
                           60, "the netsim process").pop()
        endpoint, mission = _arg(relay, "--listen"), _arg(relay, "--mission")
        flown = threading.Event()  # stage 1 started: stage 0 is in the records

        def on_stage(sample: Any) -> None:
            if peek_header(sample.payload.to_bytes()).stage >= 1:
                flown.set()

        session = open_session(client_config(endpoint), retry_s=30)
        sub = session.declare_subscriber(keys.control_stage(mission), on_stage)
        assert flown.wait(90), "no stage flown"
        assert len([c for c in _mission_processes(tag).values() if "agent.main" in c]) == 5
        assert glob.glob(pairs), "the mission's pair directory"
        sub.undeclare()
        session.close()
        session = None
        if target == "process":
            os.kill(proc.pid, signal.SIGINT)
        elif target == "group":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert "coopsearch: interrupted" in err and "Traceback" not in err
        report = json.loads(out)
        assert report["interrupted"] is True and 1 <= report["stages"] < 2000
        assert len(report["trajectory"]) == report["stages"] + 1
        assert len(report["centralised"]["trajectory"]) == report["stages"] + 1
        assert _tagged(tag) == {}
        assert glob.glob(pairs) == []
    finally:
        if session is not None:
            session.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
