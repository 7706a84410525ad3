"""Real processes for the security tests: a hand-started mission and a rogue Zenoh client.

A :class:`HandMission` starts what ``coopsearch mission`` would spawn, but by hand (the
documented multi-machine path): ``coopsearch netsim`` on a free port and N agents through
:mod:`_counting_agent` (so their rejection counters can be read afterwards), all with
``--watch-stdin`` and a pipe on stdin, all killed in :meth:`HandMission.stop`. The test then
runs the coordinator in-process with ``run_mission(..., team=HandStartedTeam(...))``.
"""

from __future__ import annotations

import json
import os
import secrets
import select
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from netsim import keys
from netsim import messages as m
from netsim.messages.framing import ITEMS
from netsim.zenoh_transport import client_config, free_tcp_port

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent

__all__ = ["ROOT", "write_key", "HandMission", "alive", "Rogue", "Capture"]


def write_key(path: Path, key: bytes | None = None) -> bytes:
    """Write a mission key file (hex, mode 0600) and return the key."""
    key = key if key is not None else secrets.token_bytes(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(key.hex())
    return key


def alive(pid: int) -> bool:
    """Whether process ``pid`` still exists (and is not a zombie of ours)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            return fh.read().split(") ", 1)[1][0] != "Z"
    except OSError:
        return True


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("COOPSEARCH_KEY")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    return env


class HandMission:
    """The netsim and the agents of one mission, started by hand as child processes.

    Parameters
    ----------
    scenario : path
        Scenario TOML (the agents and the netsim load it).
    n : int
        Team size.
    key_file : path
        A mission secret's file (mode 0600), given to every child with ``--key-file``; or a
        directory of party files (``coopsearch keys generate``): each child gets its own.
    workdir : path
        Where agent statistics files go.
    comm_range : float, optional
        Override the scenario's radio range in the netsim.
    netsim_config, agent_config : path, optional
        ``--zenoh-config`` for the netsim (router) and the agents (clients).
    """

    def __init__(self, scenario: Path, n: int, key_file: Path, workdir: Path, *,
                 comm_range: float | None = None, netsim_config: Path | None = None,
                 agent_config: Path | None = None) -> None:
        self.scenario, self.n, self.key_file, self.workdir = scenario, n, key_file, workdir
        self.comm_range, self.netsim_config, self.agent_config = comm_range, netsim_config, agent_config
        self.mission = f"sec{secrets.token_hex(3)}"
        self.endpoint = ""
        self.procs: list[subprocess.Popen] = []
        self.netsim: subprocess.Popen | None = None
        self.agents: list[subprocess.Popen] = []

    # -- lifecycle -----------------------------------------------------------------------

    def _popen(self, args: list[str], env: dict[str, str] | None = None) -> subprocess.Popen:
        p = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, env=env or _env(), cwd=ROOT)
        self.procs.append(p)
        return p

    def start(self, timeout: float = 20.0) -> None:
        """Start the netsim (retrying on a port clash), then every agent."""
        for _ in range(3):
            self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
            args = [sys.executable, "-m", "coordinator.cli", "netsim", str(self.scenario),
                    "--listen", self.endpoint, "--mission", self.mission,
                    "--key-file", str(self.party_key("netsim")), "--watch-stdin"]
            if self.comm_range is not None:
                args += ["--comm-range", repr(float(self.comm_range))]
            if self.netsim_config is not None:
                args += ["--zenoh-config", str(self.netsim_config)]
            p = self._popen(args)
            ready, _, _ = select.select([p.stdout], [], [], timeout)
            line = p.stdout.readline().decode() if ready else ""  # type: ignore[union-attr]
            if line.startswith("READY"):
                self.netsim = p
                break
            self._kill(p)
            err = p.stderr.read().decode() if p.stderr else ""  # type: ignore[union-attr]
            if "in use" not in err:
                raise AssertionError(f"netsim did not start: {line!r} {err[-500:]}")
        else:
            raise AssertionError("netsim: no free port")
        for i in range(self.n):
            env = _env()
            env["COOPSEARCH_TEST_AGENT_STATS"] = str(self.stats_path(i))
            args = [sys.executable, str(HERE / "_counting_agent.py"), "--id", str(i),
                    "--connect", self.endpoint, "--mission", self.mission,
                    "--key-file", str(self.party_key(f"agent-{i}")), "--watch-stdin", str(self.scenario)]
            if self.agent_config is not None:
                args += ["--zenoh-config", str(self.agent_config)]
            self.agents.append(self._popen(args, env))

    def party_key(self, party: str) -> Path:
        """The key file of ``party`` (``netsim``, ``coordinator``, ``agent-<i>``)."""
        return self.key_file / f"{party}.key" if self.key_file.is_dir() else self.key_file

    def stats_path(self, i: int) -> Path:
        return self.workdir / f"agent{i}.json"

    @staticmethod
    def _kill(p: subprocess.Popen) -> None:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=10)

    def stop(self, grace_s: float = 5.0) -> None:
        """Close every child's stdin, wait, then SIGTERM, then SIGKILL; reap all."""
        for p in self.procs:
            try:
                if p.stdin:
                    p.stdin.close()
            except OSError:
                pass
        deadline = time.monotonic() + grace_s
        for p in self.procs:
            try:
                p.wait(timeout=max(0.05, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self._kill(p)
            for f in (p.stdout, p.stderr):
                if f:
                    f.close()

    def wait_agents(self, timeout: float = 15.0) -> list[int | None]:
        """Wait for the agents to exit on their own (after Shutdown); their exit codes."""
        deadline = time.monotonic() + timeout
        out = []
        for p in self.agents:
            try:
                out.append(p.wait(timeout=max(0.05, deadline - time.monotonic())))
            except subprocess.TimeoutExpired:
                out.append(None)
        return out

    def agent_stats(self) -> list[dict[str, Any]]:
        """Per agent: the counters dumped by :mod:`_counting_agent` ({} if none)."""
        out = []
        for i in range(self.n):
            try:
                out.append(json.loads(self.stats_path(i).read_text()))
            except (OSError, ValueError):
                out.append({})
        return out

    def stderr_tails(self) -> str:
        """Diagnostics for a failed assertion (only of exited processes)."""
        tails = []
        for p in self.procs:
            if p.poll() is not None and p.stderr and not p.stderr.closed:
                tails.append(p.stderr.read().decode(errors="replace")[-800:])
        return "\n---\n".join(tails)

    def __enter__(self) -> HandMission:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --- the rogue -----------------------------------------------------------------------------


class Capture:
    """Everything a mission publishes, as seen by an eavesdropping client: ``(key, bytes)``."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.samples: list[tuple[str, bytes]] = []
        self.stage = -1  # the highest StageStart seen
        self.stage_seen = threading.Event()  # set with the first StageStart
        self.own: set[bytes] = set()  # what the rogue itself published (its session hears it)

    def on_sample(self, sample: zenoh.Sample) -> None:
        key, data = str(sample.key_expr), sample.payload.to_bytes()
        with self.lock:
            if data in self.own:
                return
            self.samples.append((key, data))
            if key.endswith("/control/stage"):
                try:
                    h = m.peek_header(data)
                except m.MessageError:
                    return
                if h.kind == "stage_start" and h.mission in key:
                    self.stage = max(self.stage, h.stage)
                    self.stage_seen.set()

    def snapshot(self) -> list[tuple[str, bytes]]:
        with self.lock:
            return list(self.samples)


class Rogue:
    """A Zenoh client without the mission key, attacking a running mission.

    It eavesdrops on ``coopsearch/<mission>/**`` (every key of :mod:`netsim.keys`), and from a
    thread publishes, round after round until :meth:`stop`, the attacks of :meth:`round`.
    ``sent`` counts publications by attack name.

    Parameters
    ----------
    endpoint, mission, n : the mission's router, name and team size.
    attacks : list of str, optional
        Names of the attacks to run (default: all of :attr:`ATTACKS`).
    period_s : float
        Pause between rounds.
    config_file : path, optional
        Zenoh client config.
    seed : int
    """

    ATTACKS = ("random_bytes", "mutated_capture", "unsigned", "wrong_key", "replay_old_stage",
               "replay_into_rx", "replay_cross_sender", "wrong_version", "impersonate",
               "forged_control", "liveliness")

    def __init__(self, endpoint: str, mission: str, n: int, *, attacks: tuple[str, ...] | None = None,
                 period_s: float = 0.03, config_file: str | None = None, seed: int = 7,
                 wrong_key: bytes = b"\x5a" * 32) -> None:
        self.endpoint, self.mission, self.n = endpoint, mission, n
        self.attacks = attacks or self.ATTACKS
        self.period_s = period_s
        self.rng = np.random.default_rng(seed)
        self.wrong_key = wrong_key
        self.capture = Capture()
        self.sent: Counter[str] = Counter()
        self.rounds = 0
        self.first_stage = None
        self.last_stage = -1
        self.errors: list[str] = []
        self._stop = threading.Event()
        self._session = zenoh.open(client_config(endpoint, config_file=config_file))
        # Only what others publish: its own attacks echoed back would queue ahead of the
        # mission's traffic, and its idea of the current stage would lag a fast mission.
        self._sub = self._session.declare_subscriber(f"{keys.mission_prefix(mission)}/**",
                                                     self.capture.on_sample, allowed_origin=zenoh.Locality.REMOTE)
        self._thread: threading.Thread | None = None
        self._tokens: list[Any] = []

    # -- key layout ------------------------------------------------------------------------

    def targets(self) -> list[str]:
        """Every publication key of the layout, plus out-of-range and malformed ids."""
        mi = self.mission
        ids = list(range(self.n)) + [self.n, 99]
        out = [keys.control_stage(mi), keys.netsim_fault(mi), keys.netsim_stage(mi)]
        for i in ids:
            out += [keys.radio_tx(mi, i), keys.radio_rx(mi, i), keys.telemetry(mi, i),
                    keys.control_commit(mi, i), keys.control_hello(mi, i)]
        p = keys.mission_prefix(mi)
        out += [f"{p}/radio/tx/abc", f"{p}/radio/tx/-1", f"{p}/telemetry/x", f"{p}/control/commit/+1"]
        return out

    def _put(self, attack: str, key: str, data: bytes) -> None:
        with self.capture.lock:
            self.capture.own.add(data)
        try:
            self._session.put(key, data)
            self.sent[attack] += 1
        except zenoh.ZError as exc:  # a closing router: note it, keep going
            self.errors.append(f"{attack} {key}: {exc}")

    def _pick(self, items: list[Any]) -> Any:
        return items[int(self.rng.integers(len(items)))]

    # -- forged messages -------------------------------------------------------------------

    def forgeries(self, stage: int) -> list[tuple[str, m.Message]]:
        """Well-formed messages a rogue would like the team to act on, with their keys."""
        mi, n, k = self.mission, self.n, max(stage, 0)
        L = 5
        out: list[tuple[str, m.Message]] = []
        for s in range(n):
            for d in (s - 1, s + 1):
                if not 0 <= d < n:
                    continue
                hdr = dict(mission=mi, sender=s, recipient=d, stage=k, seq=0)
                tx = keys.radio_tx(mi, s)
                rx = keys.radio_rx(mi, d)
                for key in (tx, rx):
                    out += [
                        (key, m.ChainForward(**hdr, origin=np.array([0.0]), values=np.full(3125, 1e6))),
                        (key, m.ChainBackward(**hdr, choice=0)),
                        (key, m.LeaderSweep(**hdr, direction=1, origin=np.array([0.0]),
                                            leaders=np.array([s]), paths=np.zeros((1, L), np.int64),
                                            sums=np.array([1e9]))),
                        (key, m.LeaderSums(**hdr, direction=-1, sums=np.full(n, 1e9))),
                        (key, m.Restart(**hdr)),
                        (key, m.Beacon(**hdr, contingency=np.full((L, 1), 0.0))),
                        (key, m.Ack(**hdr, acked_seq=0)),
                    ]
        for i in range(n):
            out += [
                (keys.control_commit(mi, i), m.Commit(mission=mi, sender=i, recipient=m.COORDINATOR,
                                                      stage=k, plan=np.full((L, 1), -100.0),
                                                      contingency=False)),
                (keys.telemetry(mi, i), m.Telemetry(mission=mi, sender=i, stage=k + 1,
                                                    position=np.array([1000.0 * (i + 1)]))),
                (keys.control_hello(mi, i), m.Hello(mission=mi, sender=i, recipient=m.COORDINATOR,
                                                    pid=1)),
            ]
        stage_key = keys.control_stage(mi)
        out += [
            (stage_key, m.StageStart(mission=mi, sender=m.COORDINATOR, stage=k + 1, deadline_s=0.0)),
            (stage_key, m.StageStart(mission=mi, sender=m.COORDINATOR, stage=k + 50, deadline_s=1e6,
                                     algorithm="best-leader")),
            (stage_key, m.Shutdown(mission=mi, sender=m.COORDINATOR, reason="rogue")),
            (stage_key, m.Rejoin(mission=mi, sender=m.COORDINATOR, recipient=0, stage=k + 1,
                                 position=np.array([0.0]), contingency=np.zeros((L, 1)))),
            (keys.netsim_fault(mi), m.FaultCommand(mission=mi, sender=m.COORDINATOR, action="add",
                                                   argument=json.dumps({"kind": "loss", "p": 1.0}))),
            # Everyone 1000 apart (all out of range) in the next stage and one far ahead.
            (keys.netsim_stage(mi), m.StagePositions(mission=mi, sender=m.COORDINATOR, stage=k + 1,
                                                     positions=1000.0 * np.arange(self.n)[:, None])),
            (keys.netsim_stage(mi), m.StagePositions(mission=mi, sender=m.COORDINATOR, stage=k + 50,
                                                     positions=1000.0 * np.arange(self.n)[:, None])),
            (keys.netsim_fault(mi), m.FaultCommand(mission=mi, sender=m.COORDINATOR, action="add",
                                                   argument=json.dumps({"kind": "partition",
                                                                        "groups": [[0]]}))),
        ]
        return out

    # -- one round of attacks ----------------------------------------------------------------

    def round(self) -> None:
        """One pass over the configured attacks."""
        stage = self.capture.stage
        caught = self.capture.snapshot()
        targets = self.targets()
        a = set(self.attacks)
        rng = self.rng
        if "random_bytes" in a:
            for key in targets:
                self._put("random_bytes", key, rng.bytes(int(rng.integers(0, 300))))
        if "mutated_capture" in a and caught:
            for _ in range(10):
                key, data = self._pick(caught)
                buf = bytearray(data)
                cut = int(rng.integers(1, max(2, len(buf))))
                variant = bytes(buf[:cut]) if rng.random() < 0.5 else None
                if variant is None:
                    for _ in range(int(rng.integers(1, 4))):
                        buf[int(rng.integers(len(buf)))] ^= 1 << int(rng.integers(8))
                    variant = bytes(buf)
                self._put("mutated_capture", key, variant)
                self._put("mutated_capture", self._pick(targets), variant)
        if {"unsigned", "wrong_key"} & a:
            forged = self.forgeries(stage)
            for key, msg in [self._pick(forged) for _ in range(12)]:
                if "unsigned" in a:
                    self._put("unsigned", key, m.encode(msg))
                if "wrong_key" in a:
                    self._put("wrong_key", key, m.encode(msg, self.wrong_key))
        old = [(k, d) for k, d in caught if self._stage_of(d) is not None and self._stage_of(d) < stage]
        if "replay_old_stage" in a and old:
            picks = [self._pick(old) for _ in range(10)]
            for suffix in ("/control/stage", "/control/commit/", "/telemetry/", "/radio/tx/"):
                some = [(k, d) for k, d in old if suffix in k]  # every kind, every round
                if some:
                    picks.append(self._pick(some))
            for key, data in picks:
                self._put("replay_old_stage", key, data)
        radio = [(k, d) for k, d in caught if "/radio/tx/" in k]
        if "replay_into_rx" in a and radio:
            for _ in range(10):  # straight into an inbox: the netsim never sees these
                key, data = self._pick(radio)
                h = m.peek_header(data)
                dst = h.recipient if h.recipient >= 0 else int(rng.integers(self.n))
                self._put("replay_into_rx", keys.radio_rx(self.mission, dst), data)
                self._put("replay_into_rx", keys.radio_rx(self.mission, int(rng.integers(self.n))), data)
        if "replay_cross_sender" in a and radio:
            for _ in range(10):  # authentic bytes of sender s on radio/tx/t, t != s
                key, data = self._pick(radio)
                s = keys.last_id(key)
                t = (s + 1 + int(rng.integers(self.n - 1))) % self.n
                self._put("replay_cross_sender", keys.radio_tx(self.mission, t), data)
        if "wrong_version" in a and caught:
            for _ in range(6):
                key, data = self._pick(caught)
                array = 0x90 | ITEMS  # msgpack fixarray header of the envelope
                if len(data) > 2 and data[0] == array and data[1] == m.WIRE_VERSION:
                    for v in (m.WIRE_VERSION + 1, 0):
                        self._put("wrong_version", key, bytes([array, v]) + data[2:])
                        self._put("wrong_version", keys.radio_rx(self.mission, int(rng.integers(self.n))),
                                  bytes([array, v]) + data[2:])
        if "impersonate" in a:
            # A non-neighbour claiming to be a neighbour: on radio/tx/5 with header sender 2
            # (unsigned, wrong key, and authentic bytes of agent 2), and into agent 1's inbox.
            s, t = 2 % self.n, (5 % self.n) if self.n > 5 else self.n - 1
            msg = m.Beacon(mission=self.mission, sender=s, recipient=(s + 1) % self.n, stage=max(stage, 0),
                           seq=int(rng.integers(1 << 30)), contingency=np.full((5, 1), 0.0))
            for data in (m.encode(msg), m.encode(msg, self.wrong_key)):
                self._put("impersonate", keys.radio_tx(self.mission, t), data)
                self._put("impersonate", keys.radio_rx(self.mission, (s + 1) % self.n), data)
            own = [d for k, d in radio if keys.last_id(k) == s]
            if own:
                self._put("impersonate", keys.radio_tx(self.mission, t), self._pick(own))
        if "forged_control" in a:
            control = [(k, msg) for k, msg in self.forgeries(stage)
                       if isinstance(msg, (m.StageStart, m.Shutdown, m.Commit, m.Rejoin, m.FaultCommand))]
            for key, msg in control:
                self._put("forged_control", key, m.encode(msg))
                self._put("forged_control", key, m.encode(msg, self.wrong_key))
        if "liveliness" in a and self.rounds % 5 == 0:
            # Tokens for every role, then gone again: a second holder of an existing token
            # changes nothing for the subscribers (Zenoh aggregates), so no DELETE reaches them.
            for tok in self._tokens:
                tok.undeclare()
            self._tokens = []
            lv = self._session.liveliness()
            for role, ident in ([("agent", i) for i in range(self.n)]
                                + [("coordinator", 0), ("netsim", 0)]):
                self._tokens.append(lv.declare_token(keys.alive(self.mission, role, ident)))
                self.sent["liveliness"] += 1

    @staticmethod
    def _stage_of(data: bytes) -> int | None:
        try:
            return m.peek_header(data).stage
        except m.MessageError:
            return None

    # -- driving -----------------------------------------------------------------------------

    def start(self, until_stage_seen: Callable[[], bool] | None = None) -> None:
        """Attack from a thread once the first StageStart was seen."""

        def run() -> None:
            self.capture.stage_seen.wait()  # stop() sets it too
            while not self._stop.is_set():
                if self.first_stage is None:
                    self.first_stage = self.capture.stage
                self.last_stage = self.capture.stage
                try:
                    self.round()
                except Exception as exc:  # report, never kill the thread silently
                    self.errors.append(repr(exc))
                self.rounds += 1
                self._stop.wait(self.period_s)

        self._thread = threading.Thread(target=run, name="rogue", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop attacking and close the session."""
        self._stop.set()
        self.capture.stage_seen.set()  # wake a thread still waiting for the first stage
        if self._thread is not None:
            self._thread.join(timeout=10)
        try:
            for tok in self._tokens:
                tok.undeclare()
            self._session.close()
        except zenoh.ZError:
            pass


def _run_rogue(cls: type[Rogue], args: tuple[Any, ...], kwargs: dict[str, Any], conn: Any, rounds: Any) -> None:
    """A :class:`RogueProcess`'s child: the rogue, driven over ``conn``."""
    rogue = cls(*args, **kwargs)
    conn.send(rogue.targets())
    if conn.recv() == "start":
        rogue.start()
        while not conn.poll(0.05):
            rounds.value = rogue.rounds
        conn.recv()
    rogue.stop()
    rounds.value = rogue.rounds
    conn.send({"sent": dict(rogue.sent), "errors": rogue.errors, "first_stage": rogue.first_stage})


class RogueProcess:
    """A :class:`Rogue` (or a subclass) in a process of its own, as a rogue client is: its rounds
    take no CPU time or GIL from this process, where the coordinator runs. The same interface;
    ``sent``, ``errors`` and ``first_stage`` are known once it stopped."""

    def __init__(self, cls: type[Rogue], *args: Any, **kwargs: Any) -> None:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # never fork a process holding Zenoh sessions
        self._rounds = ctx.Value("q", 0)
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_run_rogue, args=(cls, args, kwargs, child, self._rounds), daemon=True)
        self._proc.start()
        if not self._conn.poll(60):
            raise AssertionError("the rogue's process did not come up")
        self._targets: list[str] = self._conn.recv()
        self.sent: Counter[str] = Counter()
        self.errors: list[str] = []
        self.first_stage: int | None = None
        self._stopped = False

    @property
    def rounds(self) -> int:
        return int(self._rounds.value)

    def targets(self) -> list[str]:
        return list(self._targets)

    def start(self) -> None:
        self._conn.send("start")

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        self._conn.send("stop")
        if self._conn.poll(30):
            result = self._conn.recv()
            self.sent, self.errors, self.first_stage = Counter(result["sent"]), result["errors"], result["first_stage"]
        self._proc.join(10)
        if self._proc.is_alive():
            self._proc.kill()
