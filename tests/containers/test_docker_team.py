"""Missions in Docker containers: the same flights as the process runtime, nothing left behind."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from conftest import TEST_IMAGE

from coordinator.mission import DockerTeam, SpawnedTeam, run_mission
from coordinator.mission.docker_engine import MISSION_LABEL
from netsim.messages import PROTOCOL_ALGORITHMS
from scenario import load_scenario
from scenario.world import team_world

pytestmark = pytest.mark.containers

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "scenario.toml"
#: Stages of the flights that compare runtimes: enough for every protocol's rounds and range drops.
STAGES = 10


def _leftovers(client: Any, mission: str) -> list[str]:
    label = f"{MISSION_LABEL}={mission}"
    return ([c.attrs["Names"][0].lstrip("/") for c in client.containers.list(all=True, filters={"label": label}, sparse=True)]
            + [n.name for n in client.networks.list(filters={"label": label})])


@pytest.mark.parametrize("algorithm", PROTOCOL_ALGORITHMS)
def test_a_container_mission_flies_as_the_process_runtime_and_the_centralised_plan(docker_image: Any, algorithm: str,
                                                                                    tmp_path: Path) -> None:
    from _rrd import read_recording

    from coordinator.recording.session import MissionRecording
    from coordinator.recording.target import RecordTarget

    scenario = load_scenario(SCENARIO)
    assert team_world(scenario).n_vehicles == 4
    # One of the flights is recorded, the agents' own views too (written through a writable mount).
    rrd = tmp_path / "containers.rrd"
    recorder = MissionRecording(RecordTarget(rrd, agents=True, recording_id="containers-test"), algorithm) \
        if algorithm == "optimal" else None
    in_containers = run_mission(scenario, algorithm, team=DockerTeam(image=TEST_IMAGE), seed=3, stages=STAGES,
                                recorder=recorder).to_json()
    if recorder is not None:
        rec = read_recording(rrd)
        assert [r.recording_id for r in rec.recordings] == ["containers-test"]
        lateral = rec.by_stage("world/uavs", "lateral")
        assert [list(lateral[k]) for k in range(STAGES + 1)] == in_containers["trajectory"]
        for n in range(4):
            assert [r["stage"] for r in rec.rows(f"agents/{n}/position")] == list(range(STAGES)), n
    as_processes = run_mission(scenario, algorithm, team=SpawnedTeam(), seed=3, stages=STAGES).to_json()
    assert in_containers["processes"]["runtime"] == "docker"
    assert in_containers["matches_centralised"], in_containers["first_divergence"]
    assert in_containers["trajectory"] == in_containers["centralised"]["trajectory"]
    for key in ("trajectory", "team_return", "matches_centralised", "violations"):
        assert in_containers[key] == as_processes[key], key
    assert in_containers["messages"]["totals"]["dropped_range"] == as_processes["messages"]["totals"]["dropped_range"]
    assert _leftovers(docker_image, in_containers["mission"]) == []


def _fly_with(tmp_path: Path, schedule: str, docker_image: Any, stages: int) -> dict[str, Any]:
    faults = tmp_path / "faults.toml"
    faults.write_text(schedule)
    report = run_mission(load_scenario(SCENARIO), "optimal", team=DockerTeam(image=TEST_IMAGE), faults=faults,
                         period_s=0.5, budget_s=1.0, stages=stages).to_json()
    assert report["violations"] == []
    assert _leftovers(docker_image, report["mission"]) == []
    return report


def _events(report: dict[str, Any]) -> list[tuple[int, str]]:
    return [(e["stage"], e["event"]) for e in report["faults"]["coordinator"]]


def test_a_crashed_container_is_killed_and_a_new_one_rejoins(docker_image: Any, tmp_path: Path) -> None:
    report = _fly_with(tmp_path, '[[fault]]\nkind = "crash"\nagent = 2\nfrom_stage = 3\nuntil_stage = 6\n', docker_image, 10)
    events = _events(report)
    assert any(k == 3 and "agent 2 crashed (container" in e for k, e in events), events
    assert any(k == 6 and "agent 2 restarted (container" in e for k, e in events), events
    assert (6, "agent 2 rejoined") in events
    assert report["processes"]["restarted"] == [f"coopsearch-{report['mission']}-agent-2-r1"]
    flown = report["contingency_stages"]["2"]
    assert {3, 4, 5} <= set(flown) and max(flown) < 9  # it plans again after its window


def test_a_disconnected_agent_flies_its_contingency_and_plans_again_once_back(docker_image: Any,
                                                                             tmp_path: Path) -> None:
    report = _fly_with(tmp_path, '[[fault]]\nkind = "disconnect"\nagent = 1\nfrom_stage = 4\nuntil_stage = 9\n',
                       docker_image, 14)
    events = _events(report)
    assert any(k == 4 and e.startswith("agent 1 disconnected (container") for k, e in events), events
    assert any(k == 9 and e.startswith("agent 1 reconnected") for k, e in events), events
    rejoined = [k for k, e in events if e == "agent 1 rejoined"]
    assert rejoined and rejoined[0] >= 9, events
    flown = set(report["contingency_stages"]["1"])
    assert set(range(4, 9)) <= flown and 13 not in flown  # it plans again
    assert {int(k) for k in report["missing_commits"]} >= set(range(4, 9))
    assert report["faults"]["applied"][0]["kind"] == "disconnect"


def test_a_netsim_outage_grounds_the_team_on_contingencies_and_planning_resumes(docker_image: Any,
                                                                                tmp_path: Path) -> None:
    report = _fly_with(tmp_path, '[[fault]]\nkind = "disconnect"\nnetsim = true\nfrom_stage = 4\nuntil_stage = 7\n',
                       docker_image, 12)
    events = _events(report)
    assert any(k == 4 and e.startswith("the netsim disconnected") for k, e in events), events
    assert any(k == 7 and e.startswith("the netsim reconnected") for k, e in events), events
    for agent in range(4):
        flown = set(report["contingency_stages"][str(agent)])
        assert set(range(4, 7)) <= flown and 11 not in flown, (agent, sorted(flown))
        assert any(e == f"agent {agent} rejoined" and k >= 7 for k, e in events), events


def _cli(*args: str) -> tuple[int, str]:
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "coordinator.cli", "mission", str(SCENARIO), "--runtime", "docker", *args],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    return p.returncode, p.stderr


def test_a_missing_image_is_refused_with_how_to_build_it(docker_image: Any) -> None:
    status, err = _cli("--image", "coopsearch:no-such-tag")
    assert status == 2
    assert err.strip().count("\n") == 0 and "Traceback" not in err
    assert "image coopsearch:no-such-tag not found: build it with `make image`" in err


def test_an_image_of_another_version_is_refused_naming_both(docker_image: Any) -> None:
    import io

    from coordinator.mission.docker_engine import project_version

    dockerfile = f"FROM {TEST_IMAGE}\nLABEL org.coopsearch.version=0.0.1 org.coopsearch.wire=1\n"
    docker_image.images.build(fileobj=io.BytesIO(dockerfile.encode()), tag="coopsearch-test:other-version", rm=True)
    try:
        status, err = _cli("--image", "coopsearch-test:other-version")
    finally:
        docker_image.images.remove("coopsearch-test:other-version", force=True)
    assert status == 2 and err.strip().count("\n") == 0, err
    assert "is coopsearch 0.0.1 (wire 1)" in err and f"this coordinator is coopsearch {project_version()}" in err


def test_a_killed_coordinators_containers_exit_and_the_next_mission_removes_them(docker_image: Any) -> None:
    import signal
    import subprocess
    import sys
    import time

    from coordinator.mission.docker_engine import sweep_leftovers

    p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "mission", str(SCENARIO), "--runtime", "docker",
                          "--image", TEST_IMAGE, "--period", "1", "--mission", "killedcoord"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while len(_leftovers(docker_image, "killedcoord")) < 6 and time.monotonic() < deadline:  # 5 containers, a network
            time.sleep(0.2)
        assert len(_leftovers(docker_image, "killedcoord")) == 6
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    label = f"{MISSION_LABEL}=killedcoord"
    deadline = time.monotonic() + 30  # their stdin closed with the coordinator: each part exits by itself
    while docker_image.containers.list(filters={"label": label}, sparse=True) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert docker_image.containers.list(filters={"label": label}, sparse=True) == []  # none still running
    removed = sweep_leftovers(docker_image)  # what the next mission does first
    assert "coopsearch-killedcoord" in removed
    assert _leftovers(docker_image, "killedcoord") == []


def test_a_live_crash_kills_the_container_and_a_new_one_rejoins(docker_image: Any, tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    import json
    import os
    import subprocess
    import sys
    import time

    from coordinator.cli import main
    from coordinator.mission import registry

    runtime = tmp_path / "runtime"
    runtime.mkdir(mode=0o700)
    monkeypatch.setenv("COOPSEARCH_RUNTIME_DIR", str(runtime))
    p = subprocess.Popen([sys.executable, "-m", "coordinator.cli", "mission", str(SCENARIO), "--runtime", "docker",
                          "--image", TEST_IMAGE, "--stages", "14", "--period", "0.4", "--deadline", "0.5", "--json",
                          "--mission", "livecrash"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=ROOT, env={**os.environ, "COOPSEARCH_RUNTIME_DIR": str(runtime)})
    try:
        deadline = time.monotonic() + 60
        while not any(d["mission"] == "livecrash" for d in registry.running()):
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()[1][-2000:]
            time.sleep(0.1)
        assert main(["fault", "livecrash", "crash", "2", "--for-stages", "3"]) == 0
        out = capsys.readouterr().out
        first = int(out.split("from stage ")[1].split()[0])
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, stderr[-2000:]
    report = json.loads(stdout)
    events = [(e["stage"], e["event"]) for e in report["faults"]["coordinator"]]
    assert any(k == first and e.startswith("agent 2 crashed (container") for k, e in events), events
    assert any(k == first + 3 and e.startswith("agent 2 restarted (container") for k, e in events), events
    assert (first + 3, "agent 2 rejoined") in events
    assert report["violations"] == []
    assert _leftovers(docker_image, "livecrash") == []

