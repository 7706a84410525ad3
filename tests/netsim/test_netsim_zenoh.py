"""Real processes: the relay (python -m netsim.relay) and Zenoh client transports."""

from __future__ import annotations

import json
import os
import select
import signal
import statistics
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from netsim import messages as m
from netsim.errors import TransportError
from netsim.memory import MemoryNetwork
from netsim.transport import Node
from netsim.zenoh_transport import ZenohTransport, free_tcp_port

pytestmark = pytest.mark.processes

MISSION = "ztest"
ROOT = Path(__file__).resolve().parents[2]


class RelayProc:
    def __init__(self, proc: subprocess.Popen, endpoint: str):
        self.proc, self.endpoint = proc, endpoint

    def stop(self, sig=signal.SIGTERM, timeout=10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        rc = self.proc.wait(timeout)
        for f in (self.proc.stdout, self.proc.stderr, self.proc.stdin):
            if f:
                f.close()
        return rc


def start_relay(tmp_path, agents=3, comm_range=1.5, faults=None, extra=(), key=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    if key is not None:
        env["COOPSEARCH_KEY"] = key.hex()
    args = []
    if faults is not None:
        p = tmp_path / "faults.toml"
        p.write_text(textwrap.dedent(faults))
        args += ["--faults", str(p)]
    for _ in range(3):  # the free port may be taken meanwhile: retry
        ep = f"tcp/127.0.0.1:{free_tcp_port()}"
        proc = subprocess.Popen(
            [sys.executable, "-m", "netsim.relay", "--listen", ep, "--mission", MISSION,
             "--agents", str(agents), "--comm-range", str(comm_range), *args, *extra],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
            cwd=ROOT)
        ready, _, _ = select.select([proc.stdout], [], [], 15.0)
        line = proc.stdout.readline().decode() if ready else ""
        if line.startswith("READY "):
            assert line.split()[1] == ep
            return RelayProc(proc, ep)
        proc.kill()
        err = proc.communicate()[1].decode()
        if "Address already in use" not in err:
            raise AssertionError(f"relay did not start: {line!r} {err}")
    raise AssertionError("no free port")


@pytest.fixture
def relay(tmp_path):
    r = start_relay(tmp_path)
    yield r
    r.stop()


class Client:
    def __init__(self, endpoint, node, peers=False):
        self.inbox: list[tuple[str, bytes]] = []
        self.peer_events: list[tuple[str, int, bool]] = []
        self.t = ZenohTransport(MISSION, node, endpoint,
                                lambda ch, p: self.inbox.append((ch, p)),
                                peer_handler=(lambda *e: self.peer_events.append(e))
                                if peers else None)

    def wait(self, pred, timeout=5.0) -> bool:
        return self.t.run(until=pred, timeout=timeout)

    def radio(self):
        return [m.decode(p) for ch, p in self.inbox if ch == "radio"]


def ack(src, dst, seq=0, stage=0, key=None):
    return m.encode(m.Ack(mission=MISSION, sender=src, recipient=dst, stage=stage, seq=seq,
                          acked_seq=seq), key)


def setup_team(endpoint, xs, key=None):
    agents = [Client(endpoint, Node.agent(i)) for i in range(len(xs))]
    coord = Client(endpoint, Node.coordinator(), peers=True)
    for i, x in enumerate(xs):
        agents[i].t.publish("telemetry", m.encode(
            m.Telemetry(mission=MISSION, sender=i, position=[float(x), 0.0]), key))
    # positions reach the netsim asynchronously (other sessions): wait until it knows them all
    deadline = time.monotonic() + 5
    while None in coord.t.query_stats()["positions"].values():
        assert time.monotonic() < deadline, "telemetry did not reach the netsim"
        time.sleep(0.01)
    return agents, coord


def test_relay_routes_by_range_counts_and_rejects(relay):
    agents, coord = setup_team(relay.endpoint, [0, 1, 5])
    try:
        coord.wait(lambda: sum(ch == "telemetry" for ch, _ in coord.inbox) == 3)
        coord.wait(lambda: {("netsim", 0, True), ("agent", 2, True)} <= set(coord.peer_events))
        agents[0].t.send_radio(1, ack(0, 1, seq=1))   # in range
        agents[0].t.send_radio(2, ack(0, 2, seq=2))   # out of range
        agents[1].t.send_radio(0, ack(1, 0, seq=3))
        assert agents[1].wait(lambda: agents[1].radio())
        assert agents[0].wait(lambda: agents[0].radio())
        assert not agents[2].wait(lambda: agents[2].radio(), timeout=0.3)
        assert [x.seq for x in agents[1].radio()] == [1]
        # a rogue publisher on the tx keys: garbage, and a forged sender
        s = agents[2].t.session
        s.put(f"coopsearch/{MISSION}/radio/tx/2", b"\x00garbage")
        s.put(f"coopsearch/{MISSION}/radio/tx/2", ack(0, 1))
        s.put(f"coopsearch/{MISSION}/telemetry/2", b"junk")
        deadline = time.monotonic() + 5
        while sum(coord.t.query_stats()["rejected"].values()) < 3:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        st = coord.t.query_stats()
        assert st["totals"]["sent"] == 3 and st["totals"]["delivered"] == 2
        assert st["totals"]["dropped_range"] == 1 and st["totals"]["bytes"] > 0
        assert st["per_link"]["0->2"]["dropped_range"] == 1
        assert st["per_stage"]["0"]["sent"] == 3
        assert st["rejected"] == {"malformed": 2, "sender_mismatch": 1}
        assert st["relay"]["forwarded"] == 2 and st["mission"] == MISSION
        # the memory network, fed the same traffic, counts exactly the same
        net = MemoryNetwork(MISSION, 3, 1.5)
        mem = [net.attach(Node.agent(i), lambda c, p: None) for i in range(3)]
        for i, x in enumerate([0, 1, 5]):
            mem[i].publish("telemetry", m.encode(
                m.Telemetry(mission=MISSION, sender=i, position=[float(x), 0.0])))
        net.run_until_idle()
        for src, dst, seq in [(0, 1, 1), (0, 2, 2), (1, 0, 3)]:
            mem[src].send_radio(dst, ack(src, dst, seq=seq))
        net.run_until_idle()
        ms = net.stats()
        assert (ms["totals"], ms["per_link"], ms["per_stage"]) == (
            st["totals"], st["per_link"], st["per_stage"])
        with pytest.raises(TransportError):
            coord.t.send_radio(0, ack(0, 1))
    finally:
        for c in agents + [coord]:
            c.t.close()


def test_stage_control_and_commit_channels(relay):
    agents, coord = setup_team(relay.endpoint, [0, 1, 2])
    try:
        coord.t.wait_for_peers([("agent", 0), ("agent", 2), ("netsim", 0)], timeout=10)
        # peers() lists every token, our own included; agent 1 may still be starting (and a
        # liveliness query may be slow on a loaded machine): ask until it is there.
        t_end = time.monotonic() + 10.0
        while not {("agent", 1), ("coordinator", 0)} <= (seen := coord.t.peers(timeout=2.0)):
            assert time.monotonic() < t_end, seen
        with pytest.raises(TransportError, match="not alive"):
            coord.t.wait_for_peers([("agent", 7)], timeout=0.2)
        coord.t.publish("stage", m.encode(m.StageStart(mission=MISSION, sender=m.COORDINATOR,
                                                        stage=1, deadline_s=1.0)))
        for a in agents:
            assert a.wait(lambda a=a: any(ch == "stage" for ch, _ in a.inbox))
        agents[2].t.publish("commit", m.encode(m.Commit(mission=MISSION, sender=2, stage=1,
                                                        plan=[[2.0, 1.0]], contingency=False)))
        assert coord.wait(lambda: any(ch == "commit" for ch, _ in coord.inbox))
        fired = []
        agents[0].t.call_later(0.05, lambda: fired.append(time.monotonic()))
        t0 = time.monotonic()
        assert agents[0].wait(lambda: fired)
        assert fired[0] - t0 >= 0.05
    finally:
        for c in agents + [coord]:
            c.t.close()


def test_inline_transport_handles_on_arrival_one_call_at_a_time(relay):
    """inline=True: what arrives before the first poll waits for it and is then handled in
    order; afterwards a message is handled as it arrives, on a thread of Zenoh's, with nobody
    polling; a timer due meanwhile waits for the handler; a handler's exception reaches the
    polling thread; run(until=...) returns once a handler made ``until`` true."""
    entered, release = threading.Event(), threading.Event()
    calls: list[tuple[str, int, int]] = []
    overlaps: list[str] = []
    busy = [False]

    def handler(channel: str, payload: bytes) -> None:
        seq = m.decode(payload).seq
        if seq == 9:
            raise ValueError("a bug in a handler")
        overlaps.extend(["handler"] if busy[0] else [])
        busy[0] = True
        calls.append(("msg", seq, threading.get_ident()))
        if seq == 3:
            entered.set()
            release.wait(5.0)
            time.sleep(0.05)  # still inside when the timer below is due
        busy[0] = False

    def timer() -> None:
        overlaps.extend(["timer"] if busy[0] else [])
        calls.append(("timer", -1, threading.get_ident()))

    sender = Client(relay.endpoint, Node.agent(0))
    inline = ZenohTransport(MISSION, Node.agent(1), relay.endpoint, handler, inline=True)
    try:
        for i, t in enumerate((sender.t, inline)):
            t.publish("telemetry", m.encode(m.Telemetry(mission=MISSION, sender=i, position=[float(i), 0.0])))
        deadline = time.monotonic() + 5
        while None in list(sender.t.query_stats()["positions"].values())[:2]:
            assert time.monotonic() < deadline, "telemetry did not reach the netsim"
            time.sleep(0.01)
        sender.t.send_radio(1, ack(0, 1, seq=1))
        sender.t.send_radio(1, ack(0, 1, seq=2))
        while sender.t.query_stats()["per_link"].get("0->1", {}).get("delivered", 0) < 2:
            assert time.monotonic() < deadline + 5, "the relay did not deliver"
            time.sleep(0.01)
        time.sleep(0.2)
        assert calls == []  # nobody has polled yet
        assert inline.poll(0.0) == 2 and [c[:2] for c in calls] == [("msg", 1), ("msg", 2)]
        sender.t.send_radio(1, ack(0, 1, seq=3))
        assert entered.wait(5.0), "an inline handler runs without anybody polling"
        inline.call_later(0.0, timer)  # due now, while the handler runs
        release.set()
        assert inline.run(until=lambda: len(calls) == 4, timeout=5.0)
        assert [c[:2] for c in calls[2:]] == [("msg", 3), ("timer", -1)] and overlaps == []
        assert calls[2][2] != threading.get_ident() == calls[3][2]
        sender.t.send_radio(1, ack(0, 1, seq=4))
        assert inline.run(until=lambda: len(calls) == 5, timeout=5.0)
        sender.t.send_radio(1, ack(0, 1, seq=9))
        with pytest.raises(ValueError, match="a bug"):
            inline.run(timeout=5.0)
    finally:
        inline.close()
        sender.t.close()


def test_relay_delay_fault_latency_and_live_fault(tmp_path, record_property):
    r = start_relay(tmp_path, agents=2, comm_range=10, faults="""
        [[fault]]
        kind = "delay"
        delay_s = 0.2
        from_stage = 1
        until_stage = 2
    """)
    agents, coord = setup_team(r.endpoint, [0, 1])
    try:
        a, b = agents
        # round-trip latency through the relay (stage 0: no delay)
        rtts = []
        for k in range(300):
            n = len(a.inbox)
            t0 = time.perf_counter()
            a.t.send_radio(1, ack(0, 1, seq=k))
            assert b.wait(lambda: len(b.inbox) > k, 2)
            b.t.send_radio(0, ack(1, 0, seq=k))
            assert a.wait(lambda: len(a.inbox) > n, 2)
            rtts.append(time.perf_counter() - t0)
        rtt = statistics.median(rtts)
        record_property("relay_rtt_median_s", rtt)
        print(f"relay round trip (a -> b -> a, 2 radio messages): median {rtt * 1e3:.3f} ms, "
              f"one-way ~{rtt * 5e2:.3f} ms")
        assert rtt < 0.05
        # stage 1 is delayed 0.2 s by the schedule
        t0 = time.monotonic()
        n = len(b.inbox)
        a.t.send_radio(1, ack(0, 1, seq=999, stage=1))
        assert b.wait(lambda: len(b.inbox) > n, 3)
        assert time.monotonic() - t0 >= 0.2
        # a live fault: link down, then cleared
        coord.t.publish("fault", m.encode(m.FaultCommand(
            mission=MISSION, sender=m.COORDINATOR, action="add",
            argument=json.dumps({"kind": "link_down", "a": 0, "b": 1, "name": "cut"}))))
        deadline = time.monotonic() + 5
        while not coord.t.query_stats()["commands"]:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        n = len(b.inbox)
        a.t.send_radio(1, ack(0, 1, seq=1000, stage=2))
        assert not b.wait(lambda: len(b.inbox) > n, 0.3)
        st = coord.t.query_stats()
        assert st["totals"]["dropped_fault"] == 1 and st["totals"]["delayed"] == 1
        assert ("link_down", "start") in [(e["kind"], e["event"]) for e in st["applied"]]
    finally:
        for c in agents + [coord]:
            c.t.close()
        assert r.stop() == 0


AGENT_SCRIPT = """
import sys, time
from netsim.transport import Node
from netsim.zenoh_transport import ZenohTransport
t = ZenohTransport(sys.argv[1], Node.agent(int(sys.argv[3])), sys.argv[2], lambda c, p: None)
print("UP", flush=True)
time.sleep(60)
"""


def test_crash_is_seen_by_liveliness_and_sigterm_exits(tmp_path):
    r = start_relay(tmp_path, agents=2, comm_range=10,
                    extra=["--stats-out", str(tmp_path / "final.json")])
    coord = Client(r.endpoint, Node.coordinator(), peers=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    child = subprocess.Popen([sys.executable, "-c", AGENT_SCRIPT, MISSION, r.endpoint, "1"],
                             stdout=subprocess.PIPE, env=env)
    try:
        assert child.stdout.readline() == b"UP\n"
        assert coord.wait(lambda: ("agent", 1, True) in coord.peer_events)
        child.kill()  # SIGKILL: no goodbye
        t0 = time.monotonic()
        assert coord.wait(lambda: ("agent", 1, False) in coord.peer_events, 5)
        print(f"SIGKILLed agent seen gone after {1e3 * (time.monotonic() - t0):.1f} ms")
        pid = r.proc.pid
        assert r.stop(signal.SIGTERM) == 0
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
        assert coord.wait(lambda: ("netsim", 0, False) in coord.peer_events, 5)
        final = json.loads((tmp_path / "final.json").read_text())
        assert final["mission"] == MISSION and "totals" in final
    finally:
        child.kill()
        child.wait()
        child.stdout.close()
        coord.t.close()
        r.stop(signal.SIGKILL)


def test_relay_exits_with_its_parent_on_stdin_eof(tmp_path):
    r = start_relay(tmp_path, agents=1, comm_range=1, extra=["--watch-stdin"])
    r.proc.stdin.close()
    assert r.proc.wait(10) == 0


def test_authenticated_relay(tmp_path):
    key = os.urandom(32)
    r = start_relay(tmp_path, agents=2, comm_range=10, key=key)
    agents, coord = setup_team(r.endpoint, [0, 1], key=key)
    try:
        agents[0].t.send_radio(1, ack(0, 1, seq=1))           # unsigned: dropped
        agents[0].t.send_radio(1, ack(0, 1, seq=2, key=key))  # signed: delivered
        assert agents[1].wait(lambda: agents[1].radio())
        assert [x.seq for x in agents[1].radio()] == [2]
        assert coord.t.query_stats()["rejected"] == {"mac": 1}
    finally:
        for c in agents + [coord]:
            c.t.close()
        r.stop()


@pytest.mark.parametrize("args, text", [
    (["--mission", "bad/name"], "invalid mission name"),
    (["--agents", "0"], "--agents"),
    (["--faults", "/nonexistent.toml"], "nonexistent"),
])
def test_bad_arguments_exit_2(args, text):
    base = {"--listen": f"tcp/127.0.0.1:{free_tcp_port()}", "--mission": MISSION,
            "--agents": "2", "--comm-range": "1"}
    for k, v in zip(args[::2], args[1::2]):
        base[k] = v
    argv = [x for kv in base.items() for x in kv]
    p = subprocess.run([sys.executable, "-m", "netsim.relay", *argv], capture_output=True,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=30)
    assert p.returncode == 2 and p.stdout == b""
    err = p.stderr.decode().strip()
    assert text in err and len(err.splitlines()) == 1


def test_port_in_use_exits_1(tmp_path):
    r = start_relay(tmp_path, agents=1, comm_range=1)
    try:
        p = subprocess.run([sys.executable, "-m", "netsim.relay", "--listen", r.endpoint,
                            "--mission", MISSION, "--agents", "1", "--comm-range", "1"],
                           capture_output=True, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                           timeout=30)
        assert p.returncode == 1 and b"Address already in use" in p.stderr
    finally:
        r.stop()


def test_client_without_router_fails_fast():
    t0 = time.monotonic()
    with pytest.raises(TransportError, match="cannot open"):
        ZenohTransport(MISSION, Node.agent(0), f"tcp/127.0.0.1:{free_tcp_port()}",
                       lambda c, p: None, connect_timeout=0.3)
    assert time.monotonic() - t0 < 5
