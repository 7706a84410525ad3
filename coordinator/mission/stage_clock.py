"""The stage clock: the coordinator's side of a mission, bound to any transport.

It starts each stage (:class:`StagePositions` to the netsim — where every UAV starts it —
then :class:`StageStart` with the stage's budget to the agents), collects every
agent's :class:`Commit`, and records the true trajectory: an agent's UAV moves to row 0
of what it committed; an agent that committed nothing by the coordinator's deadline
(crashed, or cut off) is flown on its contingency by its autopilot, by the world adapter's
rule (:meth:`scenario.world.TeamWorld.roll`) that the agent itself follows.

Timing: as fast as possible (the next stage starts when the stage before has ended) or
every ``period_s`` seconds. A stage ends once every agent has committed or is known gone, and
at the latest ``budget_s + grace_s`` after it started. An agent is known gone when its Zenoh
liveliness token (``alive/agent/<i>``; the in-memory network's equivalent) has gone while the
netsim's is there: a crashed process commits nothing, and its neighbours see the same token
go, so waiting out the deadline for it would change nothing but the time lost. An agent whose
part a disconnect fault took off the network is not counted gone until its token has come back
and gone again: it is expected back, and a stage waits for it as for any late commit.
"""

from __future__ import annotations

import json
import secrets
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from netsim.errors import MessageError
from netsim.messages import (
    COORDINATOR,
    MAX_SEQ,
    Commit,
    FaultCommand,
    Hello,
    Keyring,
    Rejoin,
    Shutdown,
    StagePositions,
    StageStart,
    decode,
    encode,
    peek_header,
)
from netsim.transport import Timer, Transport
from scenario.world import TeamWorld

__all__ = ["StageRecord", "StageClock"]


@dataclass
class StageRecord:
    """What happened in one stage.

    Attributes
    ----------
    stage : int
    started_at, finished_at : float
        Transport time (seconds) of the StageStart and of the stage's end.
    last_commit_at : float or None
        Time of the last commit received for this stage.
    plans : dict of int to ndarray (L, D)
        Committed plan per agent (including contingencies the coordinator assumed).
    contingency : dict of int to bool
        Whether each agent flew its contingency (reported by the agent, or assumed).
    missing : list of int
        Agents whose commit never arrived.
    detail : dict of int to str
    links : dict of int to (int, int)
        Each committing agent's view of its (left, right) link: -1 none, 0 down, 1 up.
    attempt : dict of int to int
        1 where the agent's segment fell back to the exact optimum.
    events : list of str
        What the coordinator did before the stage (crashes, restarts, rejoins).
    gone : list of int
        Missing agents known gone (their liveliness token away) when the stage ended; the
        stage did not wait out its deadline for them.
    """

    stage: int
    started_at: float
    finished_at: float | None = None
    last_commit_at: float | None = None
    plans: dict[int, np.ndarray] = field(default_factory=dict)
    contingency: dict[int, bool] = field(default_factory=dict)
    missing: list[int] = field(default_factory=list)
    detail: dict[int, str] = field(default_factory=dict)
    links: dict[int, tuple[int, int]] = field(default_factory=dict)
    attempt: dict[int, int] = field(default_factory=dict)
    events: list[str] = field(default_factory=list)
    gone: list[int] = field(default_factory=list)


class StageClock:
    """Coordinator state machine for ``stages`` stages of the world's team.

    Parameters
    ----------
    mission : str
    stages : int
    world : TeamWorld
        The scenario's world adapter: start positions and the autopilot's contingency rule.
    budget_s : float
        Each stage's deadline for the agents, seconds from its start.
    grace_s : float
        Extra time the coordinator waits for late commits.
    period_s : float, optional
        Fixed stage period (wall or virtual clock); default: as fast as possible.
    key : bytes, optional
        Mission HMAC key.
    on_stage : callable, optional
        Called with each finished :class:`StageRecord` (progress bars).
    algorithm : str
        The protocol every agent runs (sent in each StageStart).
    before_stage : callable, optional
        ``before_stage(k)`` runs just before stage ``k`` starts (crash and restart faults)
        and returns descriptions of what it did, for the report.
    on_fault : callable, optional
        ``on_fault(action, argument)`` for each live fault command published to the netsim
        (signed with the mission key): the crashes among them are the coordinator's.

    A Hello from an agent once the mission has started (a restarted process) is
    answered, just before the next stage, by a :class:`Rejoin` with its UAV's position
    and contingency, so it plans again from that stage.

    Bind it to a transport whose peer handler is :meth:`peer`, so that a stage ends as soon as
    the agents that did not commit are known gone (see the module docstring).
    """

    def __init__(
        self,
        *,
        mission: str,
        stages: int,
        world: TeamWorld,
        budget_s: float,
        grace_s: float = 0.0,
        period_s: float | None = None,
        keys: Keyring | None = None,
        on_stage: Callable[[StageRecord], None] | None = None,
        algorithm: str = "optimal",
        before_stage: Callable[[int], list[str]] | None = None,
        on_fault: Callable[[str, str], None] | None = None,
    ) -> None:
        self.mission = mission
        self.algorithm = algorithm
        self.world = world
        self.n = world.n_vehicles
        self.stages = stages
        self.budget_s = budget_s
        self.grace_s = grace_s
        self.period_s = period_s
        self.keys = keys
        #: Names this mission's run to the netsim (the ``seq`` of its stage positions): a netsim
        #: serving mission after mission tells a new mission's stage 0 from a replayed one.
        self.incarnation = secrets.randbelow(MAX_SEQ)
        # The agents verify our stage channel with the control key, the netsim our clock
        # with the coordinator's key.
        self._control = None if keys is None else keys.control_key()
        self._clock = None if keys is None else keys.coordinator_key()
        self.on_stage = on_stage
        self.trajectory: list[np.ndarray] = [np.array(world.starts, dtype=np.float64)]
        dim = self.trajectory[0].shape[1]
        # The autopilot's contingency per agent, before any plan.
        self.contingency = [world.contingency(n) for n in range(self.n)]
        self.records: list[StageRecord] = []
        self.hellos: dict[int, int] = {}
        self.rejected: Counter[str] = Counter()
        #: Agents whose liveliness token the transport has reported (see :meth:`peer`).
        self.up: set[int] = set()
        self.transport: Transport | None = None
        self.done = False
        self.current: StageRecord | None = None
        self._timer: Timer | None = None
        self._dim = dim
        self.before_stage = before_stage
        self.on_fault = on_fault
        self.started = False
        self.pending_rejoin: dict[int, int] = {}  # agent -> pid of the process to rejoin
        self._synced_pids: set[tuple[int, int]] = set()
        self._rejoin_sent: set[int] = set()  # agents sent a Rejoin that no commit has followed yet
        # Latest cumulative refusal counts each agent reported (with its commits).
        self.agent_rejected: dict[int, dict[str, int]] = {}
        self.awaiting: set[int] = set()
        self.await_timeout_s = 60.0
        self._await_timer: Timer | None = None
        self._prepared: int | None = None
        self._events: list[str] = []
        self.gone: set[int] = set()  # agents whose liveliness token went and has not come back
        self.expected: set[int] = set()  # agents off the network for a while: not gone until back
        self.netsim_up = False

    def bind(self, transport: Transport) -> None:
        """Attach the transport (built with :meth:`handle` as its handler)."""
        self.transport = transport

    # -- control -----------------------------------------------------------------------

    def start(self) -> None:
        """Begin stage 0 now."""
        self._begin(0)

    def shutdown(self, reason: str = "mission complete") -> None:
        """Tell every agent to stop."""
        assert self.transport is not None
        self.transport.publish("stage", encode(Shutdown(mission=self.mission, sender=COORDINATOR, reason=reason), self._control))
        self.done = True

    def await_hello(self, agent: int) -> None:
        """Hold the next stage until ``agent`` (a restarted process) has said Hello."""
        self.awaiting.add(agent)

    def expect_back(self, agents: Iterable[int]) -> None:
        """``agents`` are off the network for a while (a disconnect fault): until each one's
        liveliness token has come back, its absence does not end a stage."""
        self.expected.update(agents)

    def known_gone(self) -> set[int]:
        """Agents known gone: their token went while the netsim's is there, and they are not
        expected back."""
        return self.gone - self.expected if self.netsim_up else set()

    def _begin(self, k: int) -> None:
        assert self.transport is not None
        self.started = True
        if self._prepared != k:
            self._prepared = k
            self._events = self.before_stage(k) if self.before_stage is not None else []
        if self.awaiting:
            if self._await_timer is None:
                self._await_timer = self.transport.call_later(self.await_timeout_s, lambda: self._give_up(k))
            return
        if self._await_timer is not None:
            self._await_timer.cancel()
            self._await_timer = None
        events, self._events = self._events, []
        for n, pid in sorted(self.pending_rejoin.items()):
            self._synced_pids.add((n, pid))
            self._rejoin_sent.add(n)
            rejoin = Rejoin(mission=self.mission, sender=COORDINATOR, recipient=n, stage=k,
                            position=self.trajectory[-1][n], contingency=self.contingency[n])
            self.transport.publish("stage", encode(rejoin, self._control))
            events.append(f"agent {n} rejoined")
        self.pending_rejoin.clear()
        now = self.transport.now()
        self.current = StageRecord(k, now, events=list(events))
        # The netsim's clock first: where every UAV starts the stage (agents are not told).
        where = StagePositions(mission=self.mission, sender=COORDINATOR, stage=k, seq=self.incarnation,
                               positions=self.trajectory[-1])
        self.transport.publish("clock", encode(where, self._clock))
        msg = StageStart(mission=self.mission, sender=COORDINATOR, stage=k, deadline_s=self.budget_s,
                         algorithm=self.algorithm, final=k + 1 >= self.stages)
        self.transport.publish("stage", encode(msg, self._control))
        self._timer = self.transport.call_later(self.budget_s + self.grace_s, lambda: self._deadline(k))
        if self.known_gone():
            # Nobody may be left to commit: look again once this call has returned.
            self.transport.call_later(0.0, lambda: self._settle(k))

    def _give_up(self, k: int) -> None:
        self._await_timer = None
        if self.awaiting and self.current is None and self._prepared == k:
            self._events += [f"agent {n} did not come back within {self.await_timeout_s:.0f} s" for n in sorted(self.awaiting)]
            self.awaiting.clear()
            self._begin(k)

    def _deadline(self, k: int) -> None:
        if self.current is not None and self.current.stage == k and self.current.finished_at is None:
            self._finish()

    def _settle(self, k: int | None = None) -> None:
        """End the current stage (``k`` if given) if every agent has committed or is known gone."""
        rec = self.current
        if rec is None or rec.finished_at is not None or (k is not None and rec.stage != k):
            return
        if len(rec.plans) == self.n or all(n in rec.plans for n in set(range(self.n)) - self.known_gone()):
            self._finish()

    def _finish(self) -> None:
        assert self.transport is not None and self.current is not None
        rec = self.current
        rec.finished_at = self.transport.now()
        if self._timer is not None:
            self._timer.cancel()
        nxt = np.empty((self.n, self._dim))
        gone = self.known_gone()
        # A Rejoin that no commit followed may have been lost: the next unsynced Hello asks again.
        self._rejoin_sent &= set(rec.plans)
        for n in range(self.n):
            if n not in rec.plans:
                rec.missing.append(n)
                rec.plans[n] = self.contingency[n]
                rec.contingency[n] = True
                rec.detail[n] = "no commit: autopilot flew the contingency"
                if n in gone:
                    rec.gone.append(n)
            plan = rec.plans[n]
            nxt[n] = plan[0]
            self.contingency[n] = self.world.roll(plan, 1)
        self.trajectory.append(nxt)
        self.records.append(rec)
        self.current = None
        if self.on_stage is not None:
            self.on_stage(rec)
        k = rec.stage + 1
        if k >= self.stages:
            self.shutdown()
            return
        if self.period_s is None:
            self._begin(k)
        else:
            delay = max(0.0, rec.started_at + self.period_s - self.transport.now())
            self.transport.call_later(delay, lambda: self._begin(k))

    # -- inbound -----------------------------------------------------------------------

    def peer(self, role: str, ident: int, alive: bool) -> None:
        """Transport peer handler: the liveliness of the agents and of the netsim."""
        if role == "netsim" and ident == 0:
            self.netsim_up = alive
        elif role == "agent" and 0 <= ident < self.n:
            if alive:
                self.up.add(ident)
                self.gone.discard(ident)
                self.expected.discard(ident)
            else:
                self.up.discard(ident)
                self.gone.add(ident)
        else:
            return
        self._settle()

    def handle(self, channel: str, payload: bytes) -> None:
        """Transport handler."""
        try:
            msg = decode(payload, self._key_of(channel, payload))
        except MessageError as exc:
            self.rejected[exc.reason or "malformed"] += 1
            return
        if channel == "fault" and isinstance(msg, FaultCommand) and msg.mission == self.mission:
            # A live command to the netsim (``coopsearch fault``): crashes are ours to carry out.
            if self.on_fault is not None:
                self.on_fault(msg.action, msg.argument)
            return
        if msg.mission != self.mission or not 0 <= msg.sender < self.n:
            self.rejected["sender"] += 1
            return
        if channel == "hello" and isinstance(msg, Hello):
            # A process says Hello more than once (on start, and when it sees us): rejoin
            # each process once; the ones that started with the mission need none.
            if not self.started:
                self._synced_pids.add((msg.sender, msg.pid))
            elif (msg.sender, msg.pid) not in self._synced_pids or (not msg.synced and msg.sender not in self._rejoin_sent):
                # A new process, or one that lost its state (cut off) and has no Rejoin on its way.
                self.pending_rejoin[msg.sender] = msg.pid
            self.hellos[msg.sender] = msg.pid
            if msg.sender in self.awaiting:
                self.awaiting.discard(msg.sender)
                if not self.awaiting and self.current is None and self._prepared is not None and not self.done:
                    self._begin(self._prepared)
        elif channel == "commit" and isinstance(msg, Commit):
            self._on_commit(msg)
        else:
            self.rejected["kind"] += 1

    def _key_of(self, channel: str, payload: bytes) -> bytes | None:
        """What ``payload`` must verify under: a live fault command the coordinator's key, an
        agent's commit or hello that agent's own key."""
        if self.keys is None:
            return None
        if channel == "fault":
            return self._clock
        sender = peek_header(payload).sender
        key = self.keys.sender_key(sender) if 0 <= sender < self.n else None
        if key is None:
            raise MessageError(f"no key of sender {sender}", "sender")
        return key

    def _on_commit(self, msg: Commit) -> None:
        rec = self.current
        if rec is None or msg.stage != rec.stage:
            self.rejected["late_commit"] += 1
            return
        if msg.sender in rec.plans:
            self.rejected["duplicate_commit"] += 1
            return
        if msg.plan.shape[1] != self._dim or msg.plan.shape[0] < 1:
            self.rejected["bad_plan"] += 1
            return
        assert self.transport is not None
        rec.plans[msg.sender] = msg.plan
        self._rejoin_sent.discard(msg.sender)
        self.expected.discard(msg.sender)  # back on the network
        rec.contingency[msg.sender] = msg.contingency
        rec.detail[msg.sender] = msg.detail
        rec.links[msg.sender] = (msg.left_link, msg.right_link)
        if msg.rejected:
            try:
                counts = json.loads(msg.rejected)
            except ValueError:
                counts = None
            if isinstance(counts, dict) and all(isinstance(v, int) for v in counts.values()):
                self.agent_rejected[msg.sender] = counts
        rec.attempt[msg.sender] = msg.attempt
        rec.last_commit_at = self.transport.now()
        self._settle()
