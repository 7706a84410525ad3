"""The distributed mission: decentralised run, centralised reference, comparison, report.

:func:`run_mission` flies a lattice scenario with one OS process per UAV over Zenoh
(or, with ``transport="memory"``, the identical protocol code on the in-memory network),
then flies the same scenario centrally (:func:`coordinator.simulate.simulate`) and
compares the two stage by stage. :class:`MissionReport` carries every figure the
``mission --json`` output promises.
"""

from __future__ import annotations

import atexit
import secrets
import shutil
import tempfile
import time
from pathlib import Path
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from netsim.errors import FaultError, NetsimError
from netsim.faults import FaultSchedule
from netsim.messages import PROTOCOL_ALGORITHMS, load_key
from netsim.transport import Node
from planners import LatticeSpec
from planners.lattice import save_spacing_pairs

from .errors import CoordinatorError, ScenarioError
from .analysis import plan_differences, segments, violations
from . import registry
from .crashes import CrashPlan
from .launcher import Child, LaunchError, Processes
from .memory_mission import run_lattice_memory_mission
from .scenario import Scenario
from .simulate import SimulationResult, collected_returns, simulate, sum_in_order
from .stage_clock import StageClock, StageRecord

__all__ = ["MissionReport", "run_mission", "MESSAGE_COUNTERS", "PROTOCOL_ALGORITHMS"]

MESSAGE_COUNTERS = ("sent", "delivered", "dropped_range", "dropped_fault", "bytes")

#: How long the end of a mission waits for the netsim's statistics, seconds (the answer
#: normally takes milliseconds; a netsim that is gone fails the mission after this).
STATS_TIMEOUT_S = 10.0


@dataclass
class MissionReport:
    """Everything a mission reports (``to_json`` gives the ``mission --json`` object)."""

    algorithm: str
    transport: str
    mission: str
    trajectory: np.ndarray
    stage_returns: tuple[float, ...]
    centralised: SimulationResult
    records: list[StageRecord]
    netsim: dict[str, Any]
    processes: dict[str, Any]
    startup_s: float
    wall_s: float
    agents: list[dict] = field(default_factory=list)
    spec: LatticeSpec | None = None
    lattice_field: Any = None
    faults_file: str | None = None
    coordinator_rejected: dict[str, int] = field(default_factory=dict)

    @property
    def stages(self) -> int:
        return len(self.stage_returns)

    @property
    def team_return(self) -> float:
        return sum_in_order(self.stage_returns)

    @property
    def first_divergence(self) -> int | None:
        """First stage ``k`` whose committed step differs from the centralised run's."""
        ref = self.centralised.trajectory
        for k in range(1, self.trajectory.shape[0]):
            if not np.array_equal(self.trajectory[k], ref[k]):
                return k - 1
        return None

    @property
    def matches_centralised(self) -> bool:
        return self.first_divergence is None

    @property
    def stage_latency_s(self) -> list[float | None]:
        """Per stage: from its start to the last agent's commit."""
        return [None if r.last_commit_at is None else r.last_commit_at - r.started_at for r in self.records]

    def messages(self) -> dict[str, Any]:
        totals = self.netsim.get("totals", {})
        per_stage = self.netsim.get("per_stage", {})
        return {
            "totals": {c: int(totals.get(c, 0)) for c in MESSAGE_COUNTERS},
            "per_stage": [
                {c: int(per_stage.get(str(k), {}).get(c, 0)) for c in MESSAGE_COUNTERS} for k in range(self.stages)
            ],
        }

    def contingency_stages(self) -> dict[str, list[int]]:
        out: dict[str, list[int]] = {}
        for r in self.records:
            for n, flag in sorted(r.contingency.items()):
                if flag:
                    out.setdefault(str(n), []).append(r.stage)
        return out

    def violations(self) -> list[dict[str, Any]]:
        """Every stage and pair where the spacing left the band, with the cause."""
        return [] if self.spec is None else violations(self.trajectory, self.spec, self.records)

    def rejected(self) -> dict[str, Any]:
        """Messages refused by reason: by the netsim, the agents and the coordinator."""
        from agent.runner import HOUSEKEEPING_COUNTERS

        agents: dict[str, int] = {}
        for reason, count in self._agent_counts().items():
            if reason.removeprefix("protocol:") not in HOUSEKEEPING_COUNTERS:
                agents[reason] = count
        return {"netsim": dict(self.netsim.get("rejected", {})), "agents": agents,
                "coordinator": dict(self.coordinator_rejected)}

    def _agent_counts(self) -> dict[str, int]:
        """Every agent's refusal and housekeeping counts, summed over the team."""
        from agent.runner import REPORTED_PROTOCOL_COUNTERS

        out: dict[str, int] = {}
        for a in self.agents:
            for reason, count in a.get("rejected", {}).items():
                out[reason] = out.get(reason, 0) + int(count)
            for reason in REPORTED_PROTOCOL_COUNTERS:
                if a.get("counters", {}).get(reason):
                    out[f"protocol:{reason}"] = out.get(f"protocol:{reason}", 0) + int(a["counters"][reason])
        return dict(sorted(out.items()))

    def housekeeping(self) -> dict[str, int]:
        """Normal protocol bookkeeping over a lossy radio: duplicates, stale copies, retransmissions."""
        from agent.runner import HOUSEKEEPING_COUNTERS

        return {k.removeprefix("protocol:"): v for k, v in self._agent_counts().items()
                if k.removeprefix("protocol:") in HOUSEKEEPING_COUNTERS}

    def faults(self) -> dict[str, Any]:
        """Every fault applied (netsim log), with its effect counts, and the coordinator's crash events."""
        events = [{"stage": r.stage, "event": e} for r in self.records for e in r.events]
        return {
            "schedule": self.faults_file,
            "applied": self.netsim.get("applied", []),
            "effects": self.netsim.get("faults", []),
            "commands": self.netsim.get("commands", []),
            "coordinator": events,
        }

    def comparison(self) -> dict[str, Any]:
        """Against the fault-free centralised run: return ratio and the stages that differed, with why."""
        ref = self.centralised.team_return
        diffs = [] if self.spec is None else plan_differences(
            self.trajectory, self.records, self.spec, self.lattice_field, self.algorithm,
            reference=self.centralised.trajectory)
        return {
            "team_return_ratio": (self.team_return / ref) if ref != 0 else None,
            "plan_differences": diffs,
        }

    def to_json(self) -> dict[str, Any]:
        cen = self.centralised
        return {
            "algorithm": self.algorithm,
            "stages": self.stages,
            "trajectory": self.trajectory.tolist(),
            "team_return": self.team_return,
            "stage_returns": list(self.stage_returns),
            "centralised": {
                "trajectory": cen.trajectory.tolist(),
                "team_return": cen.team_return,
                "stage_returns": list(cen.stage_returns),
                "plan_time_s": list(cen.plan_time_s),
            },
            "matches_centralised": self.matches_centralised,
            "first_divergence": self.first_divergence,
            "messages": self.messages(),
            "stage_latency_s": self.stage_latency_s,
            "contingency_stages": self.contingency_stages(),
            "missing_commits": {str(r.stage): r.missing for r in self.records if r.missing},
            "faults": self.faults(),
            "violations": self.violations(),
            "segments": segments(self.records, self.trajectory.shape[1]),
            "comparison": self.comparison(),
            "messages_by_kind": self.netsim.get("kinds", {}),
            "rejected": self.rejected(),
            "protocol": self.housekeeping(),
            "processes": self.processes,
            "transport": self.transport,
            "mission": self.mission,
            "startup_s": self.startup_s,
            "wall_s": self.wall_s,
        }


def _check_algorithm(algorithm: str) -> None:
    if algorithm not in PROTOCOL_ALGORITHMS:
        raise CoordinatorError(f"algorithm: a mission runs one of {', '.join(PROTOCOL_ALGORITHMS)}, not {algorithm!r}")


def _check(scenario: Scenario, algorithm: str, stages: int | None) -> int:
    _check_algorithm(algorithm)
    if scenario.world != "lattice" or scenario.team is None or scenario.lattice is None:
        raise CoordinatorError(f"{scenario.source}: missions fly lattice scenarios")
    n_stages = scenario.mission.stages if stages is None else stages  # type: ignore[union-attr]
    need = n_stages + scenario.spec.lookahead
    if n_stages < 1 or scenario.lattice.field.n_rows < need:
        raise CoordinatorError(
            f"{scenario.source}: mission.stages: {n_stages} stages need a field of at least {need} rows, "
            f"it has {scenario.lattice.field.n_rows}"
        )
    return n_stages


def run_mission(
    scenario: Scenario,
    algorithm: str,
    *,
    stages: int | None = None,
    transport: str = "zenoh",
    connect: str | None = None,
    spawn: bool = True,
    mission: str | None = None,
    period_s: float | None = None,
    budget_s: float = 5.0,
    on_stage: Callable[[StageRecord], None] | None = None,
    ready_timeout_s: float = 60.0,
    key_file: str | None = None,
    zenoh_config: str | None = None,
    faults: str | Path | None = None,
    seed: int = 0,
) -> MissionReport:
    """Fly ``scenario`` decentralised and centralised; compare.

    Parameters
    ----------
    scenario : Scenario
        A lattice scenario loaded from a file (agents load the same file).
    algorithm : {"optimal", "best-leader", "best-paths"}
    stages : int, optional
        Default: the scenario's.
    transport : {"zenoh", "memory"}
    connect : str, optional
        Router endpoint of an already running netsim (with ``spawn=False``).
    spawn : bool
        Start the netsim and the agents as child processes (default), or only connect
        to ones started by hand (``coopsearch netsim`` / ``coopsearch agent``).
    mission : str, optional
        Mission name (key prefix); default a fresh random one when spawning, so that
        missions can run side by side.
    period_s : float, optional
        Fixed stage period; default as fast as possible.
    budget_s : float
        Each stage's deadline.
    on_stage : callable, optional
        Progress callback.
    ready_timeout_s : float
        How long children may take to come up.
    key_file : str, optional
        With ``spawn=False``: the mission HMAC key file (else ``$COOPSEARCH_KEY_FILE`` /
        ``$COOPSEARCH_KEY``); a spawned mission makes a fresh key.
    zenoh_config : str, optional
        Zenoh JSON5 config for the coordinator's client session (user/password, TLS).
    faults : path, optional
        Fault schedule (TOML, see :mod:`netsim.faults`): the netsim applies the radio
        faults, the coordinator kills and restarts agents for crash faults.
    seed : int
        Seed of the link model's random draws (loss, jitter).

    Raises
    ------
    CoordinatorError
        Bad arguments, a child that fails to start, or a mission that does not finish.
    """
    if scenario.world == "plane":
        from .plane_mission import run_plane_mission

        _check_algorithm(algorithm)
        if faults is not None:
            raise ScenarioError("fault schedules apply to lattice missions", source="command line", key="--faults")
        return run_plane_mission(  # type: ignore[return-value]
            scenario, algorithm, transport=transport, connect=connect, spawn=spawn, mission=mission,
            period_s=period_s, budget_s=budget_s, on_stage=on_stage, ready_timeout_s=ready_timeout_s,
            key_file=key_file, zenoh_config=zenoh_config, seed=seed,
        )
    n_stages = _check(scenario, algorithm, stages)
    team, spec = scenario.team, scenario.spec
    assert team is not None and scenario.lattice is not None
    n = team.n_vehicles
    schedule = None
    if faults is not None:
        try:
            schedule = FaultSchedule.from_toml_file(faults, n)
        except (FaultError, NetsimError) as exc:
            raise ScenarioError(str(exc), source=str(faults)) from exc
    t_start = time.monotonic()
    if transport == "memory":
        field_ = scenario.lattice.field
        name = mission or "memory"
        result = run_lattice_memory_mission(
            spec=spec, field=field_.rows, x_min=field_.x_min, positions=np.asarray(team.positions),
            algorithm=algorithm, stages=n_stages, comm_range=team.comm_range, mission=name,
            budget_s=budget_s, on_stage=on_stage, faults=schedule, seed=seed,
        )
        traj, records, netsim, agents = result.trajectory, result.records, result.netsim, result.agents
        processes: dict[str, Any] = {"netsim": None, "agents": []}
        startup = 0.0
        coordinator_rejected = {}
    elif transport == "zenoh":
        run = _run_zenoh(
            scenario, algorithm, n_stages, connect=connect, spawn=spawn, mission=mission, period_s=period_s,
            budget_s=budget_s, on_stage=on_stage, ready_timeout_s=ready_timeout_s,
            key_file=key_file, zenoh_config=zenoh_config, faults=faults, schedule=schedule, seed=seed,
        )
        traj, records, netsim, processes, startup = run.trajectory, run.records, run.netsim, run.processes, run.startup_s
        name, coordinator_rejected = run.mission, run.coordinator_rejected
        agents = [{"rejected": r} for r in run.agent_rejected]
    else:
        raise CoordinatorError(f"transport: expected 'zenoh' or 'memory', got {transport!r}")
    wall = time.monotonic() - t_start
    centralised = simulate(scenario, algorithm, stages=n_stages)
    returns = collected_returns(scenario.lattice.field, traj)
    return MissionReport(algorithm, transport, name, traj, returns, centralised, records, netsim,
                         processes, startup, wall, agents,
                         spec=spec, lattice_field=scenario.lattice.field,
                         faults_file=None if faults is None else str(faults),
                         coordinator_rejected=coordinator_rejected)


@dataclass
class _ZenohRun:
    """What :func:`_run_zenoh` flew: the report's pieces, and the refusals counted apart."""

    trajectory: np.ndarray
    records: list[StageRecord]
    netsim: dict
    processes: dict  # the report's "processes": netsim, agents, restarted, endpoint
    startup_s: float
    mission: str
    agent_rejected: list[dict]
    coordinator_rejected: dict


def _run_zenoh(
    scenario: Scenario,
    algorithm: str,
    n_stages: int,
    *,
    connect: str | None,
    spawn: bool,
    mission: str | None,
    period_s: float | None,
    budget_s: float,
    on_stage: Callable[[StageRecord], None] | None,
    ready_timeout_s: float,
    key_file: str | None = None,
    zenoh_config: str | None = None,
    faults: str | Path | None = None,
    schedule: FaultSchedule | None = None,
    seed: int = 0,
) -> _ZenohRun:
    from netsim.zenoh_transport import ZenohTransport, free_tcp_port

    geometry = _team_geometry(scenario)
    n = geometry.n
    if spawn and scenario.path is None:
        raise CoordinatorError("a spawned mission needs a scenario file the agents can load")
    if not spawn and connect is None:
        raise CoordinatorError("--no-spawn needs --connect ENDPOINT")
    name = mission or (f"m{secrets.token_hex(4)}" if spawn else "coopsearch")
    if spawn:
        # A fresh HMAC key per mission, handed to the children in their environment
        # (never on a command line, where ps would show it).
        key: bytes | None = secrets.token_bytes(32)
    else:
        try:
            key = load_key(key_file)
        except NetsimError as exc:
            raise CoordinatorError(f"mission key: {exc}") from exc
    env = {"COOPSEARCH_KEY": key.hex()} if (spawn and key is not None) else {}
    agents: dict[int, Child] = {}
    restarted: list[int] = []
    initial_pids: list[int] = []

    pair_dir: str | None = None
    if spawn and geometry.metric == "lateral":
        # Build the feasible path pairs once; every agent loads them instead of building.
        pair_dir = tempfile.mkdtemp(prefix="coopsearch-pairs-")
        atexit.register(shutil.rmtree, pair_dir, True)  # also when the mission fails
        save_spacing_pairs(scenario.spec, pair_dir)

    def agent_args(i: int) -> list[str]:
        extra = ["--pair-cache", pair_dir] if pair_dir else []
        return ["--id", str(i), "--connect", endpoint, "--mission", name, "--stages", str(n_stages), *extra,
                str(scenario.path)]

    t0 = time.monotonic()
    with Processes(env=env) as procs:
        netsim_pid: int | None = None
        if spawn:
            endpoint = connect or f"tcp/127.0.0.1:{free_tcp_port()}"
            relay_args = ["--listen", endpoint, "--mission", name, "--agents", str(n),
                          "--comm-range", repr(float(geometry.comm_range)), "--metric", geometry.metric,
                          "--seed", str(seed)]
            if faults is not None:
                relay_args += ["--faults", str(faults)]
            child = procs.spawn("netsim", "netsim.relay", relay_args, ready_line="READY", timeout_s=ready_timeout_s)
            netsim_pid = child.pid
            for i in range(n):
                agents[i] = procs.spawn(f"agent {i}", "agent.main", agent_args(i))
        else:
            endpoint = connect  # type: ignore[assignment]
        crashes = CrashPlan(schedule)
        t_mission: list[float] = []

        def before_stage(k: int) -> list[str]:
            if not t_mission:
                t_mission.append(time.monotonic())
            kill, restart = crashes.actions(k, time.monotonic() - t_mission[0])
            events = []
            for i in kill:
                if spawn and i in agents:
                    agents[i].proc.kill()  # SIGKILL: the autopilot flies the contingency
                    agents[i].proc.wait()
                    events.append(f"agent {i} crashed (pid {agents[i].pid} killed)")
            if kill:
                time.sleep(0.05)  # let the liveliness of the killed agents lapse first
            for i in restart:
                if spawn:
                    agents[i] = procs.spawn(f"agent {i} (restart)", "agent.main", agent_args(i) + ["--rejoin"])
                    restarted.append(agents[i].pid)
                    clock.await_hello(i)
                    events.append(f"agent {i} restarted (pid {agents[i].pid})")
            return events

        clock = StageClock(
            mission=name, n_agents=n, stages=n_stages, initial=geometry.initial,
            lookahead=geometry.lookahead, budget_s=budget_s, grace_s=max(0.5, budget_s * 0.5), period_s=period_s,
            on_stage=on_stage, algorithm=algorithm, key=key, before_stage=before_stage,
        )
        initial_pids = [agents[i].pid for i in sorted(agents)]
        try:
            tr = ZenohTransport(name, Node.coordinator(), endpoint, clock.handle, connect_timeout=ready_timeout_s,
                                config_file=zenoh_config)
        except NetsimError as exc:
            raise LaunchError(f"cannot reach the netsim at {endpoint}: {exc}") from exc
        with tr:
            clock.bind(tr)
            try:
                tr.wait_for_peers([("agent", i) for i in range(n)], timeout=ready_timeout_s)
            except NetsimError as exc:
                dead = "; ".join(f"{c.name}: {' '.join(c.stderr_tail[-2:])}" for c in procs.failed())
                raise LaunchError(f"agents did not come up within {ready_timeout_s:.0f} s{': ' + dead if dead else ''}") from exc
            # Every agent says Hello on seeing our token (its first, on start, may have gone
            # before we subscribed). Start only once all have: a Hello that arrives after
            # stage 0 began would read as a restarted process and be rejoined.
            if not tr.run(until=lambda: len(clock.hellos) == n, timeout=ready_timeout_s):
                silent = sorted(set(range(n)) - set(clock.hellos))
                raise LaunchError(f"agents {silent} did not say Hello within {ready_timeout_s:.0f} s")
            tr.poll(0.05)  # their start positions (telemetry) reach the netsim on the same path
            startup = time.monotonic() - t0
            registry.register(name, endpoint, key)  # for `coopsearch fault MISSION ...`
            try:
                clock.start()
                limit = n_stages * (budget_s * 1.5 + 1.0 + (period_s or 0.0)) + 10.0
                if not tr.run(until=lambda: clock.done, timeout=limit):
                    raise CoordinatorError(f"mission did not finish within {limit:.0f} s")
                if spawn:
                    # The last stage's acks and updates are still in flight after Shutdown:
                    # count them too, once the agents have left (their tokens are gone).
                    t_end = time.monotonic() + 3.0
                    while time.monotonic() < t_end and tr.peers("agent", timeout=0.5):
                        time.sleep(0.02)
                # The mission's one question to the netsim, at its end: give a loaded router
                # (a flood on a 2-core machine takes its one worker for seconds) time to answer.
                netsim = tr.query_stats(timeout=STATS_TIMEOUT_S, key=key)
            finally:
                registry.unregister(name)
            agent_pids = initial_pids or [clock.hellos.get(i) for i in range(n)]
    if pair_dir is not None:
        shutil.rmtree(pair_dir, ignore_errors=True)
    processes = {"netsim": netsim_pid, "agents": agent_pids, "restarted": restarted, "endpoint": endpoint}
    traj = np.stack(clock.trajectory)
    if geometry.metric == "lateral":
        traj = np.rint(traj[:, :, 0]).astype(np.int64)
    return _ZenohRun(traj, clock.records, netsim, processes, startup, name,
                     [clock.agent_rejected.get(i, {}) for i in range(n)], dict(clock.rejected))


@dataclass(frozen=True)
class _Geometry:
    n: int
    comm_range: float
    metric: str
    initial: np.ndarray  # (N, D)
    lookahead: int  # rows of a plan


def _team_geometry(scenario: Scenario) -> _Geometry:
    """What the coordinator and the netsim must know of a scenario's team."""
    if scenario.world == "plane":
        from .plane_sim import load_plane_world

        pw = load_plane_world(scenario)
        return _Geometry(pw.n_vehicles, float(pw.max_separation), "euclidean",
                         np.asarray(pw.starts, dtype=np.float64), int(pw.samples))
    team, spec = scenario.team, scenario.spec
    assert team is not None
    return _Geometry(team.n_vehicles, float(team.comm_range), "lateral",
                     np.asarray(team.positions, dtype=np.float64)[:, None], spec.lookahead)
