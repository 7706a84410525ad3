"""Start-up that says what it waits for: the agents missing by id (a live line on a terminal,
the error on timeout), the netsim's MAC refusals as "its key differs", a router that does not
answer, and a warning for a part without a key on an endpoint other than loopback."""

from __future__ import annotations

import argparse
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from _cli import run

import agent.main as agent_main
import netsim.relay as relay
import netsim.zenoh_transport as zt
from coordinator.cli.progress import StatusLine
from coordinator.mission import HandStartedTeam, registry
from coordinator.mission.launcher import LaunchError
from coordinator.mission.readiness import Phase, Waiting, id_ranges, key_differs, not_ready_message
from netsim.endpoints import is_loopback, no_key_warning
from netsim.errors import TransportError

pytestmark = pytest.mark.unit

ENDPOINT = "tcp/192.0.2.7:7447"  # TEST-NET-1: never reached, only named
SCENARIO = Path(__file__).resolve().parents[2] / "examples" / "scenario.toml"


class FakeClock:
    def __init__(self) -> None:
        self.hellos: dict[int, int] = {}
        self.up: set[int] = set()  # what liveliness events said: nothing (the transport's query tells)


class FakeTransport:
    """Liveliness of ``up`` agents; Hellos of ``hello`` ones arrive on the first run."""

    def __init__(self, up: set[int], hello: set[int], clock: FakeClock, stats: dict[str, Any]) -> None:
        self.up, self.hello, self.clock, self.stats = up, hello, clock, stats

    def peers(self, role: str | None = None, timeout: float = 1.0) -> set[tuple[str, int]]:
        return {("agent", i) for i in self.up} | {("netsim", 0)}

    def run(self, until: Callable[[], bool] | None = None, timeout: float | None = None) -> bool:
        self.clock.hellos.update({i: 100 + i for i in self.hello})
        return bool(until and until())

    def poll(self, timeout: float = 0.0) -> int:
        return 0

    def query_stats(self, timeout: float = 2.0, key: bytes | None = None) -> dict[str, Any]:
        return self.stats


def _team(up: set[int], hello: set[int], stats: dict[str, Any] | None = None,
          seen: list[Waiting] | None = None) -> tuple[HandStartedTeam, FakeClock]:
    team = HandStartedTeam(ENDPOINT, on_waiting=None if seen is None else seen.append)
    team.n = 3
    clock = FakeClock()
    team._transport = FakeTransport(up, hello, clock, stats or {})
    return team, clock


def test_agents_that_never_come_up_are_named_and_shown_while_waited_for() -> None:
    seen: list[Waiting] = []
    team, clock = _team({0, 2}, {0, 2}, seen=seen)
    with pytest.raises(LaunchError) as err:
        team.await_ready(clock, 0.3)  # type: ignore[arg-type]
    assert str(err.value) == "agent 1 did not come up within 0 s (no liveliness token)"
    assert seen and all(w.phase is Phase.UP and w.missing == (1,) for w in seen)
    assert seen[-1].line().startswith("waiting for agent 1 to come up (2 of 3 up; ")


def test_agents_up_without_a_hello_are_named_with_what_the_netsim_refused() -> None:
    """The hook for the netsim's ``refused_by_sender``: an agent whose MACs it refused has a
    key that differs."""
    stats = {"refused_by_sender": {"2": 5, "0": 0}}
    team, clock = _team({0, 1, 2}, {0}, stats=stats)
    with pytest.raises(LaunchError) as err:
        team.await_ready(clock, 0.3)  # type: ignore[arg-type]
    message = str(err.value)
    assert message.startswith("agents 1, 2 did not say Hello within 0 s")
    assert message.endswith("; agent 2: the netsim refused its messages for their MAC: its key differs")
    assert "agent 1:" not in message


def test_a_team_that_is_all_there_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    team, clock = _team({0, 1, 2}, {0, 1, 2})
    team.mission = "m"
    registered: list[str] = []
    monkeypatch.setattr(registry, "register", lambda mission, endpoint, key, **_: registered.append(mission))
    assert team.await_ready(clock, 5.0) >= 0.0  # type: ignore[arg-type]
    assert registered == ["m"]


def test_what_the_start_up_says() -> None:
    assert id_ranges([7, 0, 1, 2, 5, 8]) == "0-2, 5, 7, 8"
    assert not_ready_message(Phase.UP, [3], 60) == "agent 3 did not come up within 60 s (no liveliness token)"
    assert not_ready_message(Phase.ROUTER, [], 5).startswith("the netsim's router did not answer within 5 s")
    w = Waiting(Phase.HELLO, (4, 5, 6), 7, 12.4, 60, ENDPOINT)
    assert w.line() == "waiting for agents 4-6 to say Hello (4 of 7 did; 12 s of 60 s)"
    router = Waiting(Phase.ROUTER, (), 7, 1.0, 60, ENDPOINT).line()
    assert router == f"waiting for the netsim's router at {ENDPOINT} (1 s of 60 s)"
    for stats in ({}, {"refused_by_sender": "junk"}, {"refused_by_sender": {"1": "x"}}):
        assert key_differs("m", [1], stats) == "m"


def test_the_live_line_is_drawn_on_a_terminal_only() -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, pipe = Tty(), io.StringIO()
    for stream in (tty, pipe):
        line = StatusLine(stream=stream, min_interval_s=0.0)
        line.show("waiting for agent 1 to come up")
        line.show("waiting for agent 1 to come up")  # unchanged: not redrawn
        line.close()
    assert tty.getvalue() == "\r\x1b[2Kwaiting for agent 1 to come up\r\x1b[2K"
    assert pipe.getvalue() == ""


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
    monkeypatch.setattr(zt, "use_mission_runtime", lambda *runtime: None)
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
    monkeypatch.setattr(relay, "use_mission_runtime", lambda *runtime: None)
    monkeypatch.delenv("COOPSEARCH_KEY", raising=False)
    monkeypatch.delenv("COOPSEARCH_KEY_FILE", raising=False)
    p = argparse.ArgumentParser()
    relay.configure_parser(p)
    for listen, warned in (("tcp/0.0.0.0:7447", True), ("tcp/127.0.0.1:7447", False)):
        assert relay.run(p.parse_args(["--listen", listen, "--agents", "3", "--comm-range", "5"])) == 1
        err = capsys.readouterr().err
        assert ("netsim: warning: no mission key, and tcp/0.0.0.0:7447 is not a loopback endpoint" in err) is warned


def test_a_hand_started_mission_names_the_router_it_cannot_reach_and_warns_without_a_key(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """``mission --no-spawn --wait SECONDS``: the wait bounds reaching the router too."""
    tried: list[float] = []

    class Unreachable:
        def __init__(self, *args: Any, connect_timeout: float, on_retry: Callable[[int, float], None],
                     **kwargs: Any) -> None:
            tried.append(connect_timeout)
            on_retry(1, 0.05)
            raise TransportError(f"cannot open zenoh session to {ENDPOINT} (9 attempts in 0.5 s): refused")

    monkeypatch.setattr(zt, "ZenohTransport", Unreachable)
    monkeypatch.delenv("COOPSEARCH_KEY", raising=False)
    monkeypatch.delenv("COOPSEARCH_KEY_FILE", raising=False)
    code, out, err = run(capsys, "mission", SCENARIO, "--no-spawn", "--connect", ENDPOINT, "--wait", "0.5")
    assert code == 1 and out == "" and tried == [0.5]
    lines = err.splitlines()
    assert lines[0].startswith(f"coopsearch: warning: no mission key, and {ENDPOINT} is not a loopback endpoint")
    assert lines[1] == (f"coopsearch: error: cannot reach the netsim: cannot open zenoh session to {ENDPOINT} "
                        "(9 attempts in 0.5 s): refused")
    assert len(lines) == 2
