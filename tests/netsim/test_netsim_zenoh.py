"""Real processes: the relay (python -m netsim.relay) and Zenoh client transports."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from _wait import wait_until

import netsim.zenoh_transport as zenoh_transport
from netsim import keys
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

    def seqs(self):
        """The ``seq`` of every radio message received, in arrival order."""
        return [x.seq for x in self.radio()]


def ack(src, dst, seq=0, stage=0, key=None):
    return m.encode(m.Ack(mission=MISSION, sender=src, recipient=dst, stage=stage, seq=seq,
                          acked_seq=seq), key)


def setup_team(endpoint, xs, keys=None):
    agents = [Client(endpoint, Node.agent(i)) for i in range(len(xs))]
    coord = Client(endpoint, Node.coordinator(), peers=True)
    for i, x in enumerate(xs):
        agents[i].t.publish("telemetry", m.encode(
            m.Telemetry(mission=MISSION, sender=i, position=[float(x), 0.0]), keys and keys.agent_key(i)))
    # positions reach the netsim asynchronously (other sessions): wait until it knows them all
    wait_until(lambda: None not in coord.t.query_stats()["positions"].values(), 5,
               "the netsim to know every agent's position (telemetry)")
    return agents, coord


def test_relay_routes_by_range_counts_and_rejects(relay):
    agents, coord = setup_team(relay.endpoint, [0, 1, 5])
    try:
        # (the coordinator receives no telemetry: the netsim's positions above say it arrived)
        assert coord.wait(lambda: {("netsim", 0, True), ("agent", 2, True)} <= set(coord.peer_events))
        agents[0].t.send_radio(1, ack(0, 1, seq=1))   # in range
        agents[0].t.send_radio(2, ack(0, 2, seq=2))   # out of range
        agents[1].t.send_radio(0, ack(1, 0, seq=3))
        assert agents[1].wait(lambda: agents[1].radio())
        assert agents[0].wait(lambda: agents[0].radio())
        assert agents[1].seqs() == [1] and agents[0].seqs() == [3]
        # a rogue publisher on the tx keys: garbage, and a forged sender
        s = agents[2].t.session
        s.put(f"coopsearch/{MISSION}/radio/tx/2", b"\x00garbage")
        s.put(f"coopsearch/{MISSION}/radio/tx/2", ack(0, 1))
        s.put(f"coopsearch/{MISSION}/telemetry/2", b"junk")
        wait_until(lambda: sum(coord.t.query_stats()["rejected"].values()) >= 3, 5,
                   "the netsim to reject the rogue's three publications")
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
        # Nothing reached agent 2 (out of everyone's range): move it into agent 1's range and
        # have agent 1 send it one message. The netsim publishes each inbox's copies in the
        # order it routes them, so had it passed agent 2 the out-of-range copy (seq 2, routed
        # long before), agent 2 would get that one first.
        agents[2].t.publish("telemetry", m.encode(
            m.Telemetry(mission=MISSION, sender=2, position=[2.0, 0.0])))
        wait_until(lambda: coord.t.query_stats()["positions"]["2"] == [2.0, 0.0], 5,
                   "the netsim to see agent 2 move")
        agents[1].t.send_radio(2, ack(1, 2, seq=4))
        assert agents[2].wait(lambda: agents[2].radio())
        assert agents[2].seqs() == [4]
    finally:
        for c in agents + [coord]:
            c.t.close()


def test_stage_control_and_commit_channels(relay):
    agents, coord = setup_team(relay.endpoint, [0, 1, 2])
    try:
        coord.t.wait_for_peers([("agent", 0), ("agent", 2), ("netsim", 0)], timeout=10)
        # peers() lists every token, our own included; agent 1 may still be starting (and a
        # liveliness query may be slow on a loaded machine): ask until it is there.
        wait_until(lambda: {("agent", 1), ("coordinator", 0)} <= coord.t.peers(timeout=2.0), 10,
                   lambda: f"agent 1 and our own token among the peers {sorted(coord.t.peers())}")
        with pytest.raises(TransportError, match="not alive"):
            coord.t.wait_for_peers([("agent", 7)], timeout=0.2)
        coord.t.publish("stage", m.encode(m.StageStart(mission=MISSION, sender=m.COORDINATOR,
                                                        stage=1, deadline_s=1.0)))
        for a in agents:
            assert a.wait(lambda a=a: any(ch == "stage" for ch, _ in a.inbox))
        agents[2].t.publish("commit", m.encode(m.Commit(mission=MISSION, sender=2, stage=1,
                                                        plan=[[2.0, 1.0]], contingency=False)))
        assert coord.wait(lambda: any(ch == "commit" for ch, _ in coord.inbox))
        # Timers run by due time, whatever the machine's speed: the one due in an hour was
        # scheduled first (were delays ignored, it would run first), the 50 ms one runs alone.
        fired = []
        hour = agents[0].t.call_later(3600.0, lambda: fired.append("hour"))
        agents[0].t.call_later(0.05, lambda: fired.append("soon"))
        assert agents[0].wait(lambda: fired)
        assert fired == ["soon"]
        hour.cancel()
    finally:
        for c in agents + [coord]:
            c.t.close()


def test_inline_transport_handles_on_arrival_one_call_at_a_time(relay):
    """inline=True: what arrives before the first poll waits for it and is then handled in
    order; afterwards a message is handled as it arrives, on a thread of Zenoh's, with nobody
    polling; a timer due meanwhile waits for the handler; a handler's exception reaches the
    polling thread; run(until=...) returns once a handler made ``until`` true."""
    entered, polling = threading.Event(), threading.Event()
    calls: list[tuple[str, int, int]] = []
    overlaps: list[str] = []
    busy = [False]
    main = threading.get_ident()

    def handler(channel: str, payload: bytes) -> None:
        seq = m.decode(payload).seq
        if seq == 9:
            raise ValueError("a bug in a handler")
        overlaps.extend(["handler"] if busy[0] else [])
        busy[0] = True
        calls.append(("msg", seq, threading.get_ident()))
        if seq == 3:
            entered.set()
            # Until the polling thread runs (and the timer below is due), then a slow
            # handler: the scenario is a timer falling due while a handler runs, which must
            # wait for it. (A sleep as the handler's work, not as synchronisation.)
            if not polling.wait(5.0):
                raise AssertionError("the polling thread never ran")
            time.sleep(0.05)
        busy[0] = False

    def four_calls() -> bool:
        if threading.get_ident() == main:
            polling.set()
        return len(calls) == 4

    def timer() -> None:
        overlaps.extend(["timer"] if busy[0] else [])
        calls.append(("timer", -1, threading.get_ident()))

    sender = Client(relay.endpoint, Node.agent(0))
    inline = ZenohTransport(MISSION, Node.agent(1), relay.endpoint, handler, inline=True)
    # A second subscriber to agent 1's inbox on the same session: says when a message has
    # reached the inline transport's session (declared before the telemetry below, so routed
    # once the netsim knows agent 1's position).
    arrived: list[int] = []
    probe = inline.session.declare_subscriber(keys.radio_rx(MISSION, 1),
                                              lambda sample: arrived.append(1))
    try:
        for i, t in enumerate((sender.t, inline)):
            t.publish("telemetry", m.encode(m.Telemetry(mission=MISSION, sender=i, position=[float(i), 0.0])))
        wait_until(lambda: None not in list(sender.t.query_stats()["positions"].values())[:2], 5,
                   "the netsim to know both positions (telemetry)")
        sender.t.send_radio(1, ack(0, 1, seq=1))
        sender.t.send_radio(1, ack(0, 1, seq=2))
        wait_until(lambda: len(arrived) == 2, 10, "both messages to reach agent 1's session")
        assert calls == []  # arrived, but nobody has polled yet
        assert inline.run(until=lambda: len(calls) == 2, timeout=5.0)
        assert [c[:2] for c in calls] == [("msg", 1), ("msg", 2)]
        sender.t.send_radio(1, ack(0, 1, seq=3))
        assert entered.wait(5.0), "an inline handler runs without anybody polling"
        inline.call_later(0.0, timer)  # due now, while the handler runs
        assert inline.run(until=four_calls, timeout=5.0)
        assert [c[:2] for c in calls[2:]] == [("msg", 3), ("timer", -1)] and overlaps == []
        assert calls[2][2] != threading.get_ident() == calls[3][2]
        sender.t.send_radio(1, ack(0, 1, seq=4))
        assert inline.run(until=lambda: len(calls) == 5, timeout=5.0)
        sender.t.send_radio(1, ack(0, 1, seq=9))
        with pytest.raises(ValueError, match="a bug"):
            inline.run(timeout=5.0)
    finally:
        probe.undeclare()
        inline.close()
        sender.t.close()


def test_relay_delay_fault_holds_copies_and_live_link_fault(tmp_path):
    """A delay fault holds a copy back and releases it when due; a live link-down drops, a
    live clear ends it. Judged by order and counters, not by the clock: the relay publishes
    each inbox's copies in the order it routes them, so a copy it did not hold (or drop)
    would reach the recipient before the ones sent after it. (The relay's round-trip time is
    measured in ``make bench``, section transport.)"""
    r = start_relay(tmp_path, agents=2, comm_range=10, faults="""
        [[fault]]
        kind = "delay"
        delay_s = 3600.0
        from_stage = 1
        until_stage = 2

        [[fault]]
        kind = "delay"
        delay_s = 0.2
        from_stage = 3
        until_stage = 4
    """)
    agents, coord = setup_team(r.endpoint, [0, 1])
    try:
        a, b = agents
        # stage 0, no fault: a round trip through the relay
        a.t.send_radio(1, ack(0, 1, seq=0))
        assert b.wait(lambda: b.seqs() == [0])
        b.t.send_radio(0, ack(1, 0, seq=0))
        assert a.wait(lambda: a.seqs() == [0])
        # stage 1 is delayed an hour: held. Stage 0, sent after it, overtakes it.
        a.t.send_radio(1, ack(0, 1, seq=1, stage=1))
        a.t.send_radio(1, ack(0, 1, seq=2, stage=0))
        assert b.wait(lambda: 2 in b.seqs())
        assert b.seqs() == [0, 2]
        st = coord.t.query_stats()
        assert st["totals"]["delayed"] == 1 and st["relay"]["delayed_queued"] == 1
        # stage 3 is delayed 0.2 s: held too (counted), then released by the relay itself
        forwarded = st["relay"]["forwarded"]
        a.t.send_radio(1, ack(0, 1, seq=3, stage=3))
        assert b.wait(lambda: 3 in b.seqs())
        assert b.seqs() == [0, 2, 3]
        st = coord.t.query_stats()
        assert st["totals"]["delayed"] == 2 and st["relay"]["delayed_queued"] == 1  # the hour's
        assert st["relay"]["forwarded"] == forwarded + 1
        # a live fault: link down, then cleared (each applied before the next message: the
        # netsim's command log says so, and it routes under one lock)
        for action, argument in (("add", json.dumps({"kind": "link_down", "a": 0, "b": 1, "name": "cut"})),
                                 ("clear", "cut")):
            done = len(coord.t.query_stats()["commands"])
            coord.t.publish("fault", m.encode(m.FaultCommand(
                mission=MISSION, sender=m.COORDINATOR, action=action, argument=argument)))
            wait_until(lambda done=done: len(coord.t.query_stats()["commands"]) > done, 5,
                       f"the netsim to apply the {action} command")
            a.t.send_radio(1, ack(0, 1, seq=4 if action == "add" else 5, stage=2))
        assert b.wait(lambda: 5 in b.seqs())
        assert b.seqs() == [0, 2, 3, 5]  # seq 4, sent while the link was down, is not
        st = coord.t.query_stats()
        assert [c.get("action") for c in st["commands"]] == ["add", "clear"], st["commands"]
        assert st["totals"]["dropped_fault"] == 1 and st["totals"]["delayed"] == 2
        assert st["per_link"]["0->1"]["dropped_fault"] == 1
        assert [(e["kind"], e["event"]) for e in st["applied"] if e["kind"] == "link_down"] == [
            ("link_down", "start"), ("link_down", "end")]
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
time.sleep(60)  # alive (its token held) until the test SIGKILLs it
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
        child.kill()  # SIGKILL: no goodbye (how soon it is seen: make bench, section transport)
        assert coord.wait(lambda: ("agent", 1, False) in coord.peer_events, 5)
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
    key = os.urandom(32)  # the mission secret every part derives its keys from
    keys = m.Keyring.from_secret(key, m.Party.NETSIM, 2)
    r = start_relay(tmp_path, agents=2, comm_range=10, key=key)
    agents, coord = setup_team(r.endpoint, [0, 1], keys=keys)
    try:
        agents[0].t.send_radio(1, ack(0, 1, seq=1))  # unsigned: dropped
        agents[0].t.send_radio(1, ack(0, 1, seq=2, key=keys.agent_key(1)))  # agent 1's key on agent 0's: dropped
        agents[0].t.send_radio(1, ack(0, 1, seq=3, key=keys.agent_key(0)))  # agent 0's own: delivered
        assert agents[1].wait(lambda: agents[1].radio())
        assert [x.seq for x in agents[1].radio()] == [3]
        [(_, payload)] = [x for x in agents[1].inbox if x[0] == "radio"]
        assert m.verify(payload, keys.delivery_key(1))  # re-signed for agent 1
        stats = coord.t.query_stats(key=keys.coordinator_key())  # signed with the coordinator's key
        assert stats["rejected"] == {"mac": 2} and stats["refused_by_sender"] == {"0": 2}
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


class _VirtualTime:
    """Stands in for the ``time`` module of :mod:`netsim.zenoh_transport`: ``sleep`` advances
    ``monotonic`` at once, so the retry loop runs on a clock the test controls."""

    def __init__(self) -> None:
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


def test_client_without_router_gives_up_after_connect_timeout(monkeypatch):
    """No router: the client retries until connect_timeout has passed on its clock, then
    raises; not before, not after."""
    clock = _VirtualTime()
    attempts: list[float] = []
    real_open = zenoh_transport.zenoh.open

    def counted_open(conf):
        attempts.append(clock.now)
        return real_open(conf)

    monkeypatch.setattr(zenoh_transport, "time", clock)
    monkeypatch.setattr(zenoh_transport.zenoh, "open", counted_open)
    with pytest.raises(TransportError, match="cannot open"):
        ZenohTransport(MISSION, Node.agent(0), f"tcp/127.0.0.1:{free_tcp_port()}",
                       lambda c, p: None, connect_timeout=0.3)
    assert len(attempts) >= 2 and attempts[-2] < 0.3 <= attempts[-1], attempts
