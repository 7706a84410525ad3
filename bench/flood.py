"""What a flood costs a mission: Example 1 flown with and without a keyless client flooding
the netsim's keys at the highest rate one client can send.

Pairs of spawned missions (N = 7, L = 5, optimal), each pair with and without the flooder of
``tests/security/_flooder.py`` connected from before the first stage to after the last. Per
mission: the median and 95th percentile stage latency, the flood's messages per second, and
whether the flown trajectory is the centralised one (it must be: the netsim screens the
flood's bytes before decoding them, and no stage may pass its deadline). The flooder counts
what its session accepted to send; what reached the netsim is what it refused.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import table

__all__ = ["TITLE", "run", "render"]

TITLE = "flood: Example 1 (N = 7, L = 5, optimal) with and without a keyless client flooding the netsim"

ROOT = Path(__file__).resolve().parents[1]
FLOODER = ROOT / "tests" / "security" / "_flooder.py"
STAGES = 10
FLOOD_BOUND = 10_000_000


def _mission(flood: bool, index: int) -> dict[str, Any]:
    from coordinator.mission import SpawnedTeam, run_mission
    from netsim.zenoh_transport import free_tcp_port
    from scenario import load_builtin_scenario

    scenario = load_builtin_scenario("example1")
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    mission = f"flood{index}"
    flooder = None
    if flood:
        flooder = subprocess.Popen([sys.executable, str(FLOODER), endpoint, mission, str(scenario.team.n_vehicles),
                                    "--count", str(FLOOD_BOUND)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        report = run_mission(scenario, "optimal", team=SpawnedTeam(endpoint=endpoint), mission=mission, stages=STAGES)
    finally:
        out = flooder.communicate(timeout=60)[0] if flooder is not None else ""
    j = report.to_json()
    lat = np.asarray(j["stage_latency_s"], dtype=float)
    row: dict[str, Any] = {"flood": flood, "median_s": float(np.median(lat)), "p95_s": float(np.percentile(lat, 95)),
                           "wall_s": j["wall_s"], "matches_centralised": bool(j["matches_centralised"]),
                           "contingency_stages": len(j["contingency_stages"])}
    if flood:
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        sent = json.loads(lines[-1]) if lines else {"sent": 0, "seconds": 1.0}
        row["flood_per_s"] = sent["sent"] / max(sent["seconds"], 1e-9)
        rejected = j["rejected"]["netsim"] if isinstance(j["rejected"].get("netsim"), dict) else j["rejected"]
        row["refused_mac"] = int(rejected.get("mac", 0))
    return row


def run(quick: bool = False) -> dict[str, Any]:
    pairs = 2 if quick else 4
    rows = []
    for i in range(pairs):
        order = (False, True) if i % 2 == 0 else (True, False)  # both orders: drift cancels
        for flood in order:
            rows.append(_mission(flood, 2 * i + flood))
            time.sleep(0.5)
    return {"stages": STAGES, "pairs": pairs, "missions": rows}


def render(result: dict[str, Any]) -> str:
    plain = [r for r in result["missions"] if not r["flood"]]
    flooded = [r for r in result["missions"] if r["flood"]]
    med = statistics.median

    def line(name: str, rs: list[dict[str, Any]]) -> list[str]:
        return [name, f"{med(r['median_s'] for r in rs) * 1e3:.0f}", f"{med(r['p95_s'] for r in rs) * 1e3:.0f}",
                f"{sum(r['matches_centralised'] for r in rs)}/{len(rs)}", f"{sum(r['contingency_stages'] for r in rs)}",
                f"{med(r.get('flood_per_s', 0.0) for r in rs):,.0f}", f"{med(r.get('refused_mac', 0) for r in rs):,.0f}"]

    ratio = med(r["median_s"] for r in flooded) / med(r["median_s"] for r in plain)
    return "\n".join([
        table(["missions", "stage ms (median)", "stage ms (p95)", "= centralised", "contingency stages",
               "flood sent msg/s", "refused by the netsim (MAC)"],
              [line("plain", plain), line("flooded", flooded)]),
        f"stage latency under the flood: {ratio:.2f}× the plain one ({result['pairs']} pairs, {result['stages']} stages each)",
    ])
