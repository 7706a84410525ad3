"""A whole mission in one process on the in-memory network (virtual time).

The identical agent protocol and runner code as the real multi-process mission, bound
to :class:`netsim.memory.MemoryNetwork` instead of Zenoh: deterministic and fast enough
for thousands of stages in tests.
"""

from __future__ import annotations

import itertools
from collections import Counter
from dataclasses import dataclass
from typing import Callable

import numpy as np

from agent.protocol import AgentProtocol
from agent.runner import AgentRunner
from agent.sensor import LatticeSensor
from agent.world import LatticeWorld
from netsim.faults import FaultSchedule
from netsim.memory import MemoryNetwork
from netsim.transport import Node
from planners import LatticeSpec

from .crashes import CrashPlan
from .stage_clock import StageClock, StageRecord

__all__ = ["MemoryMissionResult", "run_lattice_memory_mission", "run_memory_team"]


@dataclass
class MemoryMissionResult:
    """Outcome of an in-memory mission.

    Attributes
    ----------
    trajectory : ndarray, shape (stages + 1, N) (lattice, int64) or (stages + 1, N, D)
        Positions per stage, row 0 the start.
    records : list of StageRecord
    netsim : dict
        The netsim's statistics (counters per stage and link, faults applied, rejections).
    agents : list of dict
        Per agent: protocol counters and runner rejections.
    virtual_time_s : float
    """

    trajectory: np.ndarray
    records: list[StageRecord]
    netsim: dict
    agents: list[dict]
    virtual_time_s: float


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
    key: bytes | None = None,
    on_stage: Callable[[StageRecord], None] | None = None,
    jitter_s: float = 0.0,
) -> MemoryMissionResult:
    """Fly a lattice mission with one :class:`AgentProtocol` per UAV on a memory network.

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
    latency_s : float
        One network hop in virtual seconds.
    jitter_s : float
        Extra delay of each router-to-node hop, up to this (see :class:`MemoryNetwork`).
    budget_s : float
        Stage deadline in virtual seconds.
    key : bytes, optional
        Mission HMAC key.
    on_stage : callable, optional

    Returns
    -------
    MemoryMissionResult
    """
    pos = np.asarray(positions, dtype=np.int64)
    worlds = [LatticeWorld(spec, LatticeSensor(field, x_min, spec)) for _ in range(pos.shape[0])]
    result = run_memory_team(
        worlds=worlds, make_world=lambda i: LatticeWorld(spec, LatticeSensor(field, x_min, spec)),
        positions=pos[:, None].astype(np.float64), algorithm=algorithm, stages=stages,
        comm_range=comm_range, metric="lateral", lookahead=spec.lookahead, mission=mission, faults=faults,
        seed=seed, latency_s=latency_s, budget_s=budget_s, key=key, on_stage=on_stage,
        jitter_s=jitter_s,
    )
    result.trajectory = np.rint(result.trajectory[:, :, 0]).astype(np.int64)
    return result


def run_memory_team(
    *,
    worlds: list,
    make_world: Callable[[int], object],
    positions: np.ndarray,
    algorithm: str,
    stages: int,
    comm_range: float,
    metric: str,
    lookahead: int,
    mission: str = "memory",
    faults: FaultSchedule | None = None,
    seed: int = 0,
    latency_s: float = 1e-4,
    budget_s: float = 1.0,
    key: bytes | None = None,
    on_stage: Callable[[StageRecord], None] | None = None,
    jitter_s: float = 0.0,
) -> MemoryMissionResult:
    """Fly any world's team on a memory network: one :class:`AgentProtocol` per world.

    ``worlds[i]`` is agent ``i``'s :class:`~agent.world.AgentWorld`; ``make_world(i)``
    builds a fresh one for a restarted process; ``positions`` is (N, D). The returned
    trajectory is (stages + 1, N, D).
    """
    pos = np.asarray(positions, dtype=np.float64)
    n = pos.shape[0]
    net = MemoryNetwork(mission, n_agents=n, comm_range=comm_range, metric=metric, faults=faults,
                        seed=seed, latency=latency_s, key=key, jitter=jitter_s)
    runners: list[AgentRunner] = []
    incarnations = itertools.count(1)
    retired: list[AgentRunner] = []  # runners of crashed processes, for the counters

    def start_agent(i: int, synced: bool = True) -> AgentRunner:
        # A restarted process knows only the mission and its start, as a real one would.
        world = worlds[i] if synced else make_world(i)
        proto = AgentProtocol(index=i, n_agents=n, algorithm=algorithm, world=world,
                              position=pos[i].copy(), mission=mission, synced=synced)
        runner = AgentRunner(proto, key=key, pid=next(incarnations))  # as if a new process
        runner.bind(net.attach(Node.agent(i), runner.handle, runner.peer))
        return runner

    for i in range(n):
        runners.append(start_agent(i))
    crashes = CrashPlan(faults)
    t_start: list[float] = []

    def before_stage(k: int) -> list[str]:
        if not t_start:
            t_start.append(net.now())
        kill, restart = crashes.actions(k, net.now() - t_start[0])
        events = []
        for i in kill:
            net.crash(Node.agent(i))
            retired.append(runners[i])
            events.append(f"agent {i} crashed")
        for i in restart:
            runners[i] = start_agent(i, synced=False)
            runners[i].hello()
            clock.await_hello(i)
            events.append(f"agent {i} restarted")
        return events

    clock = StageClock(mission=mission, n_agents=n, stages=stages, initial=pos,
                       lookahead=lookahead, budget_s=budget_s, grace_s=budget_s * 0.5, key=key,
                       on_stage=on_stage, algorithm=algorithm, before_stage=before_stage)
    clock.bind(net.attach(Node.coordinator(), clock.handle))
    for r in runners:
        r.hello()
    net.run_until_idle()
    clock.start()
    net.run_until_idle()
    traj = np.stack(clock.trajectory)
    agents = []
    for i, r in enumerate(runners):
        counters: Counter[str] = Counter(r.protocol.counters)
        rejected: Counter[str] = Counter(r.rejected)
        for old in retired:
            if old.protocol.index == i:
                counters.update(old.protocol.counters)
                rejected.update(old.rejected)
        agents.append({"counters": dict(counters), "rejected": dict(rejected)})
    return MemoryMissionResult(traj, clock.records, net.stats(), agents, net.now())
