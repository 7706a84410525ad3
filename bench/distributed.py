"""Distributed-mission benchmark (issue 4): one OS process per UAV over Zenoh.

Four sections. The missions of ``latency`` and ``scaling`` are spawned exactly as
``coopsearch mission`` spawns them (netsim relay hosting the router, N agent processes, the
coordinator in this process); ``hop`` spawns a relay and an echo; ``handlers`` runs in-process:

``latency``
    N = 7, L = 5, |U| = 5, band (1, 5) on a seeded random field 40 wide (the paper's
    Example 1 setting), every protocol, :data:`LATENCY_STAGES` stages as fast as possible.
    Per stage: the decentralised latency (StageStart published -> last agent's commit
    received by the coordinator) against the centralised planning time of the *same* stage
    (``simulate`` on the same scenario, run by the coordinator after the mission). Nothing
    is excluded: the table gives the median over all stages, stage 0 on its own (the agents'
    one-off spacing-pair cache builds make the first stages slow; so does the centralised
    planner's own cache build) and the median over stages >= 1. Also measured: CPU seconds
    per stage of every process of the mission (relay, agents, coordinator), radio messages
    and bytes per stage, and stages in which a planning message was retransmitted (more
    planning messages than the protocol's 2(N-1) / 4(N-1), from the netsim's per-kind counts).
``scaling``
    N = 8, 16, 32 agent processes, :data:`SCALING_STAGES` stages, every protocol, over a wide
    random field (spacing 3, band (1, 5), L = 5), stage deadline :data:`SCALING_DEADLINE_S`
    (why: see there; stage 0 and retransmissions are reported): completes, matches the centralised run,
    startup time (processes spawned -> every agent alive), memory per agent (VmRSS, and
    PSS/private from ``smaps_rollup``: RSS counts shared libraries in every process),
    sampled every :data:`SAMPLE_S` while the mission runs, and radio messages/bytes per stage.
``hop``
    The radio path alone: this process (agent 0) and an echo process (agent 1) ping-pong
    through a relay, a small message (an ``Ack``) and a ``ChainForward`` of 3125 float64
    (the optimal protocol's forward message at L = 5), signed as in a mission: round trip
    / 2 = one hop (publish, router, relay, router, subscriber, plus the echo's decode and
    re-encode, timed separately in-process); and the CPU each message costs the relay, the
    echo and this process (whole processes, Zenoh's threads included). With the messages a
    stage sends, that gives the CPU a stage spends on messaging alone on this machine's
    cores: the floor under the latency ratio printed after the table.
``handlers``
    The same N = 7 scenario in-process on the memory network: the CPU one agent spends on each
    message kind, with caches warm (as the centralised planner runs) and flushed before every
    call (as an agent process meets its messages: see :mod:`bench.handler_cost`), and the
    stage's critical path those and the measured hop imply, next to the measured latency.

The machine is usually shared: the 1-minute load average is recorded before and after
every section, and all timings are medians over stages, not best-of runs.
"""

from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench import table

__all__ = ["NAME", "TITLE", "GOALS", "run", "render"]

NAME = "distributed"
TITLE = "distributed missions over Zenoh: one process per UAV, netsim relay, coordinator (issue 4)"

#: Goals of issue 4.
GOALS = {"latency_ratio": 5.0, "startup_s": 10.0, "agent_rss_mb": 60.0}

ALGS = ("optimal", "best-leader", "best-paths")
LATENCY_STAGES = 30
LATENCY_STAGES_QUICK = 8
SCALING_NS = (8, 16, 32)
SCALING_STAGES = 20
SCALING_STAGES_QUICK = 5
SAMPLE_S = 0.2
#: Stage deadline of the scaling missions (the latency section uses the default, 5 s): at
#: N = 32 the agents' one-off spacing-pair cache builds run one after another along the
#: chain in the first stages (2-5 s on two shared cores), and a stage that misses its
#: deadline flies contingencies and cannot match the centralised run.
SCALING_DEADLINE_S = 30.0
PINGS = 300
PINGS_QUICK = 60
#: Stages of each pass of the handler-cost probe (in-process, memory network).
HANDLER_STAGES = 12
HANDLER_STAGES_QUICK = 4

#: Planning kinds per protocol and how many each link carries in a fault-free stage.
PLANNING = {
    "optimal": (("chain_forward", "chain_backward"), 2),
    "best-paths": (("chain_forward", "chain_backward"), 2),
    "best-leader": (("leader_sweep", "leader_sums"), 4),
}

_TCK = os.sysconf("SC_CLK_TCK")


# --------------------------------------------------------------------------- scenarios


def scenario_text(n: int, stages: int, *, seed: int, spacing: int = 3, margin: int = 12,
                  lookahead: int = 5, band: tuple[int, int] = (1, 5), width: int | None = None) -> str:
    """A lattice scenario: ``n`` UAVs ``spacing`` apart on a seeded random field."""
    x0 = margin
    positions = [x0 + spacing * i for i in range(n)]
    width = width or positions[-1] + margin + 1
    return (
        f'description = "bench.distributed: N = {n}, L = {lookahead}"\n'
        f"[team]\npositions = {positions}\nmin_separation = {band[0]}\nmax_separation = {band[1]}\n"
        f"[lattice]\nlookahead = {lookahead}\n"
        f"[lattice.random]\nseed = {seed}\nwidth = {width}\n"
        f"[mission]\nstages = {stages}\n"
    )


# --------------------------------------------------------------------------- /proc helpers


def _children() -> dict[int, str]:
    """Live child processes of this process: pid -> role ('relay', 'agent' or 'other')."""
    me, out = os.getpid(), {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                rest = fh.read().rsplit(")", 1)[1].split()
            if int(rest[1]) != me or rest[0] == "Z":
                continue
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read()
        except OSError:
            continue
        out[int(entry)] = "relay" if b"netsim.relay" in cmd else "agent" if b"agent.main" in cmd else "other"
    return out


def _cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` in seconds (0 if it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            rest = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(rest[11]) + int(rest[12])) / _TCK


def _wait_s(pid: int) -> float | None:
    """Time the threads of ``pid`` have spent runnable but waiting for a CPU, seconds (the
    second field of ``/proc/PID/task/TID/schedstat``); None where the kernel does not say."""
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return None
    total, seen = 0, False
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as fh:
                total += int(fh.read().split()[1])
            seen = True
        except (OSError, IndexError, ValueError):
            continue
    return total / 1e9 if seen else None


def _memory_kb(pid: int) -> dict[str, int] | None:
    """VmRSS (status) and Pss / Private_Dirty (smaps_rollup) of ``pid`` in kB."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            rss = int(re.search(r"VmRSS:\s+(\d+)", fh.read()).group(1))  # type: ignore[union-attr]
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            roll = fh.read()
    except (OSError, AttributeError):
        return None
    out = {"rss": rss}
    for key, name in (("Pss", "pss"), ("Private_Dirty", "private")):
        m = re.search(rf"^{key}:\s+(\d+)", roll, re.M)
        if m:
            out[name] = int(m.group(1))
    return out


class MemorySampler(threading.Thread):
    """Peak memory per child process, sampled every ``period`` seconds until :meth:`stop`."""

    def __init__(self, period: float = SAMPLE_S) -> None:
        super().__init__(name="memory-sampler", daemon=True)
        self.period = period
        self.peak: dict[int, dict[str, int]] = {}
        self.roles: dict[int, str] = {}
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set():
            for pid, role in _children().items():
                mem = _memory_kb(pid)
                if mem is None:
                    continue
                self.roles[pid] = role
                old = self.peak.setdefault(pid, {})
                for k, v in mem.items():
                    old[k] = max(old.get(k, 0), v)
            self._halt.wait(self.period)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)

    def summary(self, role: str) -> dict[str, float] | None:
        """Max and median over the processes of ``role`` of each peak, in MB."""
        peaks = [p for pid, p in self.peak.items() if self.roles.get(pid) == role]
        if not peaks:
            return None
        out: dict[str, float] = {"processes": len(peaks)}
        for k in ("rss", "pss", "private"):
            vals = [p[k] / 1024 for p in peaks if k in p]
            if vals:
                out[f"{k}_max_mb"] = max(vals)
                out[f"{k}_median_mb"] = statistics.median(vals)
        return out


# --------------------------------------------------------------------------- one mission


def _stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs, dtype=np.float64)
    return {"median": float(np.median(a)), "p90": float(np.percentile(a, 90)), "min": float(a.min()),
            "max": float(a.max()), "n": int(a.size)}


def fly(path: Path, algorithm: str, *, memory: bool = False, cpu_window: tuple[int, int] | None = None,
        budget_s: float = 5.0) -> dict[str, Any]:
    """Fly one spawned mission from ``path`` (stage deadline ``budget_s``); the figures both
    sections need."""
    from coordinator.mission.run import run_mission
    from scenario import load_scenario

    scenario = load_scenario(path)
    n = scenario.team.n_vehicles
    sampler = MemorySampler() if memory else None
    cpu: dict[int, tuple[float, float, dict[int, float], dict[int, str], dict[int, float | None]]] = {}

    def on_stage(rec: Any) -> None:
        if cpu_window is not None and rec.stage in cpu_window:
            kids = _children()
            waits = {p: _wait_s(p) for p in [*kids, os.getpid()]}
            cpu[rec.stage] = (time.monotonic(), time.process_time(), {p: _cpu_s(p) for p in kids}, kids, waits)

    if sampler is not None:
        sampler.start()
    t0 = time.monotonic()
    try:
        rep = run_mission(scenario, algorithm, on_stage=on_stage, budget_s=budget_s)
    finally:
        if sampler is not None:
            sampler.stop()
    wall = time.monotonic() - t0
    j = rep.to_json()
    stages = rep.stages
    lat = [x for x in j["stage_latency_s"]]
    kinds_per_stage = rep.netsim.get("kinds", {}).get("per_stage", {})
    names, per_link = PLANNING[algorithm]
    expected = per_link * (n - 1)
    planning = [sum(kinds_per_stage.get(str(k), {}).get(kind, 0) for kind in names) for k in range(stages)]
    per = j["messages"]["per_stage"]
    out: dict[str, Any] = {
        "algorithm": algorithm,
        "n_vehicles": n,
        "lookahead": scenario.spec.lookahead,
        "stages": stages,
        "matches_centralised": j["matches_centralised"],
        "first_divergence": j["first_divergence"],
        "missing_commits": j["missing_commits"],
        "contingency_stages": j["contingency_stages"],
        "deadline_s": budget_s,
        "startup_s": j["startup_s"],
        "wall_s": wall,
        "latency_s": lat,
        "centralised_s": list(j["centralised"]["plan_time_s"]),
        "messages_per_stage": [s["sent"] for s in per],
        "bytes_per_stage": [s["bytes"] for s in per],
        "planning_messages_per_stage": planning,
        "planning_expected": expected,
        "retransmit_stages": [k for k, c in enumerate(planning) if c > expected],
    }
    if sampler is not None:
        out["memory"] = {"agent": sampler.summary("agent"), "relay": sampler.summary("relay")}
    if cpu_window is not None and all(k in cpu for k in cpu_window):
        (ta, ca, pa, roles, wa), (tb, cb, pb, _, wb) = cpu[cpu_window[0]], cpu[cpu_window[1]]
        k = cpu_window[1] - cpu_window[0]
        by_role: dict[str, float] = {"coordinator": (cb - ca) / k}
        for pid, role in roles.items():
            by_role[role] = by_role.get(role, 0.0) + (pb.get(pid, 0.0) - pa[pid]) / k
        out["cpu_s_per_stage"] = {**by_role, "total": sum(by_role.values()), "wall": (tb - ta) / k,
                                  "stages": [cpu_window[0] + 1, cpu_window[1]]}
        # Run-queue wait: time a process was ready to run but every CPU was taken. Next to
        # its CPU time it says how much of a stage goes to queueing for the machine's cores.
        wait_roles = {**roles, os.getpid(): "coordinator"}
        if all(wa.get(p) is not None and wb.get(p) is not None for p in wait_roles):
            waits: dict[str, float] = {}
            for pid, role in wait_roles.items():
                waits[role] = waits.get(role, 0.0) + max(0.0, wb[pid] - wa[pid]) / k  # type: ignore[operator]
            out["wait_s_per_stage"] = {**waits, "total": sum(waits.values())}
    return out


# --------------------------------------------------------------------------- sections


def latency_section(quick: bool, workdir: Path) -> dict[str, Any]:
    """N = 7, L = 5: decentralised stage latency vs centralised planning, every protocol."""
    stages = LATENCY_STAGES_QUICK if quick else LATENCY_STAGES
    path = workdir / "latency_n7.toml"
    path.write_text(scenario_text(7, stages, seed=2003, spacing=3, margin=11, width=40))
    window = (min(7, stages // 2), stages - 1)  # CPU measured over the later stages only
    load = [os.getloadavg()[0]]
    runs = []
    for alg in ALGS:
        r = fly(path, alg, cpu_window=window)
        lat, cen = r["latency_s"], r["centralised_s"]
        ok = [x for x in lat if x is not None]
        r["summary"] = {
            "all": _stats(ok),
            "from_stage_1": _stats([x for x in lat[1:] if x is not None]),
            "stage_0_s": lat[0],
            "missing": sum(x is None for x in lat),
            "centralised_all": _stats(cen),
            "centralised_from_stage_1": _stats(cen[1:]),
            "ratio_all": statistics.median(ok) / statistics.median(cen),
            "ratio_from_stage_1": statistics.median([x for x in lat[1:] if x is not None]) / statistics.median(cen[1:]),
            "per_stage_ratio_median": statistics.median(a / b for a, b in zip(lat, cen) if a is not None),
            # Reported, not excluded: stages far slower than the median (cache builds).
            "slow_stages": [k for k, x in enumerate(lat) if x is not None and x > 3 * statistics.median(ok)],
        }
        runs.append(r)
        load.append(os.getloadavg()[0])
    return {"n_vehicles": 7, "lookahead": 5, "band": [1, 5], "field_width": 40, "stages": stages,
            "runs": runs, "loadavg_1min": load}


def handlers_section(quick: bool, workdir: Path) -> dict[str, Any]:
    """Per protocol, the CPU one agent spends on each message kind, caches warm and cold
    (:mod:`bench.handler_cost`), on the latency section's scenario."""
    from bench.handler_cost import handler_costs

    path = workdir / "latency_n7.toml"
    stages = HANDLER_STAGES_QUICK if quick else HANDLER_STAGES
    return {alg: handler_costs(path, alg, stages) for alg in ALGS}


def scaling_section(quick: bool, workdir: Path) -> dict[str, Any]:
    """N = 8, 16, 32 agent processes: completes, matches, startup, memory, messages."""
    stages = SCALING_STAGES_QUICK if quick else SCALING_STAGES
    ns = (8, 32) if quick else SCALING_NS
    algs = ("optimal",) if quick else ALGS
    rows, load = [], [os.getloadavg()[0]]
    for n in ns:
        path = workdir / f"scaling_n{n}.toml"
        path.write_text(scenario_text(n, stages, seed=4000 + n, spacing=3, margin=14))
        for alg in algs:
            r = fly(path, alg, memory=True, budget_s=SCALING_DEADLINE_S)
            lat = [x for x in r["latency_s"] if x is not None]
            r["summary"] = {
                "latency": _stats(lat) if lat else None,
                "stage_0_s": r["latency_s"][0],
                "centralised": _stats(r["centralised_s"]),
                "messages_per_stage_median": statistics.median(r["messages_per_stage"]),
                "bytes_per_stage_median": statistics.median(r["bytes_per_stage"]),
                "messages_per_link_median": statistics.median(r["messages_per_stage"]) / (n - 1),
            }
            rows.append(r)
            load.append(os.getloadavg()[0])
    return {"stages": stages, "band": [1, 5], "lookahead": 5, "spacing": 3, "deadline_s": SCALING_DEADLINE_S,
            "runs": rows, "loadavg_1min": load}


def _echo(endpoint: str, mission: str, seconds: float) -> None:
    """Agent 1 of the hop section: answer every radio message with one like it (to 0)."""
    from netsim import messages as m
    from netsim.transport import Node
    from netsim.zenoh_transport import ZenohTransport, use_mission_runtime

    use_mission_runtime()  # as an agent process runs: Zenoh on one thread, handler inline
    key = m.load_key()
    box: dict[str, Any] = {}

    def handle(channel: str, payload: bytes) -> None:
        msg = m.decode(payload, key)
        reply = _ping_message(msg.KIND, mission, 1, 0, msg.seq)
        box["t"].send_radio(0, m.encode(reply, key))

    with ZenohTransport(mission, Node.agent(1), endpoint, handle, inline=True) as t:
        box["t"] = t

        def watch() -> None:  # exit with the benchmark: EOF on stdin
            sys.stdin.buffer.read()
            t.stop()

        threading.Thread(target=watch, daemon=True).start()
        print("READY", flush=True)
        t.run(timeout=seconds)


def _ping_message(kind: str, mission: str, sender: int, recipient: int, seq: int):  # noqa: ANN202
    from netsim import messages as m

    if kind == "chain_forward":
        values = np.zeros(3125)
        values[::3] = -np.inf
        return m.ChainForward(mission=mission, sender=sender, recipient=recipient, stage=0, seq=seq,
                              origin=np.array([3.0]), values=values)
    return m.Ack(mission=mission, sender=sender, recipient=recipient, stage=0, seq=seq, acked_seq=seq)


def hop_section(quick: bool) -> dict[str, Any]:
    """One radio hop through the relay, small and large messages, and the codec costs."""
    import timeit

    from netsim import keys
    from netsim import messages as m
    from netsim.transport import Node
    from netsim.zenoh_transport import ZenohTransport, free_tcp_port

    mission, key = "hopbench", os.urandom(32)
    env = {**os.environ, "COOPSEARCH_KEY": key.hex()}
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    pings = PINGS_QUICK if quick else PINGS
    load = [os.getloadavg()[0]]
    relay = subprocess.Popen([sys.executable, "-m", "netsim.relay", "--listen", endpoint, "--mission", mission,
                              "--agents", "2", "--comm-range", "100", "--watch-stdin"],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    echo = None
    result: dict[str, Any] = {"pings": pings}
    try:
        if not (relay.stdout and relay.stdout.readline().startswith("READY")):
            raise RuntimeError("relay did not start")
        echo = subprocess.Popen([sys.executable, "-m", "bench.distributed", "--echo", endpoint, mission],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        if not (echo.stdout and echo.stdout.readline().startswith("READY")):
            raise RuntimeError("echo did not start")
        got: list[float] = []
        with ZenohTransport(mission, Node.agent(0), endpoint, lambda ch, p: got.append(time.monotonic())) as t:
            # The netsim routes only between agents whose positions it knows.
            for i, x in ((0, 0.0), (1, 3.0)):
                pub = t.session.declare_publisher(keys.telemetry(mission, i))
                pub.put(m.encode(m.Telemetry(mission=mission, sender=i, stage=0, position=np.array([x])), key))
                pub.undeclare()
            t.poll(0.3)
            for kind in ("ack", "chain_forward"):
                rtt = []
                cpu0 = (_cpu_s(relay.pid), _cpu_s(echo.pid), time.process_time())
                for i in range(pings + 10):
                    payload = m.encode(_ping_message(kind, mission, 0, 1, i), key)
                    got.clear()
                    t0 = time.monotonic()
                    t.send_radio(1, payload)
                    while not got and t.poll(2.0) == 0 and time.monotonic() - t0 < 5:
                        pass
                    if got and i >= 10:  # the first few warm the path
                        rtt.append(got[0] - t0)
                    time.sleep(0.002)
                cpu1 = (_cpu_s(relay.pid), _cpu_s(echo.pid), time.process_time())
                one_way = [x / 2 for x in rtt]
                sent = pings + 10
                # CPU of whole processes (Zenoh's threads included) per message: the relay
                # routes two per ping, the echo and this process each receive one and send one.
                result[kind] = {"bytes": len(payload), "one_way_s": _stats(one_way) if one_way else None,
                                "lost": pings - len(rtt),
                                "cpu_s_per_message": {"relay_routed": (cpu1[0] - cpu0[0]) / (2 * sent),
                                                      "echo_in_and_out": (cpu1[1] - cpu0[1]) / sent,
                                                      "pinger_in_and_out": (cpu1[2] - cpu0[2]) / sent}}
    finally:
        for p in (echo, relay):
            if p is not None:
                if p.stdin:
                    p.stdin.close()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    load.append(os.getloadavg()[0])
    # In-process codec costs of the same messages (the echo pays decode + encode per hop).
    codec = {}
    for kind in ("ack", "chain_forward"):
        msg = _ping_message(kind, mission, 0, 1, 7)
        data = m.encode(msg, key)
        codec[kind] = {
            "encode_sign_s": min(timeit.repeat(lambda: m.encode(msg, key), number=200, repeat=5)) / 200,
            "decode_verify_s": min(timeit.repeat(lambda: m.decode(data, key), number=200, repeat=5)) / 200,
            "peek_header_s": min(timeit.repeat(lambda: m.peek_header(data), number=200, repeat=5)) / 200,
        }
    result["codec"] = codec
    result["loadavg_1min"] = load
    return result


# --------------------------------------------------------------------------- entry points


def run(quick: bool = False) -> dict[str, Any]:
    """All three sections (hop first: it is the shortest and needs no agents)."""
    with tempfile.TemporaryDirectory(prefix="bench-distributed-") as tmp:
        work = Path(tmp)
        hop = hop_section(quick)
        latency = latency_section(quick, work)
        handlers = handlers_section(quick, work)
        scaling = scaling_section(quick, work)
    return {"goals": GOALS, "cpus": os.cpu_count(), "hop": hop, "latency": latency, "handlers": handlers,
            "scaling": scaling}


def _ms(s: float | None) -> str:
    return "-" if s is None else f"{s * 1e3:.1f}"


def _goal(ok: bool) -> str:
    return "ok" if ok else "MISSED"


def render(result: dict[str, Any]) -> str:
    """Readable tables of :func:`run`'s result."""
    g, lat, sc, hop = result["goals"], result["latency"], result["scaling"], result["hop"]
    out = [f"Stage latency, N = {lat['n_vehicles']}, L = {lat['lookahead']}, {lat['stages']} stages per protocol "
           f"(load average {', '.join(f'{x:.1f}' for x in lat['loadavg_1min'])} on {result['cpus']} CPUs)"]
    rows = []
    for r in lat["runs"]:
        s = r["summary"]
        rows.append([
            r["algorithm"], _ms(s["stage_0_s"]), _ms(s["all"]["median"]), _ms(s["from_stage_1"]["median"]),
            _ms(s["all"]["p90"]), _ms(s["centralised_all"]["median"]), f"{s['ratio_all']:.1f}x",
            f"{s['ratio_from_stage_1']:.1f}x", _goal(s["ratio_all"] <= g["latency_ratio"]),
            str(s["slow_stages"]), str(r["retransmit_stages"]), "yes" if r["matches_centralised"] else "NO",
        ])
    out.append(table(["protocol", "stage 0 ms", "median ms", "median>=1 ms", "p90 ms", "centralised ms",
                       "ratio", "ratio>=1", f"<= {g['latency_ratio']:g}x", "slow stages (>3x median)",
                       "retransmit stages", "matches"], rows))
    # A stage cannot take less wall time than its CPU time spread over every core: where that
    # bound exceeds the goal, no scheduling can meet it; only less CPU a stage can.
    cpu_rows = [[r["algorithm"], *(f"{1e3 * r['cpu_s_per_stage'].get(k, 0.0):.1f}"
                                   for k in ("relay", "agent", "coordinator", "total", "wall")),
                 f"{1e3 * r['cpu_s_per_stage'].get('total', 0.0) / max(1, result['cpus']):.1f}",
                 f"{1e3 * g['latency_ratio'] * r['summary']['centralised_all']['median']:.1f}"]
                for r in lat["runs"] if "cpu_s_per_stage" in r]
    if cpu_rows:
        w = lat["runs"][0]["cpu_s_per_stage"]["stages"]
        out.append(f"CPU per stage over stages {w[0]}..{w[1]} (ms; 'agent' = all agents together; wall = stage period; "
                   f"total / CPUs = the shortest stage that CPU allows)")
        out.append(table(["protocol", "relay", "agents", "coordinator", "total", "wall",
                          f"total / {result['cpus']} CPUs", f"{g['latency_ratio']:g}x goal"], cpu_rows))
    wait_rows = [[r["algorithm"], *(f"{1e3 * r['wait_s_per_stage'].get(k, 0.0):.1f}"
                                    for k in ("relay", "agent", "coordinator", "total")),
                  f"{r['wait_s_per_stage'].get('relay', 0.0) / max(r['cpu_s_per_stage'].get('relay', 0.0), 1e-9):.1f}",
                  f"{r['wait_s_per_stage'].get('total', 0.0) / max(r['cpu_s_per_stage'].get('wall', 0.0), 1e-9):.1f}"]
                 for r in lat["runs"] if "wait_s_per_stage" in r]
    if wait_rows:
        out.append("Run-queue wait per stage over the same stages (ms: time a process was ready to run but both "
                   "CPUs were taken, from /proc/PID/task/*/schedstat)")
        out.append(table(["protocol", "relay", "agents", "coordinator", "total", "relay wait / relay CPU",
                          "total wait / wall"], wait_rows))
    out.append("")
    out.append(f"Scaling, {sc['stages']} stages, spacing {sc['spacing']}, band {tuple(sc['band'])}, L = {sc['lookahead']}, "
               f"deadline {sc['deadline_s']:g} s (load average {', '.join(f'{x:.1f}' for x in sc['loadavg_1min'])})")
    rows = []
    for r in sc["runs"]:
        s, mem = r["summary"], r.get("memory", {}).get("agent") or {}
        rows.append([
            str(r["n_vehicles"]), r["algorithm"], f"{r['startup_s']:.2f}",
            _goal(r["startup_s"] <= g["startup_s"]), _ms(s["stage_0_s"]),
            _ms(s["latency"]["median"] if s["latency"] else None), str(len(r["retransmit_stages"])),
            f"{s['messages_per_stage_median']:.0f}", f"{s['messages_per_link_median']:.1f}",
            f"{s['bytes_per_stage_median'] / 1024:.0f}",
            f"{mem.get('rss_max_mb', 0):.0f}", f"{mem.get('pss_median_mb', 0):.0f}",
            f"{mem.get('private_median_mb', 0):.0f}",
            _goal(mem.get("rss_max_mb", float("inf")) <= g["agent_rss_mb"]),
            "yes" if r["matches_centralised"] and not r["missing_commits"] else "NO",
        ])
    out.append(table(["N", "protocol", "startup s", f"<= {g['startup_s']:g} s", "stage 0 ms", "median ms",
                       "retransmit stages", "msgs/stage",
                       "msgs/link", "KiB/stage", "agent RSS max MB", "PSS MB", "private MB",
                       f"<= {g['agent_rss_mb']:g} MB", "completes+matches"], rows))
    relay = [r.get("memory", {}).get("relay") for r in sc["runs"]]
    if any(relay):
        out.append("relay RSS max MB: " + ", ".join(f"N={r['n_vehicles']} {r['algorithm']}: {m['rss_max_mb']:.0f}"
                                                    for r, m in zip(sc["runs"], relay) if m))
    out.append("")
    rows = []
    for kind in ("ack", "chain_forward"):
        h, c = hop.get(kind), hop["codec"][kind]
        if h and h["one_way_s"]:
            cpu = h.get("cpu_s_per_message") or {}
            rows.append([kind, str(h["bytes"]), _ms(h["one_way_s"]["median"]), _ms(h["one_way_s"]["p90"]),
                         f"{c['encode_sign_s'] * 1e6:.0f}", f"{c['decode_verify_s'] * 1e6:.0f}",
                         f"{c['peek_header_s'] * 1e6:.1f}",
                         *(f"{cpu[k] * 1e6:.0f}" if k in cpu else "-" for k in
                           ("relay_routed", "echo_in_and_out", "pinger_in_and_out")),
                         str(h["lost"])])
    out.append(f"One radio hop through the relay (round trip / 2, {hop['pings']} pings; load average "
               f"{', '.join(f'{x:.1f}' for x in hop['loadavg_1min'])})")
    out.append(table(["message", "bytes", "one-way ms", "p90 ms", "encode+sign us", "decode+verify us",
                       "peek_header us", "relay CPU us/msg", "echo CPU us/msg", "pinger CPU us/msg", "lost"], rows))
    ack = (hop.get("ack") or {}).get("cpu_s_per_message")
    if ack:
        # What the table above implies for a stage: every radio message costs a sender, the
        # relay and a receiver this much CPU, on the machine's cores shared by all processes.
        per_msg = ack["relay_routed"] + ack["echo_in_and_out"]
        for r in lat["runs"]:
            msgs = statistics.median(r["messages_per_stage"][1:] or r["messages_per_stage"])
            floor = msgs * per_msg / max(1, result["cpus"])
            out.append(f"  {r['algorithm']}: {msgs:.0f} radio messages a stage x {per_msg * 1e6:.0f} us CPU each "
                       f"(relay + one agent's receive and send, small messages) / {result['cpus']} CPUs = "
                       f"{floor * 1e3:.1f} ms a stage of messaging alone, before any planning "
                       f"(= {floor / statistics.median(r['centralised_s'][1:]):.1f}x the centralised planning time)")
    out.extend(_render_handlers(result))
    return "\n".join(out)


def _render_handlers(result: dict[str, Any]) -> list[str]:
    """Where a stage goes: handler CPU warm and cold, and the critical path they imply."""
    from bench.handler_cost import EVICT_MB, chain_critical_path_s

    handlers, lat, hop = result.get("handlers"), result["latency"], result["hop"]
    if not handlers:
        return []
    n = lat["n_vehicles"]
    out = ["", f"Handler CPU per message kind, one agent, in-process on the memory network (median us; "
               f"cold = caches flushed with {EVICT_MB} MiB before every call, as an agent process meets "
               f"its messages)"]
    rows = []
    for alg, c in handlers.items():
        for kind in sorted(c["warm"]):
            w, k = c["warm"][kind], c["cold"].get(kind)
            if w["calls"] < 2 * c["stages"]:
                continue  # rare kinds (shutdown, stray acks)
            rows.append([alg, kind, f"{w['median_s'] * 1e6:.0f}", f"{k['median_s'] * 1e6:.0f}" if k else "-",
                         f"{k['median_s'] / w['median_s']:.1f}x" if k and w["median_s"] else "-"])
    out.append(table(["protocol", "kind", "warm us", "cold us", "cold/warm"], rows))
    ack = (hop.get("ack") or {}).get("one_way_s")
    one_way = ack["median"] if ack else None
    out.append(f"Critical path of a stage, estimated: the first agent's stage start and N-1 handlers of each "
               f"of {', '.join(f'{a}: {r}/{l}' for a, ((r, l), _) in PLANNING.items())}, plus the 2(N-1) "
               f"radio hops of the two passes at the one-way hop measured above ({_ms(one_way)} ms; StageStart "
               f"in and the last commit out are left out, so this is an underestimate)")
    rows = []
    for r in lat["runs"]:
        alg, c = r["algorithm"], handlers.get(r["algorithm"])
        if c is None:
            continue
        warm, cold = (chain_critical_path_s(c, PLANNING[alg][0], n, w) for w in ("warm", "cold"))
        hops = 2 * (n - 1) * one_way if one_way is not None else None
        central = r["summary"]["centralised_all"]["median"]
        est = cold + hops if cold is not None and hops is not None else None
        rows.append([alg, _ms(warm), _ms(cold), _ms(hops), _ms(est), _ms(r["summary"]["all"]["median"]),
                     _ms(central), _ms(GOALS["latency_ratio"] * central),
                     f"{(warm + hops) / central:.1f}x" if warm is not None and hops is not None else "-"])
    out.append(table(["protocol", "handlers warm ms", "handlers cold ms", "hops ms", "cold + hops ms",
                      "measured median ms", "centralised ms", f"{GOALS['latency_ratio']:g}x goal ms",
                      "(warm + hops) / centralised"], rows))
    return out


if __name__ == "__main__":
    if len(sys.argv) >= 4 and sys.argv[1] == "--echo":
        _echo(sys.argv[2], sys.argv[3], 600.0)
    else:  # python -m bench.distributed [--quick]: the tables only (python -m bench also saves JSON)
        print(render(run(quick="--quick" in sys.argv[1:])))
