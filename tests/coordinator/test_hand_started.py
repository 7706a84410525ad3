"""Parts started by hand (``coopsearch netsim`` / ``coopsearch agent``), as a team spread over
machines runs: the same report as a spawned mission, in both worlds, mission after mission."""

from __future__ import annotations

import os
import select
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from _cli import one_line_error
from _wait import wait_until

from coordinator.cli import main
from coordinator.mission import HandStartedTeam, SpawnedTeam, run_mission
from netsim.zenoh_transport import free_tcp_port
from scenario import load_scenario

pytestmark = pytest.mark.processes

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
MISSION = "handstart"
KEY = "5f" * 32
#: What must not differ between two flights of the same mission. Timings and pids aside, so may
#: the message counts: an acknowledgement goes on its own only where the answer that implies it is
#: slow, and a message is sent again where its acknowledgement is slow, both as the scheduler has it.
COMPARED = ("trajectory", "choices", "matches_centralised")
#: A mission counted on top of the one before sends at least twice what a fresh one does. The
#: timing-dependent part (retransmissions, acknowledgements sent on their own) is a few messages
#: on a loaded machine: a few per cent of a lattice mission, but a third of the plane's one-stage
#: mission of about ten. The bound lies between the two.
SAME_TRAFFIC = 1.75


def _coopsearch(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "coordinator.cli", *args, "--watch-stdin"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=ROOT)


def _stop(procs: list[subprocess.Popen[str]]) -> list[int]:
    for p in procs:
        if p.stdin is not None:
            p.stdin.close()
    return [p.wait(timeout=30) for p in procs]


@contextmanager
def _netsim(scenario: Path, key_file: Path) -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    p = _coopsearch("netsim", str(scenario), "--listen", endpoint, "--mission", MISSION, "--key-file", str(key_file))
    try:
        ready, _, _ = select.select([p.stdout], [], [], 30)
        line = p.stdout.readline() if ready else ""  # type: ignore[union-attr]
        assert line.startswith("READY"), (line, p.stderr.read() if p.poll() is not None else "")  # type: ignore[union-attr]
        yield endpoint
    finally:
        _stop([p])


def _fly_by_hand(scenario: Path, endpoint: str, key_file: Path, algorithm: str, stages: int) -> dict[str, Any]:
    n = load_scenario(scenario)
    count = n.team.n_vehicles if n.team is not None else 3
    agents = [_coopsearch("agent", "--id", str(i), "--connect", endpoint, "--mission", MISSION, "--key-file",
                          str(key_file), str(scenario)) for i in range(count)]
    try:
        report = run_mission(n, algorithm, team=HandStartedTeam(endpoint, mission=MISSION, key_file=str(key_file)),
                             stages=None if n.world == "plane" else stages, ready_timeout_s=60.0)
    finally:
        codes = _stop(agents)
    assert all(c == 0 for c in codes), codes
    return report.to_json()


def _compared(report: dict[str, Any]) -> dict[str, Any]:
    out = {k: report[k] for k in COMPARED if k in report}
    totals = report["messages"]["totals"]
    out["dropped"] = (totals["dropped_range"], totals["dropped_fault"])
    out["kinds"] = {stage: sorted(kinds) for stage, kinds in report["messages_by_kind"]["per_stage"].items()}
    return out


def _assert_same_mission(report: dict[str, Any], fresh: dict[str, Any]) -> None:
    assert _compared(report) == _compared(fresh)
    sent, fresh_sent = report["messages"]["totals"]["sent"], fresh["messages"]["totals"]["sent"]
    assert fresh_sent <= sent * SAME_TRAFFIC and sent <= fresh_sent * SAME_TRAFFIC, (sent, fresh_sent)


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    path = tmp_path / "mission.key"
    path.write_text(KEY + "\n")
    path.chmod(0o600)
    return path


def test_a_netsim_reused_across_missions_reports_each_as_a_fresh_one(key_file: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Three missions on one hand-started netsim: each reports what a spawned mission
    (a fresh netsim) does — no counts carried over, no positions of the mission before."""
    scenario = EXAMPLES / "scenario.toml"
    stages = 6
    monkeypatch.setenv("COOPSEARCH_KEY", KEY)
    fresh = run_mission(load_scenario(scenario), "best-leader", team=SpawnedTeam(), stages=stages,
                        mission=MISSION).to_json()
    assert fresh["messages"]["totals"]["dropped_range"] == 0
    with _netsim(scenario, key_file) as endpoint:
        for _ in range(3):
            report = _fly_by_hand(scenario, endpoint, key_file, "best-leader", stages)
            _assert_same_mission(report, fresh)


def test_a_plane_team_starts_by_hand_and_reports_as_when_spawned(key_file: Path) -> None:
    """``coopsearch netsim PLANE.toml`` takes the team from the plane world (Euclidean range)."""
    scenario = EXAMPLES / "plane.toml"
    fresh = run_mission(load_scenario(scenario), "optimal", team=SpawnedTeam(), mission=MISSION).to_json()
    assert fresh["matches_centralised"] and fresh["messages"]["totals"]["dropped_range"] == 0
    with _netsim(scenario, key_file) as endpoint:
        report = _fly_by_hand(scenario, endpoint, key_file, "optimal", 1)
    _assert_same_mission(report, fresh)


def _agents_up(endpoint: str) -> Callable[[], set[int]]:
    from netsim import keys
    from netsim.zenoh_transport import client_config, open_session

    session = open_session(client_config(endpoint), retry_s=10)

    def up() -> set[int]:
        found = set()
        for reply in session.liveliness().get(keys.alive_all(MISSION, "agent"), timeout=1.0):
            if reply.ok is not None:
                found.add(keys.parse_alive(str(reply.ok.key_expr))[1])
        return found

    up.close = session.close  # type: ignore[attr-defined]
    return up


def test_a_mission_waiting_for_agents_started_by_hand_names_the_missing_one(
        key_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Three of the four agents up: ``mission --no-spawn --wait 5`` gives up after 5 s naming
    the fourth (exit status 1, one line)."""
    scenario = EXAMPLES / "scenario.toml"
    with _netsim(scenario, key_file) as endpoint:
        agents = [_coopsearch("agent", "--id", str(i), "--connect", endpoint, "--mission", MISSION, "--key-file",
                              str(key_file), str(scenario)) for i in range(3)]
        up = _agents_up(endpoint)
        try:
            wait_until(lambda: up() == {0, 1, 2}, 60, "agents 0-2 up")
            code = main(["mission", str(scenario), "--no-spawn", "--connect", endpoint, "--mission", MISSION,
                         "--key-file", str(key_file), "--wait", "5", "--json"])
        finally:
            up.close()  # type: ignore[attr-defined]
            _stop(agents)
    out, err = capsys.readouterr()
    assert code == 1 and out == ""
    assert one_line_error(err) == "coopsearch: error: agent 3 did not come up within 5 s (no liveliness token)"


def test_an_agent_started_with_another_mission_s_key_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Each part with its own file of ``coopsearch keys generate``, but agent 3's of another
    generation: its Hello is refused, and the error says the netsim refused its messages for
    their MAC: its key differs."""
    scenario = EXAMPLES / "scenario.toml"
    n = load_scenario(scenario).team.n_vehicles
    assert main(["keys", "generate", str(n), str(tmp_path / "keys")]) == 0
    assert main(["keys", "generate", str(n), str(tmp_path / "other")]) == 0
    capsys.readouterr()
    with _netsim(scenario, tmp_path / "keys" / "netsim.key") as endpoint:
        agents = [_coopsearch("agent", "--id", str(i), "--connect", endpoint, "--mission", MISSION, "--key-file",
                              str(tmp_path / ("other" if i == n - 1 else "keys") / f"agent-{i}.key"), str(scenario))
                  for i in range(n)]
        up = _agents_up(endpoint)
        try:
            wait_until(lambda: up() == set(range(n)), 60, "every agent up")
            code = main(["mission", str(scenario), "--no-spawn", "--connect", endpoint, "--mission", MISSION,
                         "--key-file", str(tmp_path / "keys" / "coordinator.key"), "--wait", "5", "--json"])
        finally:
            up.close()  # type: ignore[attr-defined]
            _stop(agents)
    out, err = capsys.readouterr()
    assert code == 1 and out == ""
    line = one_line_error(err)
    assert f"agent {n - 1}" in line and "its key differs" in line, line
