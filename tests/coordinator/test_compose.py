"""``coopsearch deploy compose``: the generated document, the mission directory, bad input, and
(with a Docker engine) the mission it flies against the same mission in OS processes."""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import stat
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from _cli import one_line_error, run
from _wait import poll_until

from coordinator.deploy import ComposeConfig, DeployError, compose_document, dump_compose, stack_document
from coordinator.deploy.compose import MISSION_DIR, PART_LABEL
from coordinator.mission.docker_engine import DEFAULT_IMAGE, MISSION_LABEL, container_user

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
RUN = ["docker-compose", "up", "--abort-on-container-exit", "--exit-code-from", "coordinator"]


def _generate(capsys: pytest.CaptureFixture[str], out: Path, *extra: object,
              scenario: Path = EXAMPLES / "scenario.toml") -> dict[str, Any]:
    code, stdout, err = run(capsys, "deploy", "compose", scenario, "--out", out, *extra)
    assert code == 0, err
    assert "compose.yaml" in stdout
    return dict(yaml.safe_load((out / "compose.yaml").read_text()))


# --- the document -------------------------------------------------------------------------


@pytest.mark.unit
def test_the_document_has_the_netsim_an_agent_service_each_and_the_coordinator() -> None:
    doc = compose_document(ComposeConfig(mission="alpha", n_agents=3, stages=7, seed=11))
    services = doc["services"]
    assert list(services) == ["netsim", "agent-0", "agent-1", "agent-2", "coordinator"]
    assert "version" not in doc  # the Compose Specification: read by Compose v1 1.27+ and v2
    assert doc["networks"]["mission"]["name"] == "coopsearch-alpha"
    assert doc["networks"]["mission"]["labels"] == {MISSION_LABEL: "alpha"}
    for name, svc in services.items():
        assert svc["image"] == DEFAULT_IMAGE
        assert svc["labels"] == {MISSION_LABEL: "alpha", PART_LABEL: name}
        assert svc["networks"] == ["mission"]
        assert svc["user"] == "10001:10001"
    netsim = services["netsim"]["command"]
    assert netsim[:2] == ["netsim", "/mission/scenario.toml"]
    assert " ".join(netsim).count("--listen tcp/0.0.0.0:7447 --mission alpha --stages 7 --seed 11") == 1
    assert "--faults" not in netsim
    assert services["netsim"]["healthcheck"]["test"] == ["CMD", "python", "-m", "netsim.health"]
    for i in range(3):
        agent = services[f"agent-{i}"]
        assert agent["command"] == ["agent", "--id", str(i), "--connect", "tcp/netsim:7447", "--mission", "alpha",
                                    "--stages", "7", "--key-file", "/mission/key", "/mission/scenario.toml"]
        assert agent["depends_on"] == {"netsim": {"condition": "service_healthy"}}
        assert agent["entrypoint"][:2] == ["dumb-init", "--"]  # the image's init stays PID 1
    coordinator = services["coordinator"]["command"]
    assert coordinator[:3] == ["mission", "/mission/scenario.toml", "--no-spawn"]
    joined = " ".join(coordinator)
    for words in ("--connect tcp/netsim:7447", "--mission alpha", "--key-file /mission/key", "--algorithm optimal",
                  "--stages 7", "--seed 11", "--report /mission/out/report.json", "--json"):
        assert words in joined
    assert services["coordinator"]["depends_on"]["netsim"] == {"condition": "service_healthy"}


@pytest.mark.unit
def test_every_mount_is_read_only_but_the_coordinators_out_directory() -> None:
    doc = compose_document(ComposeConfig(mission="alpha", n_agents=2, faults=True))
    for name, svc in doc["services"].items():
        mounts = {m["target"]: m for m in svc["volumes"]}
        assert mounts[MISSION_DIR] == {"type": "bind", "source": ".", "target": MISSION_DIR, "read_only": True}
        writable = [t for t, m in mounts.items() if not m["read_only"]]
        assert writable == (["/mission/out"] if name == "coordinator" else []), name
    assert doc["services"]["coordinator"]["volumes"][1]["source"] == "./out"
    assert "--faults" in doc["services"]["netsim"]["command"]
    assert "--faults" in doc["services"]["coordinator"]["command"]


@pytest.mark.unit
def test_no_service_is_given_the_key_in_its_environment_or_command() -> None:
    doc = compose_document(ComposeConfig(mission="alpha", n_agents=2))
    for svc in doc["services"].values():
        assert "environment" not in svc
        words = [*svc["command"], *svc.get("entrypoint", [])]
        assert not any(re.search(r"[0-9a-f]{32}", w) for w in words)
        assert not any("COOPSEARCH_KEY" in w and "FILE" not in w for w in words)


@pytest.mark.unit
def test_the_yaml_reads_back_as_the_document_with_compose_literal_dollars() -> None:
    doc = compose_document(ComposeConfig(mission="alpha", n_agents=2, image="registry.local/coopsearch:0.1.0"))
    text = dump_compose(doc, header="first\nsecond")
    assert text.startswith("# first\n# second\n")
    assert not re.search(r"[{}]|: &|- &|\*id", text)  # block style, no flow maps, no anchors or aliases
    assert yaml.safe_load(text) == doc
    script = doc["services"]["agent-0"]["entrypoint"][4]
    assert "$$@" in script  # Compose turns $$ into the shell's $


@pytest.mark.unit
def test_the_stack_variant_starts_by_retries_and_flies_the_mission_once() -> None:
    cfg = ComposeConfig(mission="alpha", n_agents=2, stages=3)
    compose, stack = compose_document(cfg), stack_document(cfg)
    assert list(stack["services"]) == list(compose["services"])
    for name, svc in stack["services"].items():
        assert "depends_on" not in svc and "restart" not in svc  # the stack's loader refuses or ignores them
        policy = svc["deploy"]["restart_policy"]["condition"]
        assert policy == ("none" if name == "coordinator" else "on-failure")
        assert svc["command"] == compose["services"][name]["command"]
        assert svc["volumes"] == compose["services"][name]["volumes"]
        assert svc["labels"] == compose["services"][name]["labels"]
    assert stack["services"]["netsim"]["deploy"]["endpoint_mode"] == "dnsrr"
    assert stack["networks"] == compose["networks"]


@pytest.mark.unit
def test_a_team_of_no_agents_is_refused() -> None:
    with pytest.raises(DeployError):
        compose_document(ComposeConfig(mission="alpha", n_agents=0))


# --- the mission directory ----------------------------------------------------------------


@pytest.mark.unit
def test_the_directory_holds_the_scenario_its_field_the_faults_and_a_fresh_key(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    faults = tmp_path / "links.toml"
    faults.write_text('[[fault]]\nkind = "link_down"\na = 1\nb = 2\nfrom_stage = 1\nuntil_stage = 3\n')
    out = tmp_path / "m"
    doc = _generate(capsys, out, "--seed", 4, "--faults", faults, "--mission", "bravo", "--algorithm", "best-leader")
    assert (out / "scenario.toml").read_bytes() == (EXAMPLES / "scenario.toml").read_bytes()
    assert (out / "field.csv").read_bytes() == (EXAMPLES / "field.csv").read_bytes()
    assert (out / "faults.toml").read_bytes() == faults.read_bytes()
    key = out / "key"
    assert re.fullmatch(r"[0-9a-f]{64}\n", key.read_text())
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    user, uid = container_user()
    assert key.stat().st_uid == uid and (out / "out").stat().st_uid == uid
    assert all(svc["user"] == user for svc in doc["services"].values())
    assert os.readlink(out / "report.json") == "out/report.json"
    for name in ("compose.yaml", "stack.yaml"):
        assert key.read_text().strip() not in (out / name).read_text()
    assert yaml.safe_load((out / "stack.yaml").read_text())["services"]["netsim"]["deploy"]["endpoint_mode"] == "dnsrr"
    assert "--algorithm best-leader" in " ".join(doc["services"]["coordinator"]["command"])
    assert doc["services"]["netsim"]["labels"][MISSION_LABEL] == "bravo"
    # Two generations, two keys.
    other = tmp_path / "m2"
    _generate(capsys, other, "--mission", "bravo")
    assert (other / "key").read_text() != key.read_text()


@pytest.mark.unit
def test_a_plane_scenario_gets_its_team_from_the_plane_world(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    doc = _generate(capsys, tmp_path / "p", "--mission", "plane1", scenario=EXAMPLES / "plane.toml")
    assert sorted(doc["services"]) == ["agent-0", "agent-1", "agent-2", "coordinator", "netsim"]
    assert "--stages" not in doc["services"]["netsim"]["command"]


@pytest.mark.unit
def test_force_writes_over_a_directory_and_drops_a_stale_report(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "m"
    _generate(capsys, out, "--mission", "one")
    old_key = (out / "key").read_text()
    (out / "out" / "report.json").write_text("{}")
    doc = _generate(capsys, out, "--mission", "two", "--force")
    assert doc["services"]["netsim"]["labels"][MISSION_LABEL] == "two"
    assert (out / "key").read_text() != old_key
    assert not (out / "report.json").exists()  # the link is there, its report is not yet


# --- bad input: one line, exit 2 ----------------------------------------------------------


def _scenario_reading(tmp_path: Path, field: str) -> Path:
    text = (EXAMPLES / "scenario.toml").read_text().replace('field = "field.csv"', f'field = "{field}"')
    path = tmp_path / "sc" / "scenario.toml"
    path.parent.mkdir()
    path.write_text(text)
    return path


@pytest.mark.unit
@pytest.mark.parametrize("case", ["missing", "not-empty", "a-file", "outside", "crash", "mission-name",
                                  "plane-stages", "stages-too-many", "bad-algorithm", "no-out"])
def test_bad_input_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str], tmp_path: Path, case: str) -> None:
    scenario, out, extra = EXAMPLES / "scenario.toml", tmp_path / "m", []
    if case == "missing":
        scenario = tmp_path / "nope.toml"
    elif case == "not-empty":
        out.mkdir()
        (out / "something").write_text("x")
    elif case == "a-file":
        out.write_text("x")
    elif case == "outside":
        (tmp_path / "field.csv").write_bytes((EXAMPLES / "field.csv").read_bytes())
        scenario = _scenario_reading(tmp_path, "../field.csv")
    elif case == "crash":
        extra = ["--faults", EXAMPLES / "faults.toml"]
    elif case == "mission-name":
        extra = ["--mission", "no spaces/please"]
    elif case == "plane-stages":
        scenario, extra = EXAMPLES / "plane.toml", ["--stages", "3"]
    elif case == "stages-too-many":
        extra = ["--stages", "500"]
    elif case == "bad-algorithm":
        extra = ["--algorithm", "brute-force"]
    argv: list[object] = ["deploy", "compose", scenario, *(["--out", out] if case != "no-out" else []), *extra]
    code, stdout, err = run(capsys, *argv)
    assert code == 2, err
    line = one_line_error(err)
    assert line.startswith("coopsearch: error:")
    if case == "outside":
        assert "outside the scenario's directory" in line
    if case == "not-empty":
        assert "--force" in line
    if case == "crash":
        assert "crash" in line
    assert stdout == ""
    if case not in ("not-empty", "a-file"):
        assert not out.exists()


# --- a mission in containers --------------------------------------------------------------

#: What must be equal between the Compose mission and the same one in OS processes (as in
#: tests/coordinator/test_hand_started.py); the message counts may differ by what retransmissions
#: add on a loaded machine, and an answer that is slow to come is preceded by an Ack of its own, so
#: whether a stage carries one depends on the scheduler too.
COMPARED = ("trajectory", "team_return", "choices", "matches_centralised")
SAME_TRAFFIC = 1.25
TIMING_KINDS = {"ack"}


@pytest.fixture
def docker_engine(docker_image: Any) -> Any:
    """The engine's client, with an image of this tree (tests/conftest.py: skipped, or failed on CI, if not)."""
    return docker_image


def _compared(report: dict[str, Any]) -> dict[str, Any]:
    out = {k: report[k] for k in COMPARED if k in report}
    totals = report["messages"]["totals"]
    out["dropped"] = (totals["dropped_range"], totals["dropped_fault"])
    out["kinds"] = {stage: sorted(set(kinds) - TIMING_KINDS)
                    for stage, kinds in report["messages_by_kind"]["per_stage"].items()}
    return out


def _left_behind(client: Any, mission: str) -> list[str]:
    """Containers and networks of ``mission`` (listed without inspecting each, which races their removal)."""
    label = {"label": f"{MISSION_LABEL}={mission}"}
    return ([c["Names"][0] for c in client.api.containers(all=True, filters=label)]
            + [n["Name"] for n in client.api.networks(filters=label)])


@pytest.mark.containers
def test_a_compose_mission_reports_what_the_same_mission_in_processes_does(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, docker_engine: Any) -> None:
    mission = f"compose{secrets.token_hex(3)}"
    out = tmp_path / mission  # the Compose project is named after its directory: one of its own
    seed, stages = 5, 8
    _generate(capsys, out, "--seed", seed, "--stages", stages, "--mission", mission)
    try:
        up = subprocess.run(RUN, cwd=out, capture_output=True, text=True, timeout=300)
    finally:
        subprocess.run(["docker-compose", "down", "-v"], cwd=out, capture_output=True, text=True, timeout=120)
    assert up.returncode == 0, up.stdout[-2000:] + up.stderr[-2000:]
    _assert_reports_as_in_processes(out, seed, stages)
    assert _left_behind(docker_engine, mission) == []


def _assert_reports_as_in_processes(out: Path, seed: int, stages: int) -> None:
    """The report in ``out`` is that of the same mission flown by ``coopsearch mission`` (OS processes)."""
    assert (out / "report.json").is_file()
    report = json.loads((out / "report.json").read_text())
    assert report["processes"]["endpoint"] == "tcp/netsim:7447"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    local = subprocess.run([sys.executable, "-m", "coordinator.cli", "mission", str(EXAMPLES / "scenario.toml"),
                            "--seed", str(seed), "--stages", str(stages), "--json"],
                           capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
    assert local.returncode == 0, local.stderr
    fresh = json.loads(local.stdout)
    assert report["matches_centralised"] is True
    assert _compared(report) == _compared(fresh)
    sent, fresh_sent = report["messages"]["totals"]["sent"], fresh["messages"]["totals"]["sent"]
    assert fresh_sent <= sent * SAME_TRAFFIC and sent <= fresh_sent * SAME_TRAFFIC, (sent, fresh_sent)


@pytest.fixture
def swarm(docker_engine: Any) -> Iterator[Any]:
    """A swarm manager: this engine's, or one made of it for the test (and left afterwards)."""
    if shutil.which("docker") is None:
        pytest.skip("no docker command (docker stack deploy)")
    node = docker_engine.info().get("Swarm", {})
    state = node.get("LocalNodeState")
    if state == "active":
        if not node.get("ControlAvailable"):
            pytest.skip("this engine is a swarm worker, not a manager")
        yield docker_engine
        return
    if state != "inactive":
        pytest.skip(f"this engine's swarm is {state}")
    had_bridge = bool(docker_engine.networks.list(names=["docker_gwbridge"]))
    init = subprocess.run(["docker", "swarm", "init", "--advertise-addr", "127.0.0.1"], capture_output=True, text=True,
                          timeout=120)
    if init.returncode != 0:
        pytest.skip(f"docker swarm init: {init.stderr.strip()}")
    try:
        yield docker_engine
    finally:
        subprocess.run(["docker", "swarm", "leave", "--force"], capture_output=True, text=True, timeout=120)
        if not had_bridge:  # swarm init made it, leaving does not remove it
            subprocess.run(["docker", "network", "rm", "docker_gwbridge"], capture_output=True, text=True, timeout=60)


def _task_state(client: Any, service: str) -> str:
    services = client.services.list(filters={"name": service})
    tasks = services[0].tasks() if services else []
    return str(tasks[0]["Status"]["State"]) if tasks else ""


@pytest.mark.containers
def test_the_stack_variant_flies_the_mission_on_a_swarm(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                             swarm: Any) -> None:
    mission = f"stack{secrets.token_hex(3)}"
    out = tmp_path / mission
    seed, stages = 5, 8
    _generate(capsys, out, "--seed", seed, "--stages", stages, "--mission", mission)
    try:
        deploy = subprocess.run(["docker", "stack", "deploy", "-c", "stack.yaml", mission], cwd=out,
                                capture_output=True, text=True, timeout=120)
        assert deploy.returncode == 0, deploy.stderr
        ended = {"complete", "failed", "rejected", "shutdown", "orphaned"}
        state = poll_until(lambda: (s := _task_state(swarm, f"{mission}_coordinator")) in ended and s, 300)
    finally:
        subprocess.run(["docker", "stack", "rm", mission], capture_output=True, text=True, timeout=120)
        gone = poll_until(lambda: not _left_behind(swarm, mission), 120)
    assert state == "complete", subprocess.run(["docker", "service", "logs", f"{mission}_coordinator"],
                                               capture_output=True, text=True).stderr[-2000:]
    assert gone, _left_behind(swarm, mission)
    # A swarm starts the services in no order: the coordinator is often up before the agents,
    # which retry until the router answers. Started so, stage 0 was seen to go to the autopilot's
    # contingency (every agent holding its neighbours' stage-0 messages for stale), so the flight
    # is checked for being whole and safe here, not for matching the centralised plans as the
    # ordered Compose start-up does.
    report = json.loads((out / "report.json").read_text())
    assert report["stages"] == stages and len(report["trajectory"]) == stages + 1
    assert report["violations"] == [] and report["processes"]["endpoint"] == "tcp/netsim:7447"
