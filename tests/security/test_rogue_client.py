"""A rogue Zenoh client attacks a running mission (issue 5, "Intruders and bad input").

The mission runs over real processes, started by hand (netsim + agents as children, the
coordinator in this process), with a mission key in a 0600 file. A rogue client without the
key connects to the mission's router, eavesdrops on every key of the layout and, while the
team flies, publishes on every key: random bytes, truncated and bit-flipped captures,
well-formed unsigned forgeries of every kind (plans, commits, stage starts, shutdowns,
rejoins, fault commands, telemetry), the same signed with a wrong key, replays of captured
messages (older stages; straight into ``radio/rx/<i>``, which bypasses the netsim; on another
sender's ``radio/tx/<j>``), wrong wire versions, a non-neighbour claiming to be a neighbour
(``radio/tx/5`` with header sender 2), and liveliness tokens of every role.

Expected: the mission completes with exactly the trajectory of the same mission without the
rogue, which is the centralised one; every refusal is counted — by the netsim (in the
report's ``"rejected"``), by the agents (read through :mod:`_counting_agent`, since the report
does not carry them) and by the coordinator's stage clock.

Closed gaps (see ``docs/security.md``):

* the netsim re-signs every delivery with its recipient's delivery key, and an agent accepts
  nothing else on ``radio/rx/<i>``: a rogue that forwards captured radio traffic straight into
  the inboxes (a "wormhole") is refused, and the range model holds (G2);
* the netsim routes each transmission once: replays of captured messages are refused (G5);
* ``netsim/stats`` answers are signed with the coordinator's key and the coordinator hears
  every replier, so a rogue queryable's forged statistics are refused (G3).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import zenoh
from _security_procs import ROOT, HandMission, Rogue, RogueProcess, alive, write_key
from _wait import wait_until

import coordinator.mission.flight as flight_mod
from coordinator.mission import HandStartedTeam, run_lattice_memory_mission, run_mission
from netsim import keys
from netsim import messages as m
from netsim.errors import TransportError
from netsim.zenoh_transport import client_config, query_stats
from scenario import load_scenario

pytestmark = pytest.mark.processes

#: Under attack a stage now and then runs to its deadline with every UAV on its contingency,
#: while every attack is refused and counted (docs/security.md, G10: suspected, an eavesdropper
#: draining slowly holds up the netsim's BLOCK deliveries).
UNEXPLAINED = pytest.mark.xfail(strict=False, reason="G10 (docs/security.md): under attack a stage sometimes "
                                "runs to its deadline")

EXAMPLE1 = ROOT / "scenario" / "builtin" / "example1.toml"
STAGES = 5


class RecordingClock(flight_mod.StageClock):
    """The coordinator's stage clock, remembered so the test can read its rejections."""

    instances: list[RecordingClock] = []

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        RecordingClock.instances.append(self)


def _fly_attacked(tmp_path: Path, scenario_path: Path, n: int, algorithm: str,
                  monkeypatch: pytest.MonkeyPatch, attacks: tuple[str, ...] | None = None,
                  comm_range: float | None = None, rogue_cls: type[Rogue] = Rogue,
                  router_config: Path | None = None, client_config_file: Path | None = None,
                  rogue_config: Path | None = None):
    """Fly a hand-started mission under a rogue; return (report, mission, rogue, clock, agent
    stats). The ``*_config`` are ``--zenoh-config`` files of the netsim, of the agents and the
    coordinator, and of the rogue."""
    key_file = tmp_path / "mission.key"
    write_key(key_file)
    RecordingClock.instances.clear()
    monkeypatch.setattr(flight_mod, "StageClock", RecordingClock)
    scenario = load_scenario(scenario_path)
    with HandMission(scenario_path, n, key_file, tmp_path, comm_range=comm_range,
                     netsim_config=router_config, agent_config=client_config_file) as hm:
        rogue = RogueProcess(rogue_cls, hm.endpoint, hm.mission, n, attacks=attacks,
                             config_file=None if rogue_config is None else str(rogue_config))
        try:
            rogue.start()
            team = HandStartedTeam(hm.endpoint, mission=hm.mission, key_file=str(key_file),
                                   zenoh_config=None if client_config_file is None else str(client_config_file))
            report = run_mission(scenario, algorithm, team=team, stages=STAGES, budget_s=5.0, ready_timeout_s=30.0)
            # It attacked until the mission's end, whatever the machine's speed: one more of
            # its rounds starts and ends after it.
            ended = rogue.rounds
            wait_until(lambda: rogue.rounds >= ended + 2, 60, "a round of attacks after the mission ended")
        finally:
            rogue.stop()
        codes = hm.wait_agents(timeout=15.0)
        # -6: the --watch-stdin abort at interpreter exit (test_process_hygiene.py pins it);
        # the agents' own statistics below say whether they finished the mission.
        assert all(c in (0, -6) for c in codes), f"agents did not exit: {codes}\n{hm.stderr_tails()}"
        stats = hm.agent_stats()
        pids = [p.pid for p in hm.procs]
    assert not [p for p in pids if alive(p)], "stray processes"
    return report, hm, rogue, RecordingClock.instances[-1], stats


def _netsim_rejected(j: dict) -> dict[str, int]:
    """The netsim's rejections in a report: ``rejected`` or ``rejected["netsim"]``."""
    r = j["rejected"]
    return r["netsim"] if isinstance(r.get("netsim"), dict) else r


def _sum(dicts: list[dict], key: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for d in dicts:
        for k, v in d.get(key, {}).items():
            out[k] = out.get(k, 0) + int(v)
    return out


@UNEXPLAINED
def test_rogue_client_changes_nothing_and_is_counted(tmp_path: Path, monkeypatch) -> None:
    scenario = load_scenario(EXAMPLE1)
    n = scenario.team.n_vehicles
    # The same mission without the rogue (spawned: fresh key, own netsim and agents).
    baseline = run_mission(scenario, "optimal", stages=STAGES)
    assert baseline.matches_centralised

    report, hm, rogue, clock, agents = _fly_attacked(tmp_path, EXAMPLE1, n, "optimal", monkeypatch)
    j = report.to_json()

    # The rogue really attacked, during the flight, with everything it has: from the first
    # StageStart it saw (it waits for one) until after the mission ended (_fly_attacked waits
    # for a round then), every attack, every key of the layout in every round.
    assert not rogue.errors, rogue.errors[:5]
    assert rogue.first_stage is not None, rogue.first_stage
    assert set(rogue.sent) == set(Rogue.ATTACKS), rogue.sent
    assert rogue.sent["random_bytes"] == rogue.rounds * len(rogue.targets()), (rogue.rounds, rogue.sent)

    # The result is unchanged (on a difference: which UAVs flew contingencies, how long stages took).
    why = {"contingency": j["contingency_stages"], "missing": j["missing_commits"], "latency_s": j["stage_latency_s"]}
    assert j["stages"] == STAGES
    assert np.array_equal(report.trajectory, baseline.trajectory), why
    assert j["matches_centralised"] and j["first_divergence"] is None
    assert j["contingency_stages"] == {} and j["missing_commits"] == {}
    assert j["team_return"] == baseline.team_return

    # The netsim refused and counted, before decoding anything, whatever does not verify under
    # the key its key expression names (mac): garbage, forgeries, wrong versions, authentic
    # bytes on another sender's key, forged fault commands and telemetry; and the authentic
    # replays on their own sender's key, as replays or (older stages) stale.
    rejected = _netsim_rejected(j)
    assert rejected.get("mac", 0) > 0, rejected
    assert rejected.get("replay", 0) + rejected.get("stale", 0) > 0, rejected
    assert "internal_error" not in rejected, rejected
    # It routed nothing of the rogue's: nothing was dropped (the flight is the fault-free one).
    assert j["messages"]["totals"]["dropped_range"] + j["messages"]["totals"]["dropped_fault"] == 0, j["messages"]

    # Every agent refused and counted what reached its inbox or the stage channel unrouted.
    assert all(a.get("done") and a.get("shutdown_reason") == "mission complete" for a in agents), agents
    agent_rejected = _sum(agents, "rejected")
    agent_counters = _sum(agents, "counters")
    for a in agents:
        # Garbage, truncations, forgeries, wrong versions, and captured radio messages put
        # straight into an inbox (not re-signed by the netsim for it) on rx/<i> and
        # control/stage: an agent checks the MAC before it parses anything: all "mac".
        assert a["rejected"].get("mac", 0) > 0, a
    # Replayed stage starts (authentic, of earlier stages) are the protocol's business.
    assert agent_counters.get("stale_stage_start", 0) > 0, agent_counters
    assert not any(k.startswith("inconsistent") for k in agent_counters), agent_counters

    # The coordinator refused forged and replayed commits and hellos.
    assert clock.rejected.get("mac", 0) > 0, clock.rejected
    assert clock.rejected.get("late_commit", 0) + clock.rejected.get("duplicate_commit", 0) > 0, \
        clock.rejected

    # For the record (visible with -s): what was sent and refused where.
    print(json.dumps({"wall_s": j["wall_s"], "baseline_wall_s": baseline.wall_s, "rogue_sent": dict(rogue.sent),
                      "netsim_rejected": rejected,
                      "agents_rejected": agent_rejected,
                      "agents_counters": {k: v for k, v in agent_counters.items()
                                          if k in ("duplicate", "stale", "not_neighbour",
                                                   "stale_stage_start", "stale_ack",
                                                   "duplicate_ack")},
                      "coordinator_rejected": dict(clock.rejected),
                      "radio_sent": j["messages"]["totals"]["sent"],
                      "radio_sent_baseline": baseline.to_json()["messages"]["totals"]["sent"]},
                     indent=1))


def _stats_key(key_file: Path) -> bytes:
    """The coordinator's key, which the netsim signs its statistics with."""
    keys = m.load_keyring(m.Party.COORDINATOR, load_scenario(EXAMPLE1).team.n_vehicles, path=key_file)
    assert keys is not None
    return keys.coordinator_key()


def _netsim_only(tmp_path: Path) -> HandMission:
    """A mission of no agents: just the netsim (router) of EXAMPLE1, with a key."""
    key_file = tmp_path / "k"
    write_key(key_file)
    return HandMission(EXAMPLE1, 0, key_file, tmp_path)


def test_rogue_cannot_forge_the_netsim_statistics(tmp_path: Path) -> None:
    """A rogue queryable on ``netsim/stats`` answers with forged JSON, plain and in the signed
    form with a wrong MAC: a query with the mission key hears it (it is in play) and takes the
    netsim's signed answer, every time."""
    with _netsim_only(tmp_path) as hm:
        key = _stats_key(hm.key_file)
        rogue = zenoh.open(client_config(hm.endpoint))
        coordinator = zenoh.open(client_config(hm.endpoint))
        try:
            forged = {"mission": hm.mission, "rejected": {}, "forged": True, "totals": {"sent": 0}}
            plain = json.dumps(forged).encode()
            wrapped = json.dumps({"body": json.dumps(forged), "mac": "00" * 32}).encode()
            q1 = rogue.declare_queryable(keys.netsim_stats(hm.mission),
                                         lambda query: query.reply(query.key_expr, plain))
            q2 = rogue.declare_queryable(keys.netsim_stats(hm.mission),
                                         lambda query: query.reply(query.key_expr, wrapped))
            wait_until(lambda: sum(r.ok is not None for r in coordinator.get(
                keys.netsim_stats(hm.mission), timeout=2.0, target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE)) == 3, 10,
                "the router to route a query to all three queryables")
            seen = [query_stats(coordinator, hm.mission, key=key) for _ in range(5)]
            q1.undeclare()
            q2.undeclare()
        finally:
            rogue.close()
            coordinator.close()
    assert not any(s.get("forged") for s in seen), "a forged statistics reply was accepted"
    assert all(s["mission"] == hm.mission and "totals" in s for s in seen), seen


def test_statistics_signed_with_another_key_are_refused(tmp_path: Path) -> None:
    """Only the rogue answers, with the signed form under a key of its own: refused, and the
    error says how many replies were."""
    from netsim.messages import seal_stats

    rogue_key = bytes(range(32))
    with _netsim_only(tmp_path) as hm:
        key = _stats_key(hm.key_file)
        other_mission = hm.mission + "x"
        rogue = zenoh.open(client_config(hm.endpoint))
        coordinator = zenoh.open(client_config(hm.endpoint))
        try:
            payload = seal_stats({"forged": True}, other_mission, rogue_key)
            q = rogue.declare_queryable(keys.netsim_stats(other_mission),
                                        lambda query: query.reply(query.key_expr, payload))
            wait_until(lambda: any(r.ok is not None for r in coordinator.get(keys.netsim_stats(other_mission), timeout=1.0)),
                       10, "the rogue's queryable to answer")
            with pytest.raises(TransportError, match=r"no authentic netsim statistics.*1 reply refused"):
                query_stats(coordinator, other_mission, timeout=1.0, key=key)
            q.undeclare()
        finally:
            rogue.close()
            coordinator.close()


class Wormhole(Rogue):
    """Relays every captured ``radio/tx`` message into its recipients' ``radio/rx`` inboxes,
    as fast as it is captured."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.done = 0

    def round(self) -> None:
        caught = self.capture.snapshot()
        for key, data in caught[self.done:]:
            if "/radio/tx/" in key:
                h = m.peek_header(data)
                dsts = [h.recipient] if h.recipient >= 0 else [d for d in range(self.n) if d != h.sender]
                for d in dsts:
                    self._put("wormhole", keys.radio_rx(self.mission, d), data)
        self.done = len(caught)


class WormholeAndForger(Wormhole):
    """A :class:`Wormhole` that also answers ``netsim/stats`` with forged statistics."""

    FORGED_STATS = {"forged": True, "rejected": {}, "totals": {"sent": 0}}

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._stats_q = self._session.declare_queryable(
            keys.netsim_stats(self.mission),
            lambda q: q.reply(q.key_expr, json.dumps(self.FORGED_STATS).encode()))


def _range_limited(scenario) -> np.ndarray:
    """The trajectory of the same mission with comm_range 3 (< max_separation 5), in memory."""
    f = scenario.lattice.field
    limited = run_lattice_memory_mission(
        spec=scenario.spec, field=f.rows, x_min=f.x_min, positions=np.asarray(scenario.team.positions),
        algorithm="optimal", stages=STAGES, comm_range=3.0)
    assert limited.netsim["totals"]["dropped_range"] > 0
    return limited.trajectory


@UNEXPLAINED
def test_rogue_cannot_bypass_the_radio_range(tmp_path: Path, monkeypatch) -> None:
    """comm_range 3 < max_separation 5: the netsim drops out-of-range messages and the team
    flies segments; a rogue relaying every captured ``radio/tx`` message into its recipient's
    ``radio/rx`` inbox would reconnect them, but what it relays is signed with its sender's
    key, not with the netsim's delivery key for the recipient: every copy is refused, and the
    team flies what the range allows. (Without the rogue, the real-process run equals the
    in-memory one.)"""
    scenario = load_scenario(EXAMPLE1)
    limited = _range_limited(scenario)
    report, _, rogue, _, agents = _fly_attacked(tmp_path, EXAMPLE1, scenario.team.n_vehicles, "optimal", monkeypatch,
                                                attacks=("wormhole",), comm_range=3.0, rogue_cls=Wormhole)
    assert rogue.sent["wormhole"] > 100 and not rogue.errors, (rogue.sent, rogue.errors[:3])
    j = report.to_json()
    assert np.array_equal(report.trajectory, limited), \
        ("the rogue's relaying changed what the range-limited team flew",
         {"contingency": j["contingency_stages"], "latency_s": j["stage_latency_s"]})
    assert all(a["rejected"].get("mac", 0) > 0 for a in agents), agents


DEPLOY = ROOT / "deploy" / "zenoh"


@UNEXPLAINED
def test_hardened_router_stops_an_insider_wormhole_and_forged_stats(tmp_path: Path, monkeypatch) -> None:
    """The same wormhole and stats forgery by an *insider* (valid router credentials, no
    mission key), against a netsim run with ``deploy/zenoh/router-usrpwd-acl.json5``: the
    router refuses client publications into ``radio/rx/*`` and client answers on
    ``netsim/stats``, so the range model holds and the report is the netsim's own."""
    scenario = load_scenario(EXAMPLE1)
    limited = _range_limited(scenario)
    observer = tmp_path / "observer.json5"
    observer.write_text('{transport: {auth: {usrpwd: {user: "observer", '
                        'password: "change-me-observer-5b77"}}}}')
    report, hm, rogue, clock, agents = _fly_attacked(
        tmp_path, EXAMPLE1, scenario.team.n_vehicles, "optimal", monkeypatch,
        attacks=("wormhole",), comm_range=3.0, rogue_cls=WormholeAndForger,
        router_config=DEPLOY / "router-usrpwd-acl.json5",
        client_config_file=DEPLOY / "client-usrpwd.json5", rogue_config=observer)
    assert rogue.sent["wormhole"] > 100 and not rogue.errors, (rogue.sent, rogue.errors[:3])
    assert np.array_equal(report.trajectory, limited)
    assert "forged" not in report.netsim and report.netsim.get("mission") == hm.mission
    assert report.to_json()["messages"]["totals"]["dropped_range"] > 0
