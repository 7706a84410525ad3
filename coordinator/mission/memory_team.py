"""The in-memory team: every agent in this process on the in-memory network, virtual time.

The identical agent protocol and runner code as in the agent processes, bound to
:class:`netsim.memory.MemoryNetwork` instead of Zenoh: deterministic, and fast enough for
thousands of stages in the tests. :func:`run_lattice_memory_mission` flies a lattice team given
as arrays (tests, benchmarks and scripts that have no scenario file).
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from agent.protocol import AgentProtocol
from agent.recording import agent_recorder
from agent.runner import AgentRunner
from agent.worlds import own_world
from netsim.faults import FaultSchedule
from netsim.memory import MemoryNetwork
from netsim.messages import Keyring, Party
from netsim.transport import Handler, Node, PeerHandler, Transport
from planners import LatticeSpec
from scenario.world import LatticeTeam

from .flight import Flight, fly
from .stage_clock import StageClock, StageRecord
from .team import TeamSetup

__all__ = ["MemoryTeam", "run_lattice_memory_mission"]


class MemoryTeam:
    """A :class:`~coordinator.mission.team.Team` in one process, on a virtual clock.

    Parameters
    ----------
    latency_s : float
        One network hop in virtual seconds.
    jitter_s : float
        Extra delay of each router-to-node hop, up to this (see :class:`MemoryNetwork`).
    secret : bytes, optional
        A mission secret from which every party's keys are drawn (none by default: nothing
        else is on this network).
    algorithm : str
        The protocol the agents start with (every StageStart names the stage's).

    Subclasses may override :meth:`network` and :meth:`attach_agent` to observe the radio.
    """

    transport_name = "memory"
    can_disconnect = False

    def __init__(self, *, latency_s: float = 1e-4, jitter_s: float = 0.0, secret: bytes | None = None,
                 algorithm: str = "optimal") -> None:
        self.latency_s = latency_s
        self.jitter_s = jitter_s
        self.secret = secret
        self.keys: Keyring | None = None
        self.algorithm = algorithm
        self.mission = "memory"
        self.net: MemoryNetwork | None = None
        self.runners: list[AgentRunner] = []
        self._retired: list[AgentRunner] = []  # runners of crashed processes, for the counters
        self._incarnations = itertools.count(1)
        self._setup: TeamSetup | None = None

    # -- hooks ------------------------------------------------------------------------------

    def network(self, setup: TeamSetup) -> MemoryNetwork:
        """The network the team flies on."""
        w = setup.world
        return MemoryNetwork(self.mission, n_agents=w.n_vehicles, comm_range=w.comm_range, metric=w.metric,
                             faults=setup.faults, seed=setup.seed, latency=self.latency_s, keys=self._keyring(Party.NETSIM),
                             jitter=self.jitter_s)

    def attach_agent(self, index: int, runner: AgentRunner) -> Transport:
        """Agent ``index``'s transport on :attr:`net`."""
        assert self.net is not None
        return self.net.attach(Node.agent(index), runner.handle, runner.peer)

    # -- the Team seam ----------------------------------------------------------------------

    def _keyring(self, party: Party, agent: int | None = None) -> Keyring | None:
        assert self._setup is not None
        n = self._setup.world.n_vehicles
        return None if self.secret is None else Keyring.from_secret(self.secret, party, n, agent)

    def start(self, setup: TeamSetup) -> None:
        self._setup = setup
        self.keys = self._keyring(Party.COORDINATOR)
        self.mission = setup.mission or "memory"
        self.net = self.network(setup)
        worlds = [own_world(setup.world, i) for i in range(setup.world.n_vehicles)]
        self.runners = [self._start_agent(i, worlds[i], synced=True) for i in range(len(worlds))]

    def _start_agent(self, index: int, world: Any, *, synced: bool) -> AgentRunner:
        # A restarted process knows only the mission and its start, as a real one would.
        assert self._setup is not None
        team = self._setup.world
        proto = AgentProtocol(index=index, n_agents=team.n_vehicles, algorithm=self.algorithm, world=world,
                              position=np.array(team.starts[index]), mission=self.mission, synced=synced)
        pid = next(self._incarnations)  # as if a new process
        records = self._setup.agent_records
        recorder = None if records is None else agent_recorder(team, records.directory, records.recording_id, index,
                                                               pid)
        runner = AgentRunner(proto, keys=self._keyring(Party.AGENT, index), pid=pid, recorder=recorder)
        runner.bind(self.attach_agent(index, runner))
        return runner

    def connect(self, handler: Handler, peer_handler: PeerHandler | None = None) -> Transport:
        assert self.net is not None
        # A crashed agent's node leaves the network: the coordinator sees it gone one hop later.
        return self.net.attach(Node.coordinator(), handler, peer_handler)

    def grace_s(self, budget_s: float) -> float:
        return budget_s * 0.5

    def await_ready(self, clock: StageClock, timeout_s: float) -> float:
        assert self.net is not None
        for r in self.runners:
            r.hello()
        self.net.run_until_idle()
        return 0.0

    def run(self, until: Callable[[], bool], timeout_s: float) -> bool:
        assert self.net is not None
        self.net.run_until_idle()
        return until()

    def now(self) -> float:
        assert self.net is not None
        return self.net.now()

    def crash(self, agent: int) -> str | None:
        assert self.net is not None
        self.net.crash(Node.agent(agent))
        self._retired.append(self.runners[agent])
        return f"agent {agent} crashed"

    def after_crashes(self) -> None:
        """Nothing to wait for: the network drops a crashed node's traffic at once."""

    def restart(self, agent: int) -> str | None:
        assert self._setup is not None
        self.runners[agent] = self._start_agent(agent, own_world(self._setup.world, agent), synced=False)
        self.runners[agent].hello()
        return f"agent {agent} restarted"

    def disconnect(self, part: int) -> str | None:
        return None

    def reconnect(self, part: int) -> str | None:
        return None

    def finish(self) -> dict[str, Any]:
        assert self.net is not None
        return self.net.stats()

    def stats_now(self, timeout_s: float) -> dict[str, Any]:
        return self.finish()

    def agent_reports(self, clock: StageClock) -> list[dict[str, Any]]:
        out = []
        for i, r in enumerate(self.runners):
            counters: Counter[str] = Counter(r.protocol.counters)
            rejected: Counter[str] = Counter(r.rejected)
            for old in self._retired:
                if old.protocol.index == i:
                    counters.update(old.protocol.counters)
                    rejected.update(old.rejected)
            out.append({"counters": dict(counters), "rejected": dict(rejected)})
        return out

    def processes(self) -> dict[str, Any]:
        return {"netsim": None, "agents": []}

    def close(self) -> None:
        """Nothing outlives the process; the agents' recordings are closed."""
        for r in [*self.runners, *self._retired]:
            if r.recorder is not None:
                r.recorder.close()
                r.recorder = None


def run_lattice_memory_mission(
    *,
    spec: LatticeSpec,
    field: np.ndarray,
    x_min: int,
    positions: np.ndarray,
    algorithm: str,
    stages: int,
    comm_range: float,
    mission: str = "memory",
    faults: FaultSchedule | None = None,
    seed: int = 0,
    latency_s: float = 1e-4,
    budget_s: float = 1.0,
    secret: bytes | None = None,
    on_stage: Callable[[StageRecord], None] | None = None,
    jitter_s: float = 0.0,
) -> Flight:
    """Fly a lattice team given as arrays on a :class:`MemoryTeam`.

    Parameters
    ----------
    spec : LatticeSpec
    field : ndarray of float64, shape (rows, W)
        The true field (each agent senses only its window of it).
    x_min : int
    positions : ndarray of int, shape (N,)
    algorithm : {"optimal", "best-leader", "best-paths"}
    stages : int
    comm_range : float
        Radio range (lateral distance).
    faults : FaultSchedule, optional
    seed : int
        Seed of the link model (loss, jitter).
    latency_s, jitter_s : float
        One network hop, and the extra delay of each router-to-node hop, in virtual seconds.
    budget_s : float
        Stage deadline in virtual seconds.
    secret : bytes, optional
        Mission secret (every party's keys are drawn from it).
    on_stage : callable, optional

    Returns
    -------
    Flight
        Its trajectory int64, ``(stages + 1, N)``.
    """
    world = LatticeTeam.of(spec, field, x_min, positions, stages=stages, comm_range=comm_range)
    team = MemoryTeam(latency_s=latency_s, jitter_s=jitter_s, secret=secret, algorithm=algorithm)
    setup = TeamSetup(world, stages, mission=mission, faults=faults, seed=seed)
    return fly(team, setup, algorithm, budget_s=budget_s, on_stage=on_stage)
