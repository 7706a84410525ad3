"""The transports by themselves: timings the tests used to assert, measured here instead.

Three sections, none asserted (the tests check behaviour: order, counters, virtual time):

``relay``
    The netsim relay (``python -m netsim.relay``, a child process) and two agents' Zenoh
    client transports in this process: a -> b -> a round trips of a small unsigned Ack, one
    at a time, each waited for (``tests/netsim/test_netsim_zenoh.py`` asserted the median
    below 50 ms). Section ``hop`` of :mod:`bench.distributed` measures one hop the way a
    mission makes it instead: an echo process, signed messages of protocol sizes, CPU per
    message.
``liveliness``
    An agent process holding a session is SIGKILLed: how long until the coordinator's peer
    handler hears its liveliness token go (the test printed it).
``memory``
    The in-memory network, N = 7: per stage a StageStart and a chain round trip
    (2 (N - 1) radio messages); radio messages, stages and events per second of wall time
    (``tests/netsim/test_netsim_memory.py`` asserted more than 200 stages/s).
"""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from . import table

TITLE = "transports: relay round trip, liveliness loss after SIGKILL, memory network throughput"

MISSION = "benchtransport"
ROOT = Path(__file__).resolve().parent.parent
PINGS, PINGS_QUICK = 300, 50
KILLS, KILLS_QUICK = 5, 1
STAGES, STAGES_QUICK = 1000, 200

#: An agent that holds its session (and token) until it is killed.
_AGENT = """
import sys, time
from netsim.transport import Node
from netsim.zenoh_transport import ZenohTransport
t = ZenohTransport(sys.argv[1], Node.agent(int(sys.argv[3])), sys.argv[2], lambda c, p: None)
print("UP", flush=True)
time.sleep(3600)
"""


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("COOPSEARCH_KEY")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    return env


@contextmanager
def _relay(agents: int) -> Iterator[str]:
    """A relay of ``agents`` agents, all in range; yields its endpoint."""
    from netsim.zenoh_transport import free_tcp_port

    for _ in range(3):  # the free port may be taken meanwhile
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        proc = subprocess.Popen([sys.executable, "-m", "netsim.relay", "--listen", endpoint, "--mission", MISSION,
                                 "--agents", str(agents), "--comm-range", "100", "--watch-stdin"],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=_env(), cwd=ROOT)
        try:
            line = proc.stdout.readline() if proc.stdout else ""
            if line.startswith("READY"):
                yield endpoint
                return
            err = proc.communicate(timeout=10)[1]
            if "in use" not in err:
                raise RuntimeError(f"relay did not start: {line!r} {err[-300:]}")
        finally:
            if proc.poll() is None:
                if proc.stdin:
                    proc.stdin.close()  # --watch-stdin: it exits
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            for f in (proc.stdout, proc.stderr):
                if f:
                    f.close()
    raise RuntimeError("relay: no free port")


def _summary(xs: list[float]) -> dict[str, float] | None:
    if not xs:
        return None
    s = sorted(xs)
    return {"n": len(s), "median": statistics.median(s), "p90": s[min(len(s) - 1, int(0.9 * len(s)))],
            "min": s[0], "max": s[-1]}


def _ack(src: int, dst: int, seq: int) -> bytes:
    from netsim import messages as m

    return m.encode(m.Ack(mission=MISSION, sender=src, recipient=dst, stage=0, seq=seq, acked_seq=seq))


def relay_section(quick: bool) -> dict[str, Any]:
    """a -> b -> a round trips through the relay, one at a time."""
    from netsim import messages as m
    from netsim.transport import Node
    from netsim.zenoh_transport import ZenohTransport

    pings = PINGS_QUICK if quick else PINGS
    rtts: list[float] = []
    load = [os.getloadavg()[0]]
    with _relay(2) as endpoint:
        inbox: dict[int, list[bytes]] = {0: [], 1: []}
        a = ZenohTransport(MISSION, Node.agent(0), endpoint, lambda ch, p: inbox[0].append(p))
        b = ZenohTransport(MISSION, Node.agent(1), endpoint, lambda ch, p: inbox[1].append(p))
        try:
            for i, t in enumerate((a, b)):
                t.publish("telemetry", m.encode(m.Telemetry(mission=MISSION, sender=i, position=[float(i)])))
            deadline = time.monotonic() + 10
            while None in a.query_stats()["positions"].values():  # routed once positions are known
                if time.monotonic() > deadline:
                    raise RuntimeError("telemetry did not reach the netsim")
                time.sleep(0.01)
            for k in range(pings + 10):
                t0 = time.perf_counter()
                a.send_radio(1, _ack(0, 1, k))
                ok = b.run(until=lambda: len(inbox[1]) > k, timeout=2.0)
                b.send_radio(0, _ack(1, 0, k))
                ok = a.run(until=lambda: len(inbox[0]) > k, timeout=2.0) and ok
                if not ok:
                    break  # lost: the inbox counts no longer line up
                if k >= 10:  # the first few warm the path
                    rtts.append(time.perf_counter() - t0)
        finally:
            a.close()
            b.close()
    load.append(os.getloadavg()[0])
    return {"pings": pings, "round_trip_s": _summary(rtts), "lost": pings - len(rtts), "loadavg_1min": load}


def liveliness_section(quick: bool) -> dict[str, Any]:
    """SIGKILL an agent process; time until the coordinator hears its token go."""
    from netsim.transport import Node
    from netsim.zenoh_transport import ZenohTransport

    gone: list[float] = []
    with _relay(1) as endpoint:
        events: list[tuple[str, int, bool]] = []
        coord = ZenohTransport(MISSION, Node.coordinator(), endpoint, lambda ch, p: None,
                               peer_handler=lambda *e: events.append(e))
        try:
            for _ in range(KILLS_QUICK if quick else KILLS):
                events.clear()
                child = subprocess.Popen([sys.executable, "-c", _AGENT, MISSION, endpoint, "0"],
                                         stdout=subprocess.PIPE, env=_env(), cwd=ROOT)
                try:
                    if not (child.stdout and child.stdout.readline() == b"UP\n"):
                        raise RuntimeError("agent did not start")
                    if not coord.run(until=lambda: ("agent", 0, True) in events, timeout=10):
                        raise RuntimeError("agent's token not seen")
                    t0 = time.perf_counter()
                    os.kill(child.pid, signal.SIGKILL)
                    if coord.run(until=lambda: ("agent", 0, False) in events, timeout=10):
                        gone.append(time.perf_counter() - t0)
                finally:
                    child.kill()
                    child.wait()
                    if child.stdout:
                        child.stdout.close()
        finally:
            coord.close()
    return {"kills": KILLS_QUICK if quick else KILLS, "seen_gone_s": _summary(gone)}


def memory_section(quick: bool) -> dict[str, Any]:
    """The in-memory network: a StageStart and a chain round trip per stage, N = 7."""
    from netsim import messages as m
    from netsim.memory import MemoryNetwork
    from netsim.transport import Node

    n, stages = 7, STAGES_QUICK if quick else STAGES
    net = MemoryNetwork(MISSION, n, 1.0, latency=1e-4)
    msgs = [[_ack(a, b, 0) if a != b else b"" for b in range(n)] for a in range(n)]
    agents: list[Any] = []

    def on_agent(i: int):  # noqa: ANN202
        def handle(channel: str, payload: bytes) -> None:
            if channel == "stage":
                if i == 0:
                    agents[0].send_radio(1, msgs[0][1])
                return
            src = m.peek_header(payload).sender
            if src == i - 1 and i < n - 1:
                agents[i].send_radio(i + 1, msgs[i][i + 1])
            elif (src == i - 1 and i == n - 1) or (src == i + 1 and i > 0):
                agents[i].send_radio(i - 1, msgs[i][i - 1])
        return handle

    agents.extend(net.attach(Node.agent(i), on_agent(i)) for i in range(n))
    coord = net.attach(Node.coordinator(), lambda ch, p: None)
    for i, a in enumerate(agents):
        a.publish("telemetry", m.encode(m.Telemetry(mission=MISSION, sender=i, position=[float(i), 0.0])))
    net.run_until_idle()
    starts = [m.encode(m.StageStart(mission=MISSION, sender=m.COORDINATOR, stage=k, deadline_s=1.0))
              for k in range(stages)]
    events0 = net.events
    t0 = time.perf_counter()
    for k in range(stages):
        coord.publish("stage", starts[k])
        net.run_until_idle()
    dt = time.perf_counter() - t0
    s = net.stats()
    if s["totals"]["delivered"] != stages * 2 * (n - 1):
        raise RuntimeError(f"memory network: {s['totals']} after {stages} stages")
    return {"n": n, "stages": stages, "wall_s": dt, "radio_msgs_per_s": s["totals"]["sent"] / dt,
            "stages_per_s": stages / dt, "events_per_s": (net.events - events0) / dt}


def run(quick: bool = False) -> dict[str, Any]:
    """All three sections."""
    return {"cpus": os.cpu_count(), "relay": relay_section(quick), "liveliness": liveliness_section(quick),
            "memory": memory_section(quick)}


def _ms(summary: dict[str, float] | None, key: str) -> str:
    return "-" if summary is None else f"{summary[key] * 1e3:.3f}"


def render(result: dict[str, Any]) -> str:
    """The readable tables of a :func:`run` result."""
    rel, live, mem = result["relay"], result["liveliness"], result["memory"]
    rt, gone = rel["round_trip_s"], live["seen_gone_s"]
    rows = [
        [f"relay round trip a -> b -> a ({rel['pings']} pings, {rel['lost']} lost)",
         _ms(rt, "median"), _ms(rt, "p90"), _ms(rt, "max")],
        ["  one way (round trip / 2)", "-" if rt is None else f"{rt['median'] * 5e2:.3f}", "-", "-"],
        [f"SIGKILLed agent seen gone ({live['kills']} kills)", _ms(gone, "median"), _ms(gone, "p90"), _ms(gone, "max")],
    ]
    load = ", ".join(f"{x:.1f}" for x in rel["loadavg_1min"])
    return "\n".join([
        table(["Zenoh (ms)", "median", "p90", "max"], rows),
        f"(load average before/after the round trips: {load}; {result['cpus']} CPUs)",
        "",
        table(["memory network, N = 7", "value"], [
            ["stages", str(mem["stages"])],
            ["radio messages / s", f"{mem['radio_msgs_per_s']:,.0f}"],
            ["stages / s", f"{mem['stages_per_s']:,.0f}"],
            ["events / s", f"{mem['events_per_s']:,.0f}"],
        ]),
    ])
