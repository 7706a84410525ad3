"""Exit statuses are consistent (0 done, 1 runtime failure, 2 bad input, 3 no feasible plan,
130 interrupted) and documented in one table, which these tests read."""

from __future__ import annotations

import argparse
import os
import re
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import agent.main as agent_main
import netsim.relay as relay
import netsim.zenoh_transport as zt
from coordinator.deploy import DeployError
from coordinator.errors import CoordinatorError
from coordinator.experiments import SweepError
from coordinator.mission.docker_engine import EngineError, ImageError
from coordinator.mission.launcher import LaunchError
from coordinator.recording.stream import RecordingError
from coordinator.viewer.errors import ViewerError, ViewerInputError
from planners import InfeasibleError
from scenario import ScenarioError

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "scenario.toml"


def _documented() -> dict[int, str]:
    text = (ROOT / "docs" / "formats.md").read_text()
    table = text[text.index("### Errors and exit statuses"):].split("\n\n")[2]
    return {int(m.group(1)): m.group(2) for m in re.finditer(r"^\| (\d+) \| ([^|]+) \|", table, re.MULTILINE)}


def test_one_table_documents_every_status() -> None:
    documented = _documented()
    assert sorted(documented) == [0, 1, 2, 3, 130]
    assert documented[0].startswith("done") and documented[1].startswith("a runtime failure")
    assert documented[2].startswith("bad input")
    assert documented[130].startswith("interrupted")


@pytest.mark.parametrize(("error", "status"), [
    (CoordinatorError, 1), (LaunchError, 1), (EngineError, 1), (SweepError, 1), (RecordingError, 1),
    (ViewerError, 1), (ScenarioError, 2), (DeployError, 2), (ImageError, 2), (ViewerInputError, 2),
    (InfeasibleError, 3),
])
def test_each_error_says_what_kind_of_failure_it_is(error: type[Exception], status: int) -> None:
    """Runtime failures (an engine, a scheduler, a recorder, a part) are 1; what the user gave
    and must change is 2."""
    assert error.exit_status == status  # type: ignore[attr-defined]
    assert status in _documented()


def test_a_netsim_stopped_with_ctrl_c_exits_130_and_with_sigterm_0(monkeypatch: pytest.MonkeyPatch) -> None:
    class SignalledRelay:
        """Sends the signal under test as soon as the netsim runs (its handlers are installed)."""

        sig = signal.SIGINT

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            pass

        def start(self) -> None:
            os.kill(os.getpid(), self.sig)

        def stats(self) -> dict[str, Any]:
            return {}

        def close(self) -> None:
            pass

    monkeypatch.setattr(relay, "Relay", SignalledRelay)
    monkeypatch.setattr(relay, "use_mission_runtime", lambda *runtime: None)
    p = argparse.ArgumentParser()
    relay.configure_parser(p)
    args = p.parse_args(["--listen", "tcp/127.0.0.1:7447", "--agents", "2", "--comm-range", "5"])
    saved = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        assert relay.run(args) == 130
        SignalledRelay.sig = signal.SIGTERM
        assert relay.run(args) == 0
    finally:
        signal.signal(signal.SIGINT, saved[0])
        signal.signal(signal.SIGTERM, saved[1])


def test_an_agent_that_gives_up_on_its_coordinator_exits_1_and_says_so(monkeypatch: pytest.MonkeyPatch,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    class CoordinatorComesAndGoes:
        """The coordinator's token appears, then goes for good."""

        def __init__(self, mission: str, node: Any, connect: str, handler: Any, *,
                     peer_handler: Callable[[str, int, bool], None], **kwargs: Any) -> None:
            self.peer_handler = peer_handler

        def __enter__(self) -> CoordinatorComesAndGoes:
            return self

        def __exit__(self, *exc: object) -> None:
            pass

        def publish(self, channel: str, payload: bytes) -> None:
            pass

        def now(self) -> float:
            return 0.0

        def call_later(self, delay: float, fn: Callable[[], None]) -> Any:
            return type("T", (), {"cancel": lambda self: None})()

        def run(self, until: Callable[[], bool]) -> bool:
            self.peer_handler("coordinator", 0, True)
            self.peer_handler("coordinator", 0, False)
            while not until():
                pass
            return True

    monkeypatch.setattr(zt, "ZenohTransport", CoordinatorComesAndGoes)
    monkeypatch.setattr(zt, "use_mission_runtime", lambda *runtime: None)
    monkeypatch.setenv("COOPSEARCH_KEY", "5f" * 32)
    code = agent_main.main(["--id", "0", "--connect", "tcp/127.0.0.1:7447", "--coordinator-grace", "0",
                            str(SCENARIO)])
    assert code == 1
    assert capsys.readouterr().err.strip() == (
        "coopsearch agent 0: error: the coordinator stayed out of sight longer than its grace: gave up")
