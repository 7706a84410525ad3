"""An in-memory discrete-event network implementing the transport seam in virtual time.

It models the Zenoh deployment hop for hop: every publication takes ``latency`` seconds to reach
the router (where the netsim sits) and ``latency`` more to reach each subscriber; radio messages
are routed by the same :class:`~netsim.core.NetsimCore` and
:class:`~netsim.linkmodel.LinkModel` as in the relay, so range, faults, delays and counters are
identical. Fault delays add to the second hop.

With ``jitter`` the second hop to each node takes up to that much longer (seeded), as busy
router threads make it: Zenoh keeps the order of what one publisher sends one subscriber, not
across publishers (the router fans each link's samples out on that link's own thread). So a
StageStart reaches agents at different times, and a neighbour's message of the new stage
(relayed by the netsim) can overtake it.

Events are ``(time, seq)`` ordered; ``seq`` is a global counter, so equal times run in creation
order and the same seed and inputs give the same event order, every run. Handlers and timers run
one at a time inside :meth:`MemoryNetwork.run_until_idle` / :meth:`run_until` / :meth:`step`;
an exception from one propagates out of the run call (tests fail loudly).

Example
-------
>>> net = MemoryNetwork("m", n_agents=2, comm_range=1.0)
>>> inbox = []
>>> a0 = net.attach(Node.agent(0), lambda ch, p: None)
>>> a1 = net.attach(Node.agent(1), lambda ch, p: inbox.append(ch))
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .core import NetsimCore
from .errors import TransportError
from .faults import FaultSchedule
from .keys import validate_mission
from .linkmodel import LinkModel
from .messages import Keyring
from .transport import RECEIVES, Handler, Node, PeerHandler, check_delay, check_publish, check_radio

__all__ = ["MemoryNetwork", "MemoryTransport", "MemoryTimer"]

NETSIM_PEER = ("netsim", 0)


class MemoryTimer:
    """Handle of a scheduled event; :meth:`cancel` prevents it from running."""

    __slots__ = ("fn", "args", "cancelled")

    def __init__(self, fn: Callable[..., None], args: tuple[Any, ...]) -> None:
        self.fn = fn
        self.args = args
        self.cancelled = False

    def cancel(self) -> None:
        """Prevent the callback from running."""
        self.cancelled = True


class MemoryNetwork:
    """Virtual clock, event queue, netsim and the attached nodes.

    Parameters
    ----------
    mission : str
        Mission name.
    n_agents : int
        Team size (ignored if ``link`` is given).
    comm_range : float
        Communication range (default: unlimited).
    metric : {"lateral", "euclidean"}
        Range metric.
    faults : FaultSchedule, optional
        Scheduled faults.
    seed : int
        Seed of the link model.
    latency : float
        One hop (client to router, or router to client), seconds.
    keys : Keyring, optional
        The netsim's keys (see :class:`NetsimCore`).
    link : LinkModel, optional
        Use this link model instead of building one.
    jitter : float
        Extra delay, uniform in ``[0, jitter]`` seconds, of each router-to-node hop (order
        kept per publisher and node; seeded by ``seed``); 0 (default) draws nothing.
    """

    def __init__(self, mission: str, n_agents: int = 1, comm_range: float = math.inf,
                 metric: str = "lateral", faults: FaultSchedule | None = None, seed: int = 0,
                 latency: float = 1e-4, keys: Keyring | None = None,
                 link: LinkModel | None = None, jitter: float = 0.0) -> None:
        self.mission = validate_mission(mission)
        self.latency = check_delay(latency)
        self.jitter = check_delay(jitter)
        self._jitter_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x6a17,)))
        # Latest jittered arrival per (publisher, node): one publisher's samples stay in order.
        self._hop_at: dict[tuple[Node | None, Node], float] = {}
        self.link = link if link is not None else LinkModel(n_agents, comm_range, metric,
                                                            faults, seed)
        self.core = NetsimCore(mission, self.link, keys)
        self._now = 0.0
        self._heap: list[tuple[float, int, MemoryTimer]] = []
        self._seq = itertools.count()
        self._nodes: dict[Node, MemoryTransport] = {}
        self.events = 0
        self.undeliverable = 0

    # --- clock and events -----------------------------------------------------------------

    def now(self) -> float:
        """Virtual time, seconds."""
        return self._now

    def call_at(self, t: float, fn: Callable[..., None], *args: Any) -> MemoryTimer:
        """Run ``fn(*args)`` at virtual time ``t`` (not before now)."""
        if not isinstance(t, (int, float)) or math.isnan(t):
            raise TransportError(f"invalid event time {t!r}")
        ev = MemoryTimer(fn, args)
        heapq.heappush(self._heap, (max(float(t), self._now), next(self._seq), ev))
        return ev

    def call_later(self, delay: float, fn: Callable[..., None], *args: Any) -> MemoryTimer:
        """Run ``fn(*args)`` ``delay`` seconds from now."""
        return self.call_at(self._now + check_delay(delay), fn, *args)

    @property
    def pending(self) -> int:
        """Number of queued events (cancelled ones included until they are popped)."""
        return len(self._heap)

    def step(self) -> bool:
        """Run the next event; False if there is none."""
        while self._heap:
            t, _, ev = heapq.heappop(self._heap)
            if ev.cancelled:
                continue
            self._now = t
            self.events += 1
            ev.fn(*ev.args)
            return True
        return False

    def run_until_idle(self, max_events: int | None = None) -> int:
        """Run events until none is left; returns how many ran.

        Raises
        ------
        TransportError
            If more than ``max_events`` would run (e.g. a timer that re-arms forever).
        """
        n = 0
        while self.step():
            n += 1
            if max_events is not None and n >= max_events and self._heap:
                raise TransportError(f"network not idle after {max_events} events")
        return n

    def run_until(self, t: float) -> int:
        """Run every event due at or before ``t``, then set the clock to ``t``."""
        n = 0
        while self._heap and self._heap[0][0] <= t:
            n += self.step()
        self._now = max(self._now, t)
        return n

    # --- nodes ----------------------------------------------------------------------------

    def attach(self, node: Node, handler: Handler,
               peer_handler: PeerHandler | None = None) -> MemoryTransport:
        """Connect a node; returns its transport.

        Liveliness: after one hop every other node's ``peer_handler`` sees ``(role, id,
        True)``, and the new node sees every node already present (and the netsim).
        """
        if node in self._nodes:
            raise TransportError(f"{node.role} {node.id} is already attached")
        if node.role == "agent" and node.id >= self.link.n_agents:
            raise TransportError(f"agent {node.id} is outside a team of {self.link.n_agents}")
        tr = MemoryTransport(self, node, handler, peer_handler)
        peers = [NETSIM_PEER] + [(n.role, n.id) for n in self._nodes]
        self._nodes[node] = tr
        for other in list(self._nodes.values()):
            if other is not tr:
                self.call_later(self.latency, other._peer, node.role, node.id, True)
        for role, ident in peers:
            self.call_later(self.latency, tr._peer, role, ident, True)
        return tr

    def detach(self, node: Node) -> None:
        """Disconnect a node (as on close or SIGKILL): the others see it gone after one hop;
        messages still in flight to it are discarded (counted in ``undeliverable``)."""
        tr = self._nodes.pop(node, None)
        if tr is None:
            return
        tr.closed = True
        for other in self._nodes.values():
            self.call_later(self.latency, other._peer, node.role, node.id, False)

    crash = detach

    def transport(self, node: Node) -> MemoryTransport | None:
        """The transport of an attached node, if any."""
        return self._nodes.get(node)

    def stats(self) -> dict[str, Any]:
        """Netsim statistics (as the relay's ``netsim/stats``) plus ``network`` counters."""
        s = self.core.stats()
        s["network"] = {"events": self.events, "undeliverable": self.undeliverable,
                        "virtual_time_s": self._now}
        return s

    # --- routing (what the router and the netsim do) --------------------------------------

    def _deliver(self, node: Node, channel: str, payload: bytes) -> None:
        tr = self._nodes.get(node)
        if tr is None or tr.closed:
            self.undeliverable += 1
            return
        tr._handler(channel, payload)

    def _hop(self, source: Node | None, node: Node, channel: str, payload: bytes,
             delay: float = 0.0) -> None:
        """Send what ``source`` published (None: the netsim) from the router to ``node``: one
        hop plus jitter, then ``delay`` (a fault's, which may reorder; jitter does not)."""
        t = self._now + self.latency
        if self.jitter > 0.0:
            key = (source, node)
            t = max(t + self.jitter * float(self._jitter_rng.random()), self._hop_at.get(key, 0.0))
            self._hop_at[key] = t
        self.call_at(t + delay, self._deliver, node, channel, payload)

    def _fanout(self, source: Node, channel: str, payload: bytes) -> None:
        # Called at the router; subscribers get it one hop later, in attach order.
        for node in self._nodes:
            if channel in RECEIVES[node.role]:
                self._hop(source, node, channel, payload)

    def _radio_at_router(self, sender: int, payload: bytes) -> None:
        for delay, dst in self.core.on_radio(sender, payload, self._now):
            self._hop(None, Node.agent(dst), "radio", self.core.delivery(payload, dst), delay)

    def _publish_at_router(self, node: Node, channel: str, payload: bytes) -> None:
        if channel == "telemetry":
            self.core.on_telemetry(node.id, payload, self._now)
        elif channel == "commit":
            self.core.on_commit(node.id, payload, self._now)  # and on to the coordinator
        elif channel == "clock":
            self.core.on_stage(payload, self._now)
        elif channel == "fault":
            self.core.on_fault(payload, self._now)
            return  # only the netsim listens to faults
        for delay, dst, held in self.core.take_released():
            self._hop(None, Node.agent(dst), "radio", self.core.delivery(held, dst), delay)
        if channel != "clock":  # the netsim's alone
            self._fanout(node, channel, payload)


class MemoryTransport:
    """A node's end of a :class:`MemoryNetwork` (implements :class:`~netsim.transport.Transport`)."""

    def __init__(self, net: MemoryNetwork, node: Node, handler: Handler,
                 peer_handler: PeerHandler | None) -> None:
        self.net = net
        self.node = node
        self.mission = net.mission
        self._handler = handler
        self._peer_handler = peer_handler
        self.closed = False

    def send_radio(self, dst: int, payload: bytes) -> None:
        """Send to agent ``dst`` through the netsim (see :class:`~netsim.transport.Transport`)."""
        if self.closed:
            raise TransportError("transport is closed")
        check_radio(self.node, self.mission, dst, payload)
        self.net.call_later(self.net.latency, self.net._radio_at_router, self.node.id,
                            bytes(payload))

    def publish(self, channel: str, payload: bytes) -> None:
        """Publish on a channel of this node's role."""
        if self.closed:
            raise TransportError("transport is closed")
        check_publish(self.node, channel)
        self.net.call_later(self.net.latency, self.net._publish_at_router, self.node, channel,
                            bytes(payload))

    def now(self) -> float:
        """Virtual time."""
        return self.net._now

    def call_later(self, delay: float, fn: Callable[[], None]) -> MemoryTimer:
        """Run ``fn()`` after ``delay`` virtual seconds, unless the transport is closed by then."""
        return self.net.call_later(delay, self._fire, fn)

    def _fire(self, fn: Callable[[], None]) -> None:
        if not self.closed:
            fn()

    def _peer(self, role: str, ident: int, alive: bool) -> None:
        if not self.closed and self._peer_handler is not None:
            self._peer_handler(role, ident, alive)

    def close(self) -> None:
        """Detach from the network (idempotent)."""
        if not self.closed:
            self.net.detach(self.node)
