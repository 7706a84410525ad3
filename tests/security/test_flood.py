"""A keyless rogue floods the netsim at the highest rate one client can send, while a team
started by hand (each part with its own key file) flies: the trajectory is the centralised
one, and the netsim's statistics answer within a second all along."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh
from _security_procs import ROOT, HandMission, _env

from coordinator.mission import HandStartedTeam, run_mission
from netsim import messages as m
from netsim.zenoh_transport import client_config, query_stats
from scenario import load_scenario

pytestmark = pytest.mark.processes

EXAMPLE1 = ROOT / "scenario" / "builtin" / "example1.toml"
STAGES = 4
#: The flood's bound: about twenty seconds of one client's top rate here.
FLOOD_MESSAGES = 2_000_000
#: What the statistics may take to answer during the flood.
STATS_WITHIN_S = 1.0


class StatsProbe(threading.Thread):
    """Queries ``netsim/stats`` (signed) back to back from a session of its own; keeps the
    slowest answer."""

    def __init__(self, endpoint: str, mission: str, key: bytes) -> None:
        super().__init__(daemon=True)
        self.endpoint, self.mission, self.key = endpoint, mission, key
        self.stop = threading.Event()
        self.latencies: list[float] = []
        self.errors: list[str] = []

    def run(self) -> None:
        session = zenoh.open(client_config(self.endpoint))
        try:
            while not self.stop.is_set():
                t0 = time.monotonic()
                try:
                    query_stats(session, self.mission, timeout=5.0, key=self.key)
                except Exception as exc:  # noqa: BLE001  (recorded: the test fails on it)
                    self.errors.append(repr(exc))
                self.latencies.append(time.monotonic() - t0)
                self.stop.wait(0.1)
        finally:
            session.close()


def test_a_flood_changes_nothing_and_the_statistics_answer(tmp_path: Path) -> None:
    scenario = load_scenario(EXAMPLE1)
    n = scenario.team.n_vehicles
    keys_dir = tmp_path / "keys"
    m.write_party_files(n, keys_dir)
    coordinator = m.load_keyring(m.Party.COORDINATOR, n, path=keys_dir / "coordinator.key")
    assert coordinator is not None
    with HandMission(EXAMPLE1, n, keys_dir, tmp_path) as hm:
        flooder = subprocess.Popen(
            [sys.executable, str(Path(__file__).parent / "_flooder.py"), hm.endpoint, hm.mission, str(n),
             "--count", str(FLOOD_MESSAGES)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), cwd=ROOT, text=True)
        probe = StatsProbe(hm.endpoint, hm.mission, coordinator.coordinator_key())
        try:
            assert flooder.stdout is not None and flooder.stdout.readline().strip() == "FLOODING"
            probe.start()
            team = HandStartedTeam(hm.endpoint, mission=hm.mission, key_file=str(keys_dir / "coordinator.key"))
            report = run_mission(scenario, "optimal", team=team, stages=STAGES, budget_s=5.0, ready_timeout_s=30.0)
        finally:
            probe.stop.set()
            out, err = flooder.communicate(timeout=30)  # closes its stdin: the flood ends with the mission
            probe.join(10)
        hm.wait_agents(timeout=15.0)
    flood = json.loads(out.strip().splitlines()[-1])
    j = report.to_json()
    rejected = j["rejected"]["netsim"] if isinstance(j["rejected"].get("netsim"), dict) else j["rejected"]
    print(json.dumps({"flood": flood, "stats_latency_max_s": max(probe.latencies), "probes": len(probe.latencies),
                      "wall_s": j["wall_s"], "netsim_mac": rejected.get("mac", 0),
                      "stage_latency_s": j.get("stage_latency_s"), "contingency": j.get("contingency_stages")}))
    # It flooded from before the first stage until after the last (its bound was not reached),
    # and the netsim refused all of it, before decoding, for its MAC.
    assert 10_000 < flood["sent"] < FLOOD_MESSAGES and rejected.get("mac", 0) > 10_000, (flood, rejected, err[-500:])
    assert set(rejected) == {"mac"}, rejected
    # The result is unchanged: every stage committed in time, the centralised trajectory.
    assert j["stages"] == STAGES and j["matches_centralised"] and j["first_divergence"] is None, j
    assert j["contingency_stages"] == {} and j["missing_commits"] == {}
    # The statistics answered, within a second, every time.
    assert not probe.errors and len(probe.latencies) >= 3, (probe.errors[:3], len(probe.latencies))
    assert max(probe.latencies) < STATS_WITHIN_S, sorted(probe.latencies)[-5:]
