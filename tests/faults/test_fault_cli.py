"""``coopsearch fault``: argument handling, and live faults injected into a running mission.

The live tests start ``coopsearch mission ... --json --period`` as a subprocess (with a
private mission registry), find it with :func:`coordinator.mission.registry.running` and with
the ``coopsearch fault --list`` console script, inject faults with ``coopsearch fault`` (the
console script's entry point, called in this process: an interpreter start and its imports
take seconds on a loaded machine while the mission flies on), and check the mission's final
report: the netsim logged each command, applied the fault at the stage boundary it printed,
the team split where it should, no separation violation, no agent disturbed by the command
itself.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import secrets
import select
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from _process_common import MissionRun, coopsearch, lattice_files
from _wait import wait_until

from coordinator.cli.app import main
from coordinator.cli.fault_commands import build_command, current_stage
from coordinator.mission import registry
from netsim import messages as m

pytestmark = pytest.mark.processes

# --------------------------------------------------------------------------- arguments


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["fault", *argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def private_registry(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "runtime"
    d.mkdir(mode=0o700)
    monkeypatch.setenv("COOPSEARCH_RUNTIME_DIR", str(d))
    return d


@pytest.mark.parametrize("argv,fragment", [
    ([], "expected MISSION ACTION"),
    (["m"], "expected MISSION ACTION"),
    (["m", "frob"], "unknown action 'frob'"),
    (["m", "link-down", "1"], "link-down: expected A B"),
    (["m", "link-down", "1", "x"], "B: expected an agent index"),
    (["m", "link-down", "2", "2"], "two different agents"),
    (["m", "link-down", "-1", "2"], "expected an agent index >= 0"),
    (["m", "loss", "1.5"], "probability in [0, 1]"),
    (["m", "loss", "nan"], "probability in [0, 1]"),
    (["m", "delay", "-0.1"], "finite number >= 0"),
    (["m", "duplicate", "0.5", "0.2"], "duplicate: expected P"),
    (["m", "partition", "0,1"], "partition: expected GROUP"),
    (["m", "partition", "0,1", ","], "empty group"),
    (["m", "link-down", "1", "2", "--jitter", "0.1"], "--jitter applies to delay only"),
    (["m", "loss", "0.1", "--one-way"], "--one-way applies to link-down, and to one link"),
    (["m", "partition", "0", "1", "--link", "0", "1"], "--link applies to loss"),
    (["m", "link-up", "1", "2", "--for-stages", "2"], "acts at once"),
    (["m", "clear", "x", "--name", "y"], "give the name once"),
    (["m", "loss", "0.1", "--now", "--from-stage", "3"], "exclude each other"),
    (["m", "loss", "0.1", "--for-stages", "0"], "positive integer"),
    (["m", "loss", "0.1", "--for-stages", "2", "--until-stage", "5"], "not allowed with"),
    (["m", "loss", "0.1", "--timeout", "0"], "--timeout"),
    (["--list", "m"], "--list takes no MISSION"),
    (["m", "crash"], "crash: expected AGENT"),
    (["m", "crash", "x"], "AGENT: expected an agent index"),
])
def test_bad_arguments_exit_2_with_one_line(capsys: pytest.CaptureFixture[str], private_registry: Path,
                                            argv: list[str], fragment: str) -> None:
    code, out, err = _run(capsys, *argv)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert fragment in lines[0], lines[0]


def test_no_such_mission_exits_1(capsys: pytest.CaptureFixture[str], private_registry: Path) -> None:
    code, out, err = _run(capsys, "nosuch", "link-down", "1", "2")
    assert code == 1 and out == ""
    assert err.strip().splitlines() == [
        "coopsearch: error: no running mission named 'nosuch' on this machine (running: none)"]


def test_list_without_missions(capsys: pytest.CaptureFixture[str], private_registry: Path) -> None:
    assert _run(capsys, "--list") == (0, "no running missions\n", "")


def _ns(action: str, *values: str, **opts: Any) -> argparse.Namespace:
    base = dict(action=action, values=list(values), link=None, one_way=False, jitter=None, gap=None, loss_good=None,
                loss_bad=None, name=None, for_stages=None, until_stage=None, from_stage=None, now=False)
    return argparse.Namespace(**{**base, **opts})


def test_requests_name_their_faults() -> None:
    r = build_command(_ns("link-down", "3", "2", one_way=True))
    assert (r.action, r.spec) == ("add", {"kind": "link_down", "a": 3, "b": 2, "bidirectional": False,
                                          "name": "link-2-3"})
    assert build_command(_ns("link-up", "2", "3")).names == ["link-2-3"]  # the same name whatever the order
    assert build_command(_ns("partition", "0,1,2", "3,4")).spec == {"kind": "partition", "groups": [[0, 1, 2], [3, 4]],
                                                                    "name": "partition"}
    assert build_command(_ns("loss", "0.3", link=["4", "1"])).spec == {"kind": "loss", "p": 0.3, "a": 4, "b": 1,
                                                                      "name": "loss-1-4"}
    assert build_command(_ns("delay", "0.2", jitter=0.1, name="d")).spec == {"kind": "delay", "delay_s": 0.2,
                                                                            "jitter_s": 0.1, "name": "d"}
    assert build_command(_ns("duplicate", "0.5")).spec["name"] == "duplicate"
    assert build_command(_ns("clear")).names == [""]
    assert build_command(_ns("clear", "loss")).names == ["loss"]


def test_current_stage_is_the_latest_the_netsim_saw() -> None:
    assert current_stage({}) == -1
    assert current_stage({"per_stage": {"0": {}, "4": {}}, "kinds": {"per_stage": {"3": {}}},
                          "applied": [{"stage": 2}]}) == 4


# --------------------------------------------------------------------------- live


def _wait_registered(mission: str, run: MissionRun, timeout_s: float = 60.0) -> dict[str, Any]:
    """The mission's registry entry, once its file appears (written when stage 0 starts)."""

    def entry() -> dict[str, Any] | None:
        assert run.proc is not None and run.proc.poll() is None, run.proc.communicate()[1][-2000:]
        return next((d for d in registry.running() if d["mission"] == mission), None)

    return wait_until(entry, timeout_s, f"mission {mission} in the registry")


class _Stats:
    """The netsim's statistics of a running mission, read the way ``coopsearch fault`` reads
    them: a Zenoh session without a liveliness token (a token would disturb the agents)."""

    def __init__(self, entry: dict[str, Any]) -> None:
        from netsim.zenoh_transport import client_config, open_session

        self.mission = entry["mission"]
        self.key = bytes.fromhex(entry["key"]) if entry.get("key") else None
        self.session = open_session(client_config(entry["endpoint"]), 10.0)

    def __call__(self) -> dict[str, Any]:
        from netsim.zenoh_transport import query_stats

        return query_stats(self.session, self.mission, 2.0, self.key)

    def close(self) -> None:
        self.session.close()


def _link_sent(stats: dict[str, Any], a: int, b: int) -> int:
    """Radio messages offered on the link ``a``-``b``, both ways."""
    return sum(stats["per_link"].get(k, {}).get("sent", 0) for k in (f"{a}->{b}", f"{b}->{a}"))


def _cli(*argv: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run([*coopsearch(), "fault", *argv], capture_output=True, text=True, env=env, timeout=60)


def _from_stage(line: str) -> int:
    m = re.search(r"from stage (\d+)", line)
    assert m, line
    return int(m.group(1))


def test_live_faults_reach_a_running_mission(tmp_path: Path, private_registry: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    n, stages = 5, 18
    scenario = lattice_files(tmp_path, n, stages=stages, seed=3)
    run = MissionRun(scenario, stages=stages, deadline_s=0.5, period_s=0.5, tag="cli", runtime_dir=private_registry)
    stats = None
    try:
        run.start()
        stats = _Stats(_wait_registered(run.mission, run))
        listed = _cli("--list", env=run.env)
        assert listed.returncode == 0 and run.mission in listed.stdout, listed
        code, out, err = _run(capsys, run.mission, "link-down", "1", "2", "--for-stages", "3")
        assert code == 0 and err == "", err
        assert len(out.splitlines()) == 1
        s1 = _from_stage(out)
        assert f"until stage {s1 + 3}" in out
        code, out, err = _run(capsys, run.mission, "loss", "0.3", "--link", "3", "4", "--now")
        assert code == 0 and "'loss-3-4'" in out, err
        lossy_from = _link_sent(stats(), 3, 4)  # the netsim applied it: routed under it from here
        # An explicit window two stages after the first fault's, and ahead of the stage the
        # netsim is in when it is injected (wherever the mission has got to by then).
        s2 = max(s1 + 5, current_stage(stats()) + 3)
        code, out, err = _run(capsys, run.mission, "link-down", "4", "3", "--one-way", "--from-stage", str(s2),
                              "--until-stage", str(s2 + 2))
        assert code == 0 and _from_stage(out) == s2, err
        code, out, err = _run(capsys, run.mission, "link-down", "1", str(n))
        assert code == 2 and "out of range" in err, err
        # the loss in effect on traffic before it is cleared: the link carried some under it
        wait_until(lambda: _link_sent(stats(), 3, 4) > lossy_from, 60, "traffic on link 3-4 under the loss")
        code, out, err = _run(capsys, run.mission, "clear", "loss-3-4")
        assert code == 0, err
        assert s2 + 2 < stages, f"the mission was at stage {s2 - 3} when the last fault was injected"
        report = run.wait(timeout_s=120)
        stray = run.stray()
    finally:
        if stats is not None:
            stats.close()
        run.cleanup()
    assert not stray, stray
    faults = report["faults"]
    cmds = faults["commands"]
    assert [c.get("action") for c in cmds] == ["add", "add", "add", "clear"], cmds
    assert json.loads(cmds[0]["argument"]) == {"kind": "link_down", "a": 1, "b": 2, "bidirectional": True,
                                               "name": "link-1-2", "from_stage": s1, "until_stage": s1 + 3}
    assert cmds[3]["argument"] == "loss-3-4"
    events = {(e["name"], e["event"]): e["stage"] for e in faults["applied"]}
    assert events[("link-1-2", "start")] == s1 and events[("link-1-2", "end")] == s1 + 3
    assert events[("link-3-4", "start")] == s2 and events[("link-3-4", "end")] == s2 + 2
    assert ("loss-3-4", "end") in events
    for seg in report["segments"]:
        k = seg["stage"]
        cuts = [s[1] for s in seg["segments"][:-1]]
        want = [1] if s1 <= k < s1 + 3 else [3] if s2 <= k < s2 + 2 else []
        assert cuts == want, (k, seg)
    assert report["violations"] == []
    # The command itself disturbs nobody: no agent missed a commit or was rejoined (the mission
    # starts only once every agent has said Hello, so no startup Hello can read as a restart).
    assert report["missing_commits"] == {}
    assert faults["coordinator"] == [], faults["coordinator"]


def test_a_second_coordinator_node_does_not_disturb_the_agents(tmp_path: Path, private_registry: Path) -> None:
    """Minimal reproducer: connect a ZenohTransport as Node.coordinator(1) for a moment, mid-mission."""
    from netsim.transport import Node
    from netsim.zenoh_transport import ZenohTransport

    scenario = lattice_files(tmp_path, 4, stages=8, seed=1)
    run = MissionRun(scenario, stages=8, deadline_s=0.5, period_s=0.3, tag="two", runtime_dir=private_registry)
    try:
        run.start()
        entry = _wait_registered(run.mission, run)
        heard: list[str] = []
        with ZenohTransport(run.mission, Node.coordinator(1), entry["endpoint"], lambda ch, p: heard.append(ch)) as tr:
            # connected mid-mission: its token is up (the router lists it), and the running
            # mission's traffic reaches it (an agent's commit)
            wait_until(lambda: ("coordinator", 1) in tr.peers(), 30, "the second coordinator's token")
            assert tr.run(until=lambda: "commit" in heard, timeout=30), "no commit heard: the mission was over"
        report = run.wait(timeout_s=120)
    finally:
        run.cleanup()
    assert report["missing_commits"] == {}, report["missing_commits"]
    assert report["faults"]["coordinator"] == [], report["faults"]["coordinator"]


def test_a_live_crash_kills_the_agent_and_restarts_it_after_its_window(tmp_path: Path, private_registry: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    n, stages = 4, 14
    scenario = lattice_files(tmp_path, n, stages=stages, seed=5)
    run = MissionRun(scenario, stages=stages, deadline_s=0.5, period_s=0.4, tag="crash", runtime_dir=private_registry)
    try:
        run.start()
        _wait_registered(run.mission, run)
        code, out, err = _run(capsys, run.mission, "crash", "2", "--for-stages", "3")
        assert code == 0 and err == "", err
        assert "crash of agent 2 (name 'crash-2')" in out
        s1 = _from_stage(out)
        assert s1 + 3 < stages, f"the mission was at stage {s1 - 1} when the crash was injected"
        report = run.wait(timeout_s=120)
        stray = run.stray()
    finally:
        run.cleanup()
    assert not stray, stray
    events = [(e["stage"], e["event"]) for e in report["faults"]["coordinator"]]
    assert any(k == s1 and e.startswith("agent 2 crashed") for k, e in events), events
    assert any(k == s1 + 3 and e.startswith("agent 2 restarted") for k, e in events), events
    assert (s1 + 3, "agent 2 rejoined") in events
    assert len(report["processes"]["restarted"]) == 1
    applied = {(e["name"], e["event"]): e["stage"] for e in report["faults"]["applied"]}
    assert applied[("crash-2", "start")] == s1 and applied[("crash-2", "end")] == s1 + 3
    assert set(range(s1, s1 + 3)) <= set(report["contingency_stages"]["2"])
    assert report["violations"] == []


# --------------------------------------------------------------------------- a router with user/password

ROOT = Path(__file__).resolve().parents[2]
ZENOH = ROOT / "deploy" / "zenoh"


@contextlib.contextmanager
def _usrpwd_netsim(tmp_path: Path, mission: str, key: bytes) -> Iterator[str]:
    """A netsim of 3 agents whose router requires a user and password (``deploy/zenoh``); its endpoint."""
    from netsim.zenoh_transport import free_tcp_port

    key_file = tmp_path / "mission.key"
    key_file.write_text(key.hex())
    key_file.chmod(0o600)
    env = {k: v for k, v in os.environ.items() if not k.startswith("COOPSEARCH_KEY")}
    for _ in range(3):
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        with subprocess.Popen([sys.executable, "-m", "netsim.relay", "--listen", endpoint, "--mission", mission,
                               "--agents", "3", "--comm-range", "10", "--key-file", str(key_file),
                               "--zenoh-config", str(ZENOH / "router-usrpwd.json5"), "--watch-stdin"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                              cwd=ROOT) as p:  # cwd: the example's dictionary path is relative
            try:
                ready, _, _ = select.select([p.stdout], [], [], 30.0)
                line = p.stdout.readline().decode() if ready else ""  # type: ignore[union-attr]
                if line.startswith("READY"):
                    yield endpoint
                    return
                p.kill()
                err = p.communicate(timeout=10)[1].decode()
                if "in use" not in err:
                    raise AssertionError(f"the netsim did not start: {line!r} {err[-600:]}")
            finally:
                if p.poll() is None:
                    p.kill()
    raise AssertionError("no free port")


def test_zenoh_config_reaches_a_router_that_requires_a_password(tmp_path: Path, private_registry: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    mission, key = "tfauth" + secrets.token_hex(3), secrets.token_bytes(32)
    client = str(ZENOH / "client-usrpwd.json5")
    with _usrpwd_netsim(tmp_path, mission, key) as endpoint:
        # As its coordinator would (this process's pid), with the coordinator's key.
        coordinator_key = m.Keyring.from_secret(key, m.Party.COORDINATOR, 3).coordinator_key()
        registry.register(mission, endpoint, coordinator_key)
        code, out, err = _run(capsys, mission, "loss", "0.1", "--timeout", "1")
        assert code == 1 and out == "" and f"cannot reach mission {mission!r}" in err, err
        code, out, err = _run(capsys, mission, "loss", "0.1", "--zenoh-config", client)
        assert code == 0 and err == "" and "(name 'loss')" in out, err
        code, out, err = _run(capsys, mission, "reorder", "0.2", "0.001", "--zenoh-config", client)
        assert code == 0 and err == "" and "(name 'reorder')" in out, err
        code, out, err = _run(capsys, mission, "burst-loss", "0.1", "0.5", "--link", "0", "1", "--zenoh-config", client)
        assert code == 0 and "(name 'burst-loss-0-1')" in out, err
        code, out, err = _run(capsys, mission, "clear", "nosuchname", "--zenoh-config", client)
        assert code == 2 and out == "" and "no fault named 'nosuchname'" in err, err
        code, out, err = _run(capsys, mission, "clear", "reorder", "--zenoh-config", client)
        assert code == 0 and "(1 fault ended)" in out, err
    registry.unregister(mission)
