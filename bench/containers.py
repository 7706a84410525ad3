"""The container runtime against the process runtime, on the same scenario in the same run.

For N = 8 and N = 32 lattice UAVs (a seeded random field, the best-leader protocol — its
planning is light at N = 32 — over 20 stages):

* start-up: from the mission's start until every agent has said Hello (containers: the
  network, the netsim's container and one container per agent created and running);
* memory: each container's cgroup memory use (``docker stats``), sampled once all are up;
* the median stage latency, in containers and as spawned OS processes, flown in interleaved
  pairs (the median over the pairs' flights of each runtime).

Goals, as ratios and bounds of this one run: N = 8 up in <= 10 s, N = 32 in <= 30 s, the
stage latency in containers <= 1.5x the process runtime's. Needs a Docker engine and the
image (``make image``); without them the section reports why and measures nothing.
"""

from __future__ import annotations

import statistics
import tempfile
import threading
from pathlib import Path
from typing import Any

from . import table

TITLE = "containers: start-up, memory per container and stage latency against the process runtime"

TEAMS, TEAMS_QUICK = (8, 32), (8,)
STAGES, STAGES_QUICK = 20, 4
#: Flights per runtime, interleaved (containers, processes, containers, ...): the machine's noise
#: moves one flight's median by 10-15 %.
PAIRS, PAIRS_QUICK = 2, 1
GOAL_UP_S = {8: 10.0, 32: 30.0}
GOAL_LATENCY_RATIO = 1.5


def _scenario(n: int, stages: int, where: Path) -> Path:
    positions = [4 + 3 * i for i in range(n)]
    path = where / f"team{n}.toml"
    path.write_text(
        f"[team]\npositions = {positions}\nmin_separation = 1\nmax_separation = 5\n\n"
        f"[lattice]\nlookahead = 3\n\n[lattice.random]\nseed = 7\nwidth = {positions[-1] + 8}\n"
        f"opportunity_density = 0.2\nhazard_density = 0.1\n\n[mission]\nstages = {stages}\n")
    return path


class _MemorySampler:
    """Samples the mission's containers' memory once every agent is up (from on_stage's first call)."""

    def __init__(self, client: Any) -> None:
        self.client = client
        self.mib: list[float] = []
        self._done = threading.Event()

    def on_stage(self, record: Any) -> None:
        if self._done.is_set():
            return
        self._done.set()
        from coordinator.mission.docker_engine import MISSION_LABEL

        for c in self.client.containers.list(filters={"label": MISSION_LABEL}):
            stats = c.stats(stream=False)
            usage = stats.get("memory_stats", {}).get("usage")
            if usage:
                cache = stats["memory_stats"].get("stats", {}).get("cache", 0)
                self.mib.append((usage - cache) / 2**20)


def _fly(scenario: Path, team: Any, on_stage: Any = None) -> dict[str, Any]:
    from coordinator.mission import run_mission
    from scenario import load_scenario

    report = run_mission(load_scenario(scenario), "best-leader", team=team, on_stage=on_stage, budget_s=20.0,
                         ready_timeout_s=120.0).to_json()
    latencies = [x for x in report["stage_latency_s"] if x is not None]
    return {"startup_s": report["startup_s"], "median_stage_s": statistics.median(latencies),
            "matches_centralised": report["matches_centralised"]}


def _combined(flights: list[dict[str, Any]]) -> dict[str, Any]:
    """Several flights of one runtime: median start-up and stage latency, all matching or not."""
    return {"startup_s": statistics.median(f["startup_s"] for f in flights),
            "median_stage_s": statistics.median(f["median_stage_s"] for f in flights),
            "matches_centralised": all(f["matches_centralised"] for f in flights), "flights": flights}


def run(quick: bool) -> dict[str, Any]:
    from coordinator.mission import DockerTeam, SpawnedTeam
    from coordinator.mission.docker_engine import DEFAULT_IMAGE, EngineError, check_image, engine_client

    try:
        client = engine_client(timeout_s=30)
        check_image(client, DEFAULT_IMAGE)
    except EngineError as exc:
        return {"skipped": str(exc)}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in TEAMS_QUICK if quick else TEAMS:
            scenario = _scenario(n, STAGES_QUICK if quick else STAGES, Path(tmp))
            sampler = _MemorySampler(client)
            flights: dict[str, list[dict[str, Any]]] = {"docker": [], "process": []}
            for _ in range(PAIRS_QUICK if quick else PAIRS):
                flights["docker"].append(_fly(scenario, DockerTeam(image=DEFAULT_IMAGE), sampler.on_stage))
                flights["process"].append(_fly(scenario, SpawnedTeam(ready_timeout_s=120.0)))
            docker, processes = (_combined(flights[k]) for k in ("docker", "process"))
            rows.append({
                "n": n, "docker": docker, "process": processes,
                "memory_mib": {"median": statistics.median(sampler.mib) if sampler.mib else None,
                               "max": max(sampler.mib, default=None), "containers": len(sampler.mib)},
                "latency_ratio": docker["median_stage_s"] / processes["median_stage_s"],
            })
    client.close()
    return {"rows": rows, "goals": {"up_s": GOAL_UP_S, "latency_ratio": GOAL_LATENCY_RATIO}}


def render(result: dict[str, Any]) -> str:
    if "skipped" in result:
        return f"skipped: {result['skipped']}"
    rows = []
    for r in result["rows"]:
        up_goal = GOAL_UP_S.get(r["n"])
        mem = r["memory_mib"]
        rows.append([
            f"N = {r['n']}", f"{r['docker']['startup_s']:.1f}", f"{r['process']['startup_s']:.1f}",
            "-" if up_goal is None else ("yes" if r["docker"]["startup_s"] <= up_goal else "NO") + f" (<= {up_goal:.0f})",
            "-" if mem["median"] is None else f"{mem['median']:.0f} / {mem['max']:.0f}",
            f"{1e3 * r['docker']['median_stage_s']:.1f}", f"{1e3 * r['process']['median_stage_s']:.1f}",
            f"{r['latency_ratio']:.2f}" + (" ok" if r["latency_ratio"] <= GOAL_LATENCY_RATIO else " OVER"),
            "yes" if r["docker"]["matches_centralised"] and r["process"]["matches_centralised"] else "NO",
        ])
    return table(["team", "up docker s", "up process s", "up goal", "MiB/container med/max", "stage docker ms",
                  "stage process ms", "ratio (<= 1.5)", "= centralised"], rows)
