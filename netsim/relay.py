"""The netsim process: the mission's Zenoh router and its radio.

Usage::

    python -m netsim.relay [SCENARIO.toml [--stages K]] --listen tcp/127.0.0.1:PORT --mission NAME \\
        [--agents N] [--comm-range R] [--metric lateral|euclidean] [--faults FILE.toml] [--seed S] \\
        [--key-file PATH] [--zenoh-config FILE.json5] [--stats-out FILE.json] [--watch-stdin]

The team's size, radio range and metric come from the scenario's world adapter
(:func:`scenario.world.team_world`), the same one the agents and the coordinator use; the
flags override it, or give them all without a scenario.

One session in ``mode: router`` both hosts the router (agents and the coordinator connect to it
as clients) and runs the netsim: it subscribes to ``radio/tx/*``, ``telemetry/*``,
``control/commit/*`` (a commit says where its UAV will be), ``netsim/stage`` and
``netsim/fault``, routes each radio message through the
:class:`~netsim.linkmodel.LinkModel` (via :class:`~netsim.core.NetsimCore`) and republishes
it on ``radio/rx/<dst>``, re-signed for its recipient, with BLOCK congestion control, after
the fault delay if any. Each sample is screened (its MAC) on the Zenoh network thread that
read it, which never blocks; what passes goes, in arrival order, to one router thread that
routes, publishes and releases the copies a delay fault holds back. It answers
``netsim/stats`` with the JSON statistics and holds the liveliness token ``alive/netsim/0``.

Stdout carries exactly one line, ``READY <endpoint>``, once the router accepts connections;
diagnostics go to stderr. SIGTERM (or EOF on stdin with ``--watch-stdin``, so that the relay
dies with the process that spawned it) closes the session and exits 0; SIGINT (Ctrl-C) the same,
with exit status 130. Exit status 2: bad arguments, fault file or key; 1: the router could not
start (e.g. port in use). Without a key on an endpoint other than loopback it warns on stderr.

The netsim's keys come from ``--key-file`` or ``$COOPSEARCH_KEY_FILE`` / ``$COOPSEARCH_KEY``
(its party file, or the mission secret), never from the command line; with keys,
unauthenticated traffic is refused before it is decoded, and counted.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import json
import math
import queue
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import zenoh

from . import keys
from .core import Inbound, NetsimCore
from .endpoints import no_key_warning
from .errors import NetsimError
from .faults import FaultSchedule
from .linkmodel import METRICS, LinkModel
from .messages import Party, load_keyring, seal_stats
from .stdin_watch import watch_stdin
from .zenoh_transport import RELAY_RUNTIME, open_session, router_config, use_mission_runtime

__all__ = ["Relay", "configure_parser", "run", "main"]

_BLOCK = zenoh.CongestionControl.BLOCK


class Relay:
    """The router session, the netsim routing in its callbacks and the delay worker thread
    (usable in-process too).

    Parameters
    ----------
    core : NetsimCore
        The netsim logic (link model, counters, rejections).
    listen : str
        Endpoint to listen on, e.g. ``tcp/127.0.0.1:7447``.
    config_file : str, optional
        Zenoh JSON5 configuration loaded first (authentication, TLS).
    """

    def __init__(self, core: NetsimCore, listen: str, *, config_file: str | None = None) -> None:
        self.core = core
        self.listen = listen
        self._config_file = config_file
        # Screened samples, for the router thread (None: only wake it).
        self._inbox: queue.SimpleQueue[tuple[Inbound, int | None, bytes, float] | None] = queue.SimpleQueue()
        self._delayed: list[tuple[float, int, int, bytes]] = []
        self._dseq = itertools.count()
        self._lock = threading.Lock()  # core state: callbacks, delay worker, stats queries
        self._screen_lock = threading.Lock()  # the core's counts of screened refusals
        self._stopping = threading.Event()
        self._worker: threading.Thread | None = None
        self._session: zenoh.Session | None = None
        self.started = time.monotonic()
        self.forwarded = 0

    def start(self) -> None:
        """Open the router and start routing.

        Raises
        ------
        TransportError
            If the router cannot listen on the endpoint.
        """
        m, n = self.core.mission, self.core.link.n_agents
        self._session = s = open_session(router_config(self.listen,
                                                       config_file=self._config_file))
        try:
            self._rx = [s.declare_publisher(keys.radio_rx(m, d), congestion_control=_BLOCK)
                        for d in range(n)]

            def inbound(kind: Inbound) -> zenoh.handlers.Callback:
                def cb(sample: zenoh.Sample) -> None:
                    if not self._stopping.is_set():
                        self._receive(kind, str(sample.key_expr), sample.payload.to_bytes())
                # Run on the network thread that read the sample (not queued for a Python thread
                # of the subscriber's): a flooding client then slows its own link, and what the
                # others send is not queued behind its bytes.
                return zenoh.handlers.Callback(cb, indirect=False)

            self._subs = [
                s.declare_subscriber(keys.radio_tx_all(m), inbound(Inbound.RADIO)),
                s.declare_subscriber(keys.telemetry_all(m), inbound(Inbound.TELEMETRY)),
                s.declare_subscriber(keys.control_commit_all(m), inbound(Inbound.COMMIT)),
                s.declare_subscriber(keys.netsim_stage(m), inbound(Inbound.STAGE)),
                s.declare_subscriber(keys.netsim_fault(m), inbound(Inbound.FAULT)),
            ]
            self._queryable = s.declare_queryable(keys.netsim_stats(m), self._on_query)
            self._worker = threading.Thread(target=self._run, name="netsim-router", daemon=True)
            self._worker.start()
            self._token = s.liveliness().declare_token(keys.alive(m, "netsim", 0))
        except Exception:
            self.close()
            raise

    def _receive(self, kind: Inbound, key: str, payload: bytes) -> None:
        """One inbound sample, on the network thread that read it: screened here, outside the
        lock (forged bytes cost a MAC and a count, and never wait for routing or a statistics
        query), then queued for the router thread. Never blocks: a flooding client's link
        waits for its own samples' screening only, and nothing of it is queued."""
        tx: int | None = None
        if kind in (Inbound.RADIO, Inbound.TELEMETRY, Inbound.COMMIT):
            try:
                tx = keys.last_id(key)
            except NetsimError:
                tx = None
        reason = self.core.screen(kind, tx, payload)
        if reason is not None:
            with self._screen_lock:
                self.core.count_screened(reason, kind, tx)
            return
        self._inbox.put((kind, tx, payload, time.monotonic()))

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            query.reply(query.key_expr, seal_stats(self.stats(), self.core.mission, self.core.stats_key))
        except zenoh.ZError as exc:  # the querier went away: nothing to answer
            print(f"netsim: stats reply failed: {exc}", file=sys.stderr)

    def stats(self) -> dict[str, Any]:
        """The netsim statistics plus a ``relay`` section (uptime, forwarded, queued)."""
        with self._lock:  # not the screening's lock: a flood must not hold up the answer
            s = self.core.stats()
            s["relay"] = {"uptime_s": time.monotonic() - self.started,
                          "forwarded": self.forwarded, "delayed_queued": len(self._delayed),
                          "endpoint": self.listen}
        return s

    def _handle(self, kind: Inbound, tx: int | None, payload: bytes, t: float) -> None:
        core = self.core
        if kind is Inbound.RADIO:
            assert tx is not None
            for delay, dst in core.on_radio(tx, payload, t, screened=True):
                self._forward(dst, payload, delay, t)
        elif kind is Inbound.TELEMETRY or kind is Inbound.COMMIT:
            if tx is None:
                core._reject(str(kind))
            elif kind is Inbound.TELEMETRY:
                core.on_telemetry(tx, payload, t, screened=True)
            else:
                core.on_commit(tx, payload, t, screened=True)
        elif kind is Inbound.STAGE:
            core.on_stage(payload, t, screened=True)
        elif kind is Inbound.FAULT:
            err = core.on_fault(payload, t, screened=True)
            if err:
                print(f"netsim: fault command refused: {err}", file=sys.stderr)
        # Telemetry and stage starts release held next-stage messages (empty otherwise).
        for delay, dst, held in core.take_released():
            self._forward(dst, held, delay, t)

    def _forward(self, dst: int, payload: bytes, delay: float, t: float) -> None:
        payload = self.core.delivery(payload, dst)
        if delay <= 0.0:
            self._rx[dst].put(payload)
            self.forwarded += 1
        else:
            heapq.heappush(self._delayed, (t + delay, next(self._dseq), dst, payload))

    def _process(self, item: tuple[Inbound, int | None, bytes, float] | None) -> None:
        """Handle one screened item (None: none) and deliver the delayed copies now due.

        On the router thread, under the lock (which statistics queries take too). Causal
        order is kept: Zenoh reads the samples of one link in order, the network threads
        queue them in that order, and a router hands a sample to its local subscribers before
        it forwards anything that link sent later. Never raises.
        """
        try:
            with self._lock:
                if item is not None:
                    self._handle(*item)
                if self._delayed:
                    now = time.monotonic()
                    while self._delayed and self._delayed[0][0] <= now:
                        _, _, dst, payload = heapq.heappop(self._delayed)
                        self._rx[dst].put(payload)
                        self.forwarded += 1
        except zenoh.ZError as exc:
            if not self._stopping.is_set():
                print(f"netsim: publish failed: {exc}", file=sys.stderr)
        except Exception as exc:  # a bug must not silently stop all routing
            with self._lock:
                self.core._reject("internal_error")
            print(f"netsim: internal error on {item!r:.80}: {exc!r}", file=sys.stderr)

    def _run(self) -> None:
        # Routes what the network threads queue, and releases delayed copies when due.
        while not self._stopping.is_set():
            timeout = 0.2
            if self._delayed:
                timeout = min(timeout, max(0.0, self._delayed[0][0] - time.monotonic()))
            try:
                item = self._inbox.get(timeout=timeout)
            except queue.Empty:
                item = None
            if not self._stopping.is_set():
                self._process(item)

    def close(self) -> None:
        """Stop the worker and close the session (idempotent)."""
        self._stopping.set()
        self._inbox.put(None)
        if self._worker is not None and self._worker is not threading.current_thread():
            self._worker.join(timeout=2.0)
        if self._session is not None:
            s, self._session = self._session, None
            s.close()

    def __enter__(self) -> Relay:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def configure_parser(p: argparse.ArgumentParser) -> None:
    """Arguments of the netsim process (``coopsearch netsim`` has the same)."""
    p.add_argument("scenario", metavar="SCENARIO.toml", nargs="?",
                   help="take the team's size, radio range and metric from this scenario (either world)")
    p.add_argument("--listen", required=True, metavar="ENDPOINT", help="e.g. tcp/0.0.0.0:7447")
    p.add_argument("--mission", default="coopsearch", help="mission name ([A-Za-z0-9_-], <= 64; default: %(default)s)")
    p.add_argument("--stages", type=int, metavar="K", help="the mission's stage count, when it overrides the scenario's")
    p.add_argument("--agents", type=int, help="team size N (default: the scenario's)")
    p.add_argument("--comm-range", type=float, help="radio range (default: the scenario's)")
    p.add_argument("--metric", choices=METRICS, help="how range is measured (default: the scenario's world's)")
    p.add_argument("--faults", metavar="FAULTS.toml", help="fault schedule (TOML)")
    p.add_argument("--seed", type=int, default=0, help="seed of the link model's random draws (default: 0)")
    p.add_argument("--key-file", metavar="PATH", help="the netsim's key file, or the mission secret (mode 0600)")
    p.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 router config (user/password, TLS)")
    p.add_argument("--stats-out", metavar="FILE", help=argparse.SUPPRESS)
    p.add_argument("--watch-stdin", action="store_true", help=argparse.SUPPRESS)


def _team(args: argparse.Namespace) -> tuple[int, float, str]:
    """Team size, radio range and metric: from the scenario, with the flags overriding."""
    agents, comm_range, metric = args.agents, args.comm_range, args.metric
    if args.scenario:
        from scenario import load_scenario
        from scenario.world import team_world

        world = team_world(load_scenario(args.scenario, stages=args.stages))
        agents = world.n_vehicles if agents is None else agents
        comm_range = world.comm_range if comm_range is None else comm_range
        metric = str(world.metric) if metric is None else metric
    if agents is None or comm_range is None:
        raise NetsimError("give a SCENARIO or both --agents and --comm-range")
    return agents, comm_range, metric or "lateral"


def run(args: argparse.Namespace) -> int:
    """Run the netsim until SIGTERM/SIGINT (or EOF on stdin); returns the exit status: 0 when
    stopped (SIGTERM, EOF), 130 on Ctrl-C (SIGINT), 2 for bad input, 1 if it cannot listen."""
    from scenario import ScenarioError

    try:
        keys.validate_mission(args.mission)
        n, comm_range, metric = _team(args)
        if n < 1 or n > 4096:
            raise NetsimError(f"--agents must be in 1..4096, got {n}")
        if math.isnan(comm_range) or comm_range < 0:
            raise NetsimError(f"--comm-range must be >= 0, got {comm_range}")
        faults = (FaultSchedule.from_toml_file(args.faults, n)
                  if args.faults else None)
        link = LinkModel(n, comm_range, metric, faults, args.seed)
        core = NetsimCore(args.mission, link, load_keyring(Party.NETSIM, link.n_agents, path=args.key_file))
    except (NetsimError, ScenarioError) as exc:
        print(f"netsim: error: {exc}", file=sys.stderr)
        return 2
    if core.keys is None and (warning := no_key_warning(args.listen)) is not None:
        print(f"netsim: warning: {warning}", file=sys.stderr, flush=True)
    stop = threading.Event()
    interrupted: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        if signum == signal.SIGINT:
            interrupted.append(signum)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    use_mission_runtime(RELAY_RUNTIME)  # this process holds one session: the router's
    relay = Relay(core, args.listen, config_file=args.zenoh_config)
    try:
        relay.start()
    except NetsimError as exc:
        print(f"netsim: error: {exc}", file=sys.stderr)
        return 1
    try:
        if args.watch_stdin:
            watch_stdin(stop.set)
        print(f"READY {args.listen}", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        final = relay.stats()
        relay.close()
        if args.stats_out:
            try:
                with open(args.stats_out, "w", encoding="utf-8") as fh:
                    json.dump(final, fh)
            except OSError as exc:
                print(f"netsim: cannot write {args.stats_out}: {exc}", file=sys.stderr)
    return 130 if interrupted else 0  # Ctrl-C, as for every coopsearch command; else stopped as asked


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m netsim.relay``: the same as ``coopsearch netsim``."""
    p = argparse.ArgumentParser(prog="python -m netsim.relay", description="coopsearch netsim: Zenoh router + radio model")
    configure_parser(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
