"""Start-up that says what is wrong: a router that does not answer, and a warning for a part
without a key on an endpoint other than loopback."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import agent.main as agent_main
import netsim.relay as relay
import netsim.zenoh_transport as zt
from netsim.endpoints import is_loopback, no_key_warning
from netsim.errors import TransportError

pytestmark = pytest.mark.unit

ENDPOINT = "tcp/192.0.2.7:7447"  # TEST-NET-1: never reached, only named
SCENARIO = Path(__file__).resolve().parents[2] / "examples" / "scenario.toml"


@pytest.mark.parametrize(("endpoint", "loopback"), [
    ("tcp/127.0.0.1:7447", True), ("tcp/127.8.9.1:7447", True), ("tcp/[::1]:7447", True),
    ("tcp/localhost:7447", True), ("unixsock-stream//tmp/z.sock", True), ("tcp/127.0.0.1:7447#iface=lo", True),
    ("tcp/0.0.0.0:7447", False), ("tcp/10.0.0.3:7447", False), ("tls/netsim.example:7447", False),
    ("tcp/[2001:db8::1]:7447", False), ("nonsense", False),
])
def test_which_endpoints_stay_on_this_machine(endpoint: str, loopback: bool) -> None:
    assert is_loopback(endpoint) is loopback
    assert (no_key_warning(endpoint) is None) is loopback


def test_an_agent_that_cannot_reach_its_router_says_so_and_warns_without_a_key(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    class Unreachable:
        def __init__(self, *args: Any, on_retry: Callable[[int, float], None], **kwargs: Any) -> None:
            on_retry(1, 0.05)
            on_retry(2, 0.1)
            raise TransportError(f"cannot open zenoh session to {ENDPOINT} (200 attempts in 10.0 s): refused")

    monkeypatch.setattr(zt, "ZenohTransport", Unreachable)
    monkeypatch.setattr(zt, "use_mission_runtime", lambda: None)
    monkeypatch.delenv("COOPSEARCH_KEY", raising=False)
    monkeypatch.delenv("COOPSEARCH_KEY_FILE", raising=False)
    assert agent_main.main(["--id", "1", "--connect", ENDPOINT, str(SCENARIO)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"coopsearch agent 1: warning: no mission key, and {ENDPOINT} is not a loopback")
    assert err[1] == (f"coopsearch agent 1: the router at {ENDPOINT} does not answer yet; retrying for up to "
                      f"{agent_main.CONNECT_TIMEOUT_S:.0f} s")
    assert err[2] == f"coopsearch agent 1: error: cannot open zenoh session to {ENDPOINT} (200 attempts in 10.0 s): refused"
    assert len(err) == 3


def test_a_netsim_without_a_key_on_an_open_endpoint_warns(monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    def cannot_listen(self: Any) -> None:
        raise TransportError("cannot open zenoh session: address in use")

    monkeypatch.setattr(relay.Relay, "start", cannot_listen)
    monkeypatch.setattr(relay, "use_mission_runtime", lambda: None)
    monkeypatch.delenv("COOPSEARCH_KEY", raising=False)
    monkeypatch.delenv("COOPSEARCH_KEY_FILE", raising=False)
    p = argparse.ArgumentParser()
    relay.configure_parser(p)
    for listen, warned in (("tcp/0.0.0.0:7447", True), ("tcp/127.0.0.1:7447", False)):
        assert relay.run(p.parse_args(["--listen", listen, "--agents", "3", "--comm-range", "5"])) == 1
        err = capsys.readouterr().err
        assert ("netsim: warning: no mission key, and tcp/0.0.0.0:7447 is not a loopback endpoint" in err) is warned
