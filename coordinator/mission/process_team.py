"""Teams of OS processes over Zenoh: spawned by the coordinator, or started by hand.

:class:`ZenohTeam` is everything after the parts are up: the coordinator's Zenoh session to the
netsim's router, waiting for every agent's liveliness and Hello, running the stages, the mission
registry entry (``coopsearch fault MISSION ...`` finds it there) and the netsim's statistics at
the end. :class:`SpawnedTeam` also starts the netsim and one agent process per UAV (spawned,
never forked; each watches its stdin, so nothing outlives the mission), kills and restarts them
for crash faults. :class:`HandStartedTeam` connects to parts started with ``coopsearch netsim``
and ``coopsearch agent``, on this machine or others.
"""

from __future__ import annotations

import atexit
import secrets
import shutil
import time
from collections.abc import Callable
from typing import Any

from coordinator.errors import CoordinatorError
from netsim.endpoints import no_key_warning
from netsim.errors import NetsimError
from netsim.messages import Keyring, Party, draw_secret, load_keyring, party_file
from netsim.transport import Handler, Node, PeerHandler, Transport

from . import registry
from .launcher import Child, LaunchError, Processes
from .pair_dirs import make_pair_dir
from .readiness import Phase, Waiting, key_differs, not_ready_message
from .stage_clock import StageClock
from .team import TeamSetup

__all__ = ["STATS_TIMEOUT_S", "NOT_READY_STATS_TIMEOUT_S", "ZenohTeam", "SpawnedTeam", "HandStartedTeam", "await_agents_gone"]

#: How long the end of a mission waits for the netsim's statistics, seconds (the answer
#: normally takes milliseconds; a netsim that is gone fails the mission after this).
STATS_TIMEOUT_S = 10.0
#: How long a start-up that timed out asks the netsim why (the MACs it refused), seconds.
NOT_READY_STATS_TIMEOUT_S = 2.0


def await_agents_gone(transport: Any, timeout_s: float = 3.0) -> None:
    """After Shutdown: wait until the agents have left (their tokens are gone), so that the
    last stage's acks and updates, still in flight, are counted too."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and transport.peers("agent", timeout=0.5):
        time.sleep(0.02)


class ZenohTeam:
    """A team whose parts are reachable through a Zenoh router at :attr:`endpoint`.

    Parameters
    ----------
    zenoh_config : str, optional
        Zenoh JSON5 config of the coordinator's client session (user/password, TLS).
    on_waiting : callable, optional
        Called with a :class:`~coordinator.mission.readiness.Waiting` every few tenths of a
        second while the start-up waits for the router or for agents (a live line).
    """

    transport_name = "zenoh"
    can_disconnect = False

    def __init__(self, *, zenoh_config: str | None = None,
                 on_waiting: Callable[[Waiting], None] | None = None) -> None:
        self.zenoh_config = zenoh_config
        self.on_waiting = on_waiting
        self.mission = ""
        self.keys: Keyring | None = None
        self.endpoint = ""
        self.n = 0
        self._transport: Any = None
        self._t0 = time.monotonic()
        self._registered = False
        self._connect_timeout_s = 60.0
        self._hellos: dict[int, int] = {}

    def start(self, setup: TeamSetup) -> None:
        self.n = setup.world.n_vehicles

    def connect(self, handler: Handler, peer_handler: PeerHandler | None = None) -> Transport:
        from netsim.zenoh_transport import ZenohTransport

        def on_retry(attempts: int, elapsed_s: float) -> None:
            self._waiting(Phase.ROUTER, [], self._connect_timeout_s)

        try:
            self._transport = ZenohTransport(self.mission, Node.coordinator(), self.endpoint, handler,
                                             peer_handler=peer_handler, connect_timeout=self._connect_timeout_s,
                                             config_file=self.zenoh_config, on_retry=on_retry)
        except NetsimError as exc:
            raise LaunchError(f"cannot reach the netsim: {exc}") from exc
        return self._transport

    def _waiting(self, phase: Phase, missing: list[int], timeout_s: float) -> None:
        if self.on_waiting is not None:
            self.on_waiting(Waiting(phase, tuple(missing), self.n, time.monotonic() - self._t0, timeout_s,
                                    self.endpoint))

    def grace_s(self, budget_s: float) -> float:
        return max(0.5, budget_s * 0.5)

    def _stats_key(self) -> bytes | None:
        """The coordinator's key: the netsim signs its statistics with it, fault commands carry it."""
        return None if self.keys is None else self.keys.coordinator_key()

    def _why_silent(self) -> str:
        """What is known about agents that did not come up (their processes' last words)."""
        return ""

    def _not_ready(self, phase: Phase, missing: list[int], timeout_s: float) -> str:
        """The one line of a start-up that timed out: who is missing, and why where known."""
        why = self._why_silent()
        message = not_ready_message(phase, missing, timeout_s) + (f": {why}" if why else "")
        return key_differs(message, missing, self.stats_now(NOT_READY_STATS_TIMEOUT_S))

    def await_ready(self, clock: StageClock, timeout_s: float) -> float:
        tr = self._transport
        everyone = set(range(self.n))
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                # The tokens our liveliness subscriber reported, and those a query finds: on a
                # loaded machine either may be the first to know.
                up = set(clock.up) | {i for role, i in tr.peers("agent", timeout=min(1.0, max(0.1, deadline - time.monotonic())))
                                      if role == "agent"}
            except NetsimError as exc:
                raise LaunchError(f"cannot ask the router which agents are up: {exc}") from exc
            missing = sorted(everyone - up)
            if not missing:
                break
            if time.monotonic() >= deadline:
                raise LaunchError(self._not_ready(Phase.UP, missing, timeout_s))
            self._waiting(Phase.UP, missing, timeout_s)
            tr.poll(0.05)  # liveliness events (and early Hellos) reach the clock
        # Every agent says Hello on seeing our token (its first, on start, may have gone
        # before we subscribed). Start only once all have: a Hello that arrives after
        # stage 0 began would read as a restarted process and be rejoined.
        while len(clock.hellos) < self.n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise LaunchError(self._not_ready(Phase.HELLO, sorted(everyone - set(clock.hellos)), timeout_s))
            self._waiting(Phase.HELLO, sorted(everyone - set(clock.hellos)), timeout_s)
            tr.run(until=lambda: len(clock.hellos) == self.n, timeout=min(0.25, left))
        tr.poll(0.05)  # their start positions (telemetry) reach the netsim on the same path
        self._hellos = clock.hellos
        # For `coopsearch fault MISSION ...`: it signs as the coordinator, and checks the netsim's
        # statistics with the same key.
        registry.register(self.mission, self.endpoint, self._stats_key(), can_disconnect=self.can_disconnect)
        self._registered = True
        return time.monotonic() - self._t0

    def run(self, until: Callable[[], bool], timeout_s: float) -> bool:
        return bool(self._transport.run(until=until, timeout=timeout_s))

    def now(self) -> float:
        return float(self._transport.now())

    def crash(self, agent: int) -> str | None:
        return None

    def after_crashes(self) -> None:
        time.sleep(0.05)  # let the liveliness of the killed agents lapse first

    def restart(self, agent: int) -> str | None:
        return None

    def disconnect(self, part: int) -> str | None:
        return None

    def reconnect(self, part: int) -> str | None:
        return None

    def _settle(self) -> None:
        """Before the statistics: let the last stage's messages arrive."""

    def finish(self) -> dict[str, Any]:
        self._settle()
        # The mission's one question to the netsim, at its end: give a loaded router
        # (a flood on a 2-core machine takes its one worker for seconds) time to answer.
        return dict(self._transport.query_stats(timeout=STATS_TIMEOUT_S, key=self._stats_key()))

    def stats_now(self, timeout_s: float) -> dict[str, Any]:
        if self._transport is None:
            return {}
        try:
            return dict(self._transport.query_stats(timeout=timeout_s, key=self._stats_key()))
        except NetsimError:
            return {}

    def agent_reports(self, clock: StageClock) -> list[dict[str, Any]]:
        return [{"rejected": clock.agent_rejected.get(i, {})} for i in range(self.n)]

    def processes(self) -> dict[str, Any]:
        return {"netsim": None, "agents": [self._hellos.get(i) for i in range(self.n)], "restarted": [],
                "endpoint": self.endpoint}

    def close(self) -> None:
        if self._registered:
            registry.unregister(self.mission)
            self._registered = False
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class HandStartedTeam(ZenohTeam):
    """Parts started by hand: a netsim at ``endpoint`` and its agents.

    Parameters
    ----------
    endpoint : str
        The netsim's router, e.g. ``tcp/HOST:7447``.
    mission : str, optional
        The name the parts were started with (default ``coopsearch``, theirs too).
    key_file : str, optional
        The coordinator's key file, or the mission secret (else ``$COOPSEARCH_KEY_FILE`` /
        ``$COOPSEARCH_KEY``).
    zenoh_config : str, optional
    connect_timeout_s : float
        How long to keep trying the netsim's router.
    on_waiting : callable, optional
        See :class:`ZenohTeam`.
    on_warning : callable, optional
        Called with a warning: no mission key for an endpoint other than loopback.
    """

    def __init__(self, endpoint: str, *, mission: str | None = None, key_file: str | None = None,
                 zenoh_config: str | None = None, connect_timeout_s: float = 60.0,
                 on_waiting: Callable[[Waiting], None] | None = None,
                 on_warning: Callable[[str], None] | None = None) -> None:
        super().__init__(zenoh_config=zenoh_config, on_waiting=on_waiting)
        self.endpoint = endpoint
        self._mission = mission
        self._key_file = key_file
        self._connect_timeout_s = connect_timeout_s
        self.on_warning = on_warning

    def start(self, setup: TeamSetup) -> None:
        super().start(setup)
        self.mission = self._mission or setup.mission or "coopsearch"
        try:
            self.keys = load_keyring(Party.COORDINATOR, self.n, path=self._key_file)
        except NetsimError as exc:
            raise CoordinatorError(f"mission keys: {exc}") from exc
        if self.keys is None and self.on_warning is not None and (warning := no_key_warning(self.endpoint)):
            self.on_warning(warning)
        self._t0 = time.monotonic()


class SpawnedTeam(ZenohTeam):
    """The netsim and one agent per UAV, spawned as child processes of this one.

    Parameters
    ----------
    endpoint : str, optional
        Where the netsim's router listens (default: a free TCP port of 127.0.0.1).
    zenoh_config : str, optional
    ready_timeout_s : float
        How long the netsim may take to become ready.
    """

    def __init__(self, *, endpoint: str | None = None, zenoh_config: str | None = None,
                 ready_timeout_s: float = 60.0) -> None:
        super().__init__(zenoh_config=zenoh_config)
        self._endpoint = endpoint
        self.ready_timeout_s = ready_timeout_s
        self._procs: Processes | None = None
        self._agents: dict[int, Child] = {}
        self._initial_pids: list[int] = []
        self._restarted: list[int] = []
        self._netsim_pid: int | None = None
        self._pair_dir: str | None = None
        self._setup: TeamSetup | None = None

    def start(self, setup: TeamSetup) -> None:
        from netsim.zenoh_transport import free_tcp_port

        super().start(setup)
        if setup.scenario_path is None:
            raise CoordinatorError("a spawned mission needs a scenario file the agents can load")
        self._setup = setup
        self.mission = setup.mission or f"m{secrets.token_hex(4)}"
        # Fresh keys per mission: each child gets its own party's in its environment (never
        # on a command line, where ps would show them); the secret stays here.
        self._secret = draw_secret()
        self.keys = Keyring.from_secret(self._secret, Party.COORDINATOR, self.n)
        self._t0 = time.monotonic()
        self._procs = procs = Processes()
        # What every agent would compute alike at start-up, computed once and shared.
        self._pair_dir = make_pair_dir()  # and remove those of coordinators killed with SIGKILL
        atexit.register(shutil.rmtree, self._pair_dir, True)  # also when the mission fails
        setup.world.share_precomputed(self._pair_dir)
        self.endpoint = self._endpoint or f"tcp/127.0.0.1:{free_tcp_port()}"
        netsim_args = [setup.scenario_path, "--stages", str(setup.stages), "--listen", self.endpoint,
                       "--mission", self.mission, "--seed", str(setup.seed)]
        if setup.faults_path is not None:
            netsim_args += ["--faults", str(setup.faults_path)]
        self._connect_timeout_s = self.ready_timeout_s
        child = procs.spawn("netsim", "netsim.relay", netsim_args, ready_line="READY", timeout_s=self.ready_timeout_s,
                            env=self._keys_env(Party.NETSIM))
        self._netsim_pid = child.pid
        for i in range(self.n):
            self._agents[i] = procs.spawn(f"agent {i}", "agent.main", self._agent_args(i),
                                          env=self._keys_env(Party.AGENT, i))
        self._initial_pids = [self._agents[i].pid for i in sorted(self._agents)]

    def _keys_env(self, party: Party, agent: int | None = None) -> dict[str, str]:
        """The environment that hands ``party`` its keys, and only its."""
        return {"COOPSEARCH_KEY": party_file(self._secret, party, self.n, agent), "COOPSEARCH_KEY_FILE": ""}

    def _agent_args(self, i: int) -> list[str]:
        assert self._setup is not None and self._pair_dir is not None
        args = ["--id", str(i), "--connect", self.endpoint, "--mission", self.mission, "--stages",
                str(self._setup.stages), "--pair-cache", self._pair_dir]
        if self._setup.agent_records is not None:
            args += ["--record-dir", self._setup.agent_records.directory,
                     "--recording-id", self._setup.agent_records.recording_id]
        return [*args, str(self._setup.scenario_path)]

    def _why_silent(self) -> str:
        assert self._procs is not None
        return "; ".join(f"{c.name}: {' '.join(c.stderr_tail[-2:])}" for c in self._procs.failed())

    def crash(self, agent: int) -> str | None:
        child = self._agents[agent]
        child.proc.kill()  # SIGKILL: the autopilot flies the contingency
        child.proc.wait()
        return f"agent {agent} crashed (pid {child.pid} killed)"

    def restart(self, agent: int) -> str | None:
        assert self._procs is not None
        self._agents[agent] = child = self._procs.spawn(f"agent {agent} (restart)", "agent.main",
                                                        self._agent_args(agent) + ["--rejoin"],
                                                        env=self._keys_env(Party.AGENT, agent))
        self._restarted.append(child.pid)
        return f"agent {agent} restarted (pid {child.pid})"

    def _settle(self) -> None:
        await_agents_gone(self._transport)

    def processes(self) -> dict[str, Any]:
        return {"netsim": self._netsim_pid, "agents": list(self._initial_pids), "restarted": list(self._restarted),
                "endpoint": self.endpoint}

    def close(self) -> None:
        super().close()
        if self._procs is not None:
            self._procs.stop()
            self._procs = None
        if self._pair_dir is not None:
            shutil.rmtree(self._pair_dir, ignore_errors=True)
            self._pair_dir = None
