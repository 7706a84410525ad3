"""The Zenoh implementation of the transport seam, and Zenoh configuration helpers.

A :class:`ZenohTransport` is a client session to the mission router (hosted by the netsim relay).
Zenoh-python runs each subscriber's callbacks on a Python thread of its own, fed by Zenoh's
receiving thread. By default they only push to a ``queue.SimpleQueue``, and the handlers, the
peer handler and the timers all run on the thread that calls :meth:`poll` / :meth:`run`, one
at a time (the seam's contract). With ``inline=True`` the message handler runs right on that
callback thread instead, under the lock that also serialises the timers and the peer handler:
still one call at a time, but without a second thread hand-over (a wake-up and a GIL
transfer, 40–100 µs on these machines) for every message. That is for a node whose handlers
are short and whose polling thread has nothing else to do: an agent.

Every publisher uses ``CongestionControl.BLOCK`` (protocol traffic must not be dropped by a
burst) and the default reliable channel. Declaration order gives a readiness guarantee: the
subscribers are declared before the node's liveliness token, and the router processes one
client's declarations in order, so once a peer sees ``alive/<role>/<id>`` the router already
routes that node's inbox.

Never fork a process that has an open session (use ``subprocess`` or the ``spawn`` start
method), and always :meth:`close` (or use ``with``): an open session keeps the process alive.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
import os
import queue
import re
import socket
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import zenoh

from . import keys
from .errors import MessageError, NetsimError, TransportError
from .messages import open_stats
from .transport import RECEIVES, Handler, Node, PeerHandler, check_delay, check_publish, check_radio

__all__ = [
    "free_tcp_port",
    "router_config",
    "client_config",
    "open_session",
    "RUNTIME",
    "RELAY_RUNTIME",
    "use_mission_runtime",
    "ZenohTimer",
    "ZenohTransport",
    "query_stats",
]

_BLOCK = zenoh.CongestionControl.BLOCK


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (another process may still take it: retry)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _as_list(endpoints: str | Iterable[str]) -> list[str]:
    eps = [endpoints] if isinstance(endpoints, str) else list(endpoints)
    if not eps or not all(isinstance(e, str) and "/" in e for e in eps):
        raise TransportError(f"invalid endpoints {endpoints!r}: expected e.g. "
                             "'tcp/127.0.0.1:7447'")
    return eps


#: Zenoh settings of every mission session unless its config file names the section.
#: Shared memory off: with it on (Zenoh's default) every process maps a 16 MiB pool and
#: the pools of its peers (each touched one counts in RSS: +32 MB per agent, +16 MB per
#: agent in the router), for no latency gain at our message sizes (<= 30 kB on loopback).
SESSION_DEFAULTS: dict[str, tuple[str, Any]] = {
    "transport/shared_memory/enabled": ("shared_memory", False),
}


def _config(mode: str, key: str, endpoints: str | Iterable[str], config_file: str | None,
            extra: Mapping[str, Any] | None) -> zenoh.Config:
    try:
        conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
        text = _read_text(config_file) if config_file else ""
        for path, (section, value) in SESSION_DEFAULTS.items():
            if section not in text:  # the operator's file decides what it mentions
                conf.insert_json5(path, json.dumps(value))
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5(key, json.dumps(_as_list(endpoints)))
        # Missions are wired explicitly; multicast scouting would join unrelated sessions.
        conf.insert_json5("scouting/multicast/enabled", "false")
        for path, value in (extra or {}).items():
            conf.insert_json5(path, json.dumps(value))
    except zenoh.ZError as exc:
        raise TransportError(f"invalid zenoh configuration: {exc}") from exc
    return conf


def _read_text(path: str) -> str:
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read()
    except (OSError, UnicodeDecodeError):
        return ""  # Config.from_file has already accepted (or refused) the file


def router_config(listen: str | Iterable[str], *, config_file: str | None = None,
                  extra: Mapping[str, Any] | None = None) -> zenoh.Config:
    """Configuration of a router listening on ``listen`` (e.g. ``tcp/127.0.0.1:7447``).

    ``config_file`` (a Zenoh JSON5 file: users/passwords under ``transport/auth/usrpwd``, TLS
    under ``transport/link/tls``) is loaded first; ``extra`` maps config paths to JSON values.
    """
    return _config("router", "listen/endpoints", listen, config_file, extra)


def client_config(connect: str | Iterable[str], *, config_file: str | None = None,
                  extra: Mapping[str, Any] | None = None) -> zenoh.Config:
    """Configuration of a client of the router at ``connect`` (see :func:`router_config`)."""
    return _config("client", "connect/endpoints", connect, config_file, extra)


#: Zenoh's async runtime in every mission process (the ``ZENOH_RUNTIME`` syntax): each of its
#: thread pools (``rx``, ``tx``, ``net``, ``acc``) handed over to one ``app`` worker thread.
#: By default each pool has threads of its own, so a sample crosses several of them between
#: the socket and a callback (each crossing a futex wake-up, costly in these VMs). With the
#: runtime on one thread the relay's CPU per routed small message fell from ~113 to ~65 us
#: (``bench`` hop section) and a bare Python router hop from ~140 to ~90 us; the N = 7 stage
#: latency by ~5 % in optimal and best leader (interleaved A/B, both orders; unchanged in
#: best paths within this VM's +-10 % noise). The Python callbacks are unaffected:
#: zenoh-python runs them on threads of their own. Only for a process with one session (the
#: agents and the netsim set it on start): sessions that share a process share its runtime,
#: and one flooding them all starves the others.
RUNTIME = ("(rx: (handover: app), acc: (handover: app), tx: (handover: app), "
           "net: (handover: app), app: (worker_threads: 1))")

#: The netsim's runtime: as :data:`RUNTIME`, with two worker threads. The router reads every
#: client's link and runs the netsim's callbacks on the thread that read the sample; with one
#: thread, a client that floods its link holds up every other link's samples behind its own.
RELAY_RUNTIME = RUNTIME.replace("worker_threads: 1", "worker_threads: 2")


def use_mission_runtime(runtime: str = RUNTIME) -> None:
    """Have this process's Zenoh runtime be ``runtime``, unless ``$ZENOH_RUNTIME`` names one.
    Zenoh reads the variable once, when the process opens its first session: call it before,
    in a process that will hold just one session."""
    os.environ.setdefault("ZENOH_RUNTIME", runtime)


def open_session(conf: zenoh.Config, retry_s: float = 0.0, *, endpoint: str = "",
                 on_retry: Callable[[int, float], None] | None = None) -> zenoh.Session:
    """Open a session, retrying for up to ``retry_s`` seconds while the router is not up.

    ``endpoint`` names the router in the error; ``on_retry(attempts, elapsed_s)`` is called
    after each failed attempt that will be retried (a caller says it is still trying).

    Raises
    ------
    TransportError
        If it cannot be opened in time: where, how many attempts over how long, and Zenoh's
        reason.
    """
    t0 = time.monotonic()
    attempts = 0
    while True:
        attempts += 1
        try:
            return zenoh.open(conf)
        except zenoh.ZError as exc:
            elapsed = time.monotonic() - t0
            if elapsed >= retry_s:
                where = f" to {endpoint}" if endpoint else ""
                tried = f" ({attempts} attempts in {elapsed:.1f} s)" if attempts > 1 else ""
                raise TransportError(f"cannot open zenoh session{where}{tried}: {_reason(exc)}") from exc
            if on_retry is not None:
                on_retry(attempts, elapsed)
            time.sleep(0.05)


def _reason(exc: BaseException) -> str:
    """Zenoh's message without the source location it appends (`` at /path/file.rs:447.``)."""
    return re.sub(r"\s+at\s+\S+\.rs:\d+\.?\s*$", "", str(exc)).strip()


class ZenohTimer:
    """Handle of a timer of a :class:`ZenohTransport`."""

    __slots__ = ("fn", "cancelled")

    def __init__(self, fn: Callable[[], None]) -> None:
        self.fn = fn
        self.cancelled = False

    def cancel(self) -> None:
        """Prevent the callback from running."""
        self.cancelled = True


class ZenohTransport:
    """A node's client session to the mission router (implements the Transport seam).

    Parameters
    ----------
    mission : str
        Mission name.
    node : Node
        This process's identity.
    connect : str or list of str
        Router endpoint(s), e.g. ``tcp/127.0.0.1:7447``.
    handler : callable
        ``handler(channel, payload)`` for inbound messages (see :mod:`netsim.transport`).
    peer_handler : callable, optional
        ``peer_handler(role, id, alive)`` on liveliness changes of other nodes (including the
        netsim, role ``"netsim"``); existing tokens are reported on start.
    connect_timeout : float
        Seconds to keep retrying while the router is not up.
    on_retry : callable, optional
        ``on_retry(attempts, elapsed_s)`` after each failed attempt to reach the router that
        will be retried (see :func:`open_session`).
    config_file, extra_config
        Passed to :func:`client_config` (authentication, TLS).
    inline : bool
        Run the message handler on Zenoh's callback thread (see the module docstring); the
        polling thread then runs only the timers and the peer handler, and :meth:`run`
        re-evaluates ``until`` after every message. It starts with the first :meth:`poll`
        (or :meth:`run`), which first handles, in order, what arrived before it.
    """

    def __init__(self, mission: str, node: Node, connect: str | Iterable[str], handler: Handler,
                 *, peer_handler: PeerHandler | None = None, connect_timeout: float = 10.0,
                 config_file: str | None = None,
                 extra_config: Mapping[str, Any] | None = None, inline: bool = False,
                 on_retry: Callable[[int, float], None] | None = None) -> None:
        self.mission = keys.validate_mission(mission)
        self.node = node
        self._handler = handler
        self._peer_handler = peer_handler
        self._q: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()
        self._timers: list[tuple[float, int, ZenohTimer]] = []
        self._tseq = itertools.count()
        self._tlock = threading.Lock()
        self._stop = False
        self.closed = False
        self.inline = bool(inline)
        # Inline dispatch starts with the first poll: the handler's owner is bound by then
        # (the subscribers exist, and may hear something, before this constructor returns).
        self._live = False
        # One handler, timer or peer call at a time, whichever thread makes it (re-entrant:
        # _go_live dispatches while holding it).
        self._serial = threading.RLock()
        # When the polling thread will next look at the timers by itself (inf: it is not
        # waiting, so it will); a new timer due earlier must wake it.
        self._looks_at = math.inf
        self._until: Callable[[], bool] | None = None
        self._failure: BaseException | None = None
        self._session = open_session(client_config(connect, config_file=config_file, extra=extra_config),
                                     connect_timeout, endpoint=", ".join(_as_list(connect)), on_retry=on_retry)
        try:
            self._declare()
        except Exception as exc:
            self._session.close()
            raise TransportError(f"cannot declare zenoh entities: {exc}") from exc

    def _declare(self) -> None:
        s, m, node = self._session, self.mission, self.node
        self._pubs: dict[str, zenoh.Publisher] = {}
        # Not express=True: tried on every publisher (and the relay's), best-leader missions
        # stalled after a few stages, the agents seeing the coordinator's token go (1.10.2).
        if node.role == "agent":
            self._pubs = {
                "radio": s.declare_publisher(keys.radio_tx(m, node.id), congestion_control=_BLOCK),
                "telemetry": s.declare_publisher(keys.telemetry(m, node.id),
                                                 congestion_control=_BLOCK),
                "commit": s.declare_publisher(keys.control_commit(m, node.id),
                                              congestion_control=_BLOCK),
                "hello": s.declare_publisher(keys.control_hello(m, node.id),
                                             congestion_control=_BLOCK),
            }
            subs = {"radio": keys.radio_rx(m, node.id), "stage": keys.control_stage(m)}
        else:
            self._pubs = {
                "stage": s.declare_publisher(keys.control_stage(m), congestion_control=_BLOCK),
                "fault": s.declare_publisher(keys.netsim_fault(m), congestion_control=_BLOCK),
                "clock": s.declare_publisher(keys.netsim_stage(m), congestion_control=_BLOCK),
            }
            subs = {"commit": keys.control_commit_all(m), "hello": keys.control_hello_all(m),
                    "fault": keys.netsim_fault(m)}
        assert set(subs) == set(RECEIVES[node.role])
        q = self._q
        self._subs = [s.declare_subscriber(key, self._inline_cb(ch) if self.inline else self._make_cb(ch, q))
                      for ch, key in subs.items()]
        if self._peer_handler is not None:
            self._live_sub = s.liveliness().declare_subscriber(
                keys.alive_all(m), self._on_alive, history=True)
        # Last: seeing this token means our subscribers are routed (see module docstring).
        self._token = s.liveliness().declare_token(keys.alive(m, node.role, node.id))

    @staticmethod
    def _make_cb(channel: str, q: queue.SimpleQueue) -> Callable[[zenoh.Sample], None]:
        def cb(sample: zenoh.Sample) -> None:
            q.put(("msg", channel, sample.payload.to_bytes()))
        return cb

    def _inline_cb(self, channel: str) -> Callable[[zenoh.Sample], None]:
        def cb(sample: zenoh.Sample) -> None:
            payload = sample.payload.to_bytes()
            with self._serial:
                if self.closed or self._failure is not None:
                    return
                if not self._live:  # before the first poll: queued, handled then in order
                    self._q.put(("msg", channel, payload))
                    return
                try:
                    self._handler(channel, payload)
                    done = self._until is not None and self._until()
                except BaseException as exc:  # re-raised by poll, on the polling thread
                    self._failure, done = exc, True
            if done:
                self._q.put(("wake",))
        return cb

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            role, ident = keys.parse_alive(str(sample.key_expr))
        except NetsimError:
            return
        if (role, ident) != (self.node.role, self.node.id):
            self._q.put(("peer", role, ident, sample.kind == zenoh.SampleKind.PUT))

    # --- the seam -------------------------------------------------------------------------

    def send_radio(self, dst: int, payload: bytes) -> None:
        """Publish on ``radio/tx/<self>``; the netsim decides whether ``dst`` gets it."""
        if self.closed:
            raise TransportError("transport is closed")
        check_radio(self.node, self.mission, dst, payload)
        self._put("radio", payload)

    def publish(self, channel: str, payload: bytes) -> None:
        """Publish on a channel of this node's role."""
        if self.closed:
            raise TransportError("transport is closed")
        check_publish(self.node, channel)
        self._put(channel, payload)

    def _put(self, channel: str, payload: bytes) -> None:
        try:
            self._pubs[channel].put(bytes(payload))
        except zenoh.ZError as exc:
            raise TransportError(f"publish on {channel!r} failed: {exc}") from exc

    def now(self) -> float:
        """Monotonic wall-clock seconds."""
        return time.monotonic()

    def call_later(self, delay: float, fn: Callable[[], None]) -> ZenohTimer:
        """Run ``fn()`` on the polling thread after ``delay`` seconds (thread-safe)."""
        t = ZenohTimer(fn)
        due = time.monotonic() + check_delay(delay)
        with self._tlock:
            heapq.heappush(self._timers, (due, next(self._tseq), t))
        # From an inline handler, waking the polling thread for a timer it will reach anyway
        # would cost the hand-over inline mode saves (the runner re-arms on most messages).
        if due < self._looks_at:
            self._q.put(("wake",))
        return t

    # --- driving --------------------------------------------------------------------------

    def _run_due_timers(self) -> tuple[int, float | None]:
        """Run due timers; return how many ran and when the next is due (None if none)."""
        n = 0
        while True:
            with self._tlock:
                while self._timers and self._timers[0][2].cancelled:
                    heapq.heappop(self._timers)  # so that poll does not wake up for it
                if not self._timers:
                    return n, None
                due, _, t = self._timers[0]
                if due > time.monotonic():
                    return n, due
                heapq.heappop(self._timers)
            with self._serial:
                if not t.cancelled and not self.closed:
                    t.fn()
                    n += 1

    def _dispatch(self, item: tuple[Any, ...]) -> int:
        with self._serial:
            if item[0] == "msg":
                self._handler(item[1], item[2])
                return 1
            if item[0] == "peer" and self._peer_handler is not None:
                self._peer_handler(item[1], item[2], item[3])
                return 1
            return 0  # "wake"

    def _go_live(self) -> int:
        """Handle, in order, what arrived before the first poll, then let later messages be
        handled as they arrive (atomically: no inline call can overtake a queued message)."""
        n = 0
        with self._serial:
            while True:
                try:
                    n += self._dispatch(self._q.get_nowait())
                except queue.Empty:
                    break
            self._live = True
        return n

    def _raise_failure(self) -> None:
        if self._failure is not None:
            exc, self._failure = self._failure, None
            raise exc

    def poll(self, timeout: float = 0.0) -> int:
        """Run due timers and every queued inbound event, waiting up to ``timeout`` seconds
        for the first one; returns the number of handler and timer calls made (inline
        handler calls are not among them: they run as messages arrive, and an exception one
        raised is raised here)."""
        deadline = time.monotonic() + timeout
        n = 0
        if self.inline and not self._live:
            n += self._go_live()
        while not self.closed:
            self._looks_at = math.inf
            self._raise_failure()
            ran, nxt = self._run_due_timers()
            n += ran
            while not self.closed:  # drain what is already queued, without waiting
                try:
                    n += self._dispatch(self._q.get_nowait())
                except queue.Empty:
                    break
            now = time.monotonic()
            if n or self._stop or now >= deadline or (self._until is not None and self._until()):
                break
            wake = deadline if nxt is None else min(deadline, nxt)
            self._looks_at = wake
            try:
                n += self._dispatch(self._q.get(timeout=max(0.0, wake - now)))
            except queue.Empty:
                pass
        self._looks_at = math.inf
        self._raise_failure()
        return n

    def run(self, until: Callable[[], bool] | None = None, timeout: float | None = None) -> bool:
        """Poll until ``until()`` is true, :meth:`stop` is called, or ``timeout`` passes.

        Returns
        -------
        bool
            True if ``until()`` became true or stop was requested, False on timeout or close.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        self._until = until
        try:
            while not self.closed:
                if self._stop or (until is not None and until()):
                    return True
                left = 0.1 if deadline is None else min(0.1, deadline - time.monotonic())
                if left <= 0:
                    return False
                self.poll(left)
            return False
        finally:
            self._until = None
            self._stop = False

    def stop(self) -> None:
        """Make :meth:`run` return (thread-safe)."""
        self._stop = True
        self._q.put(("wake",))

    # --- extras ---------------------------------------------------------------------------

    def peers(self, role: str | None = None, timeout: float = 1.0) -> set[tuple[str, int]]:
        """The ``(role, id)`` of every live node (liveliness query through the router)."""
        found = set()
        try:
            for reply in self._session.liveliness().get(keys.alive_all(self.mission, role),
                                                        timeout=timeout):
                if reply.ok is not None:
                    try:
                        found.add(keys.parse_alive(str(reply.ok.key_expr)))
                    except NetsimError:
                        pass
        except zenoh.ZError as exc:
            raise TransportError(f"liveliness query failed: {exc}") from exc
        return found

    def wait_for_peers(self, expected: Iterable[tuple[str, int]], timeout: float = 10.0) -> None:
        """Block until every ``(role, id)`` in ``expected`` is alive.

        Raises
        ------
        TransportError
            Listing the missing ones after ``timeout`` seconds.
        """
        want = set(expected)
        deadline = time.monotonic() + timeout
        while True:
            missing = want - self.peers(timeout=min(1.0, max(0.1, deadline - time.monotonic())))
            if not missing:
                return
            if time.monotonic() >= deadline:
                raise TransportError(f"peers not alive after {timeout} s: {sorted(missing)}")
            time.sleep(0.02)

    def query_stats(self, timeout: float = 2.0, key: bytes | None = None) -> dict[str, Any]:
        """The netsim's statistics (see :func:`query_stats`)."""
        return query_stats(self._session, self.mission, timeout, key)

    @property
    def session(self) -> zenoh.Session:
        """The underlying session (for extra declarations; do not close it directly)."""
        return self._session

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._session.close()
        except zenoh.ZError:  # a dead router: the session is gone either way (best effort)
            pass

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"ZenohTransport({self.mission!r}, {self.node}, pid={os.getpid()})"


def query_stats(session: zenoh.Session, mission: str, timeout: float = 2.0,
                key: bytes | None = None) -> dict[str, Any]:
    """Query ``netsim/stats`` of ``mission`` over ``session``; returns the decoded JSON.

    With the mission ``key``, every reply is heard and only one signed by the netsim with
    that key is accepted (a rogue queryable's answer is refused, whichever comes first).

    Raises
    ------
    TransportError
        If no netsim answers (authentically, with ``key``) within ``timeout``, or the reply
        is not JSON.
    """
    selector = keys.netsim_stats(mission)
    # With a key, hear every replier unconsolidated: a rogue must not hide the netsim.
    refused: list[str] = []
    try:
        if key:
            replies = session.get(selector, timeout=timeout, target=zenoh.QueryTarget.ALL,
                                  consolidation=zenoh.ConsolidationMode.NONE)
        else:
            replies = session.get(selector, timeout=timeout)
        for reply in replies:  # as they arrive
            if reply.ok is None:
                continue
            try:
                return open_stats(reply.ok.payload.to_bytes(), mission, key)
            except MessageError as exc:
                if key is None:
                    raise TransportError(str(exc)) from exc
                refused.append(str(exc))
    except zenoh.ZError as exc:
        raise TransportError(f"stats query failed: {exc}") from exc
    if refused:
        raise TransportError(f"no authentic netsim statistics on {selector}: "
                             f"{len(refused)} repl{'y' if len(refused) == 1 else 'ies'} refused ({refused[0]})")
    raise TransportError(f"no netsim answered {selector} within {timeout} s")
