"""Found while writing the real-process security tests: ``--watch-stdin`` children abort.

Both the netsim relay and the agent watch their stdin from a daemon thread blocked in
``sys.stdin.buffer.read``. When such a process ends for another reason (an agent after
Shutdown, the relay after SIGTERM) while the pipe is still open, CPython cannot take the
BufferedReader's lock at interpreter shutdown and aborts: ``Fatal Python error:
_enter_buffered_busy``, exit status -6 (SIGABRT, possibly a core dump). The launcher never
sees it, because it closes the pipes only after the agents have already gone.

Fix (in ``agent/main.py`` and ``netsim/relay.py``): read the raw descriptor,
``while os.read(sys.stdin.fileno(), 4096): ...``, which takes no Python-level lock.
"""

from __future__ import annotations

import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from _security_procs import ROOT, HandMission, write_key

from netsim import messages as m
from netsim.transport import Node
from netsim.zenoh_transport import ZenohTransport, free_tcp_port

pytestmark = pytest.mark.processes

EXAMPLE1 = ROOT / "scenario" / "builtin" / "example1.toml"


def test_relay_exits_0_on_sigterm_with_watch_stdin() -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    p = subprocess.Popen([sys.executable, "-m", "netsim.relay", "--listen", ep, "--mission", "hyg",
                          "--agents", "2", "--comm-range", "5", "--watch-stdin"],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         cwd=ROOT)
    try:
        ready, _, _ = select.select([p.stdout], [], [], 15.0)
        assert ready and p.stdout.readline().startswith(b"READY")  # type: ignore[union-attr]
        p.send_signal(signal.SIGTERM)
        rc = p.wait(timeout=10)
        err = p.stderr.read().decode(errors="replace")  # type: ignore[union-attr]
    finally:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=10)
        for f in (p.stdin, p.stdout, p.stderr):
            if f:
                f.close()
    assert rc == 0, f"exit {rc}: {err[-300:]}"


def test_agent_exits_0_after_shutdown_with_watch_stdin(tmp_path: Path) -> None:
    key_file = tmp_path / "k"
    key = write_key(key_file)
    with HandMission(EXAMPLE1, 1, key_file, tmp_path) as hm:
        coord = ZenohTransport(hm.mission, Node.coordinator(), hm.endpoint, lambda ch, p: None)
        try:
            coord.wait_for_peers([("agent", 0)], timeout=20)
            coord.publish("stage", m.encode(m.Shutdown(mission=hm.mission, sender=m.COORDINATOR,
                                                       reason="test"),
                                           m.Keyring.from_secret(key, m.Party.COORDINATOR, 1).control_key()))
            rc = hm.wait_agents(timeout=15)[0]
        finally:
            coord.close()
        stats = hm.agent_stats()[0]
    assert stats.get("done") and stats.get("shutdown_reason") == "test", stats
    assert rc == 0, f"agent exit status {rc}"
