"""One planning round per algorithm, as message-passing along a segment of the chain.

A round is created by :class:`agent.protocol.AgentProtocol` once it knows, for the
stage, which of its two radio links work (see the protocol's link sensing). The agents
between two broken links form a *segment*; with every link up the segment is the whole
team and the rounds are exactly the paper's algorithms. A round is fed the stage's
planning messages and answers with :class:`Send` and finally one :class:`Decide`; it
never touches a socket or a clock.

Segments (faults). Across a link that is down for the stage:

* the vehicle on the right (the segment's *head*) flies its contingency: its candidate
  set is that one path;
* the vehicle on the left (the segment's *tail*) plans constrained to the right
  vehicle's last known contingency (Algorithm 4.3 against a fixed path). If it knows no
  contingency of that neighbour it flies its own.

So every pair across a broken link is (plan feasible with contingency) or (contingency,
contingency), and contingencies of a once-feasible team are mutually feasible.

Message counts per stage and segment of ``m`` agents when nothing fails:

``optimal`` (Algorithm 3.3) and ``best-paths`` (Algorithm 6.1)
    ``m - 1`` :class:`ChainForward` (head → tail) carrying the sender's candidate geometry
    and ``mu``, then ``m - 1`` :class:`ChainBackward` carrying the choice: ``2 (m - 1)``.
``best-leader`` (Algorithm 5.1)
    All waves batched into two sweeps that run at once: rightwards from the first agent
    (``m - 1`` :class:`LeaderSweep`; agent ``v`` extends every wave led from its left and
    adds its own) and leftwards from the last (``m - 1``; waves led from its right). A
    wave's right and left halves are independent (each vehicle is constrained by its
    neighbour on the leader's side only), so when the sweeps reach the ends the last agent
    holds every wave's right-hand sum and the first agent every left-hand one. These are
    relayed across the segment (``2 (m - 1)`` :class:`LeaderSums`) and every agent picks
    the same best leader from the same two vectors: ``4 (m - 1)`` messages, but the
    decision is ``2 (m - 1)`` hops from the start, as for the chain DP (it was ``3 (m - 1)``
    when the sweeps ran one after the other and a decision followed them).

If a heuristic finds no feasible plan the segment falls back to ``optimal`` (as the
centralised planner does): for best paths the agent that notices relays a
:class:`Restart` back to the segment's first agent, which starts attempt 1; for best
leader every agent sees the empty totals itself and the first one starts.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from netsim.messages import ChainBackward, ChainForward, LeaderSums, LeaderSweep, Message
from planners import CandidateSet
from planners.best_paths import reduced_step
from planners.chain_dp import forward_step
from planners.myopic import best_choice

from .world import AgentWorld

__all__ = ["Send", "Decide", "Fallback", "Segment", "RoundContext", "ChainRound", "BestPathsRound", "LeaderRound",
           "make_round", "relays_after_deciding"]


@dataclass(frozen=True, eq=False)
class Send:
    """Output: send ``message`` to agent ``recipient`` over the radio."""

    recipient: int
    message: Message


@dataclass(frozen=True, eq=False)
class Decide:
    """Output: the plan this agent commits to for the stage, positions (L, D)."""

    plan: np.ndarray
    detail: str


@dataclass(frozen=True)
class Fallback:
    """Output: the heuristic found no feasible plan here; the segment must fall back to optimal.

    ``relay``: whether the agents upstream must be told (a :class:`Restart` towards the
    segment's first agent); False when every agent of the segment finds out by itself.
    """

    relay: bool = True


@dataclass(frozen=True, eq=False)
class Segment:
    """This agent's place in its segment for the stage.

    Attributes
    ----------
    first, last : bool
        No reachable neighbour on the left / right this stage.
    fixed : ndarray (L, D) or None
        Fly exactly this path (the head of a segment: its contingency).
    right_path : ndarray (L, D) or None
        A fixed path of the unreachable right neighbour to stay feasible with.
    """

    first: bool
    last: bool
    fixed: np.ndarray | None = None
    right_path: np.ndarray | None = None

    @property
    def extra(self) -> list | None:
        return None if self.right_path is None else [(self.right_path, "right")]


@dataclass
class RoundContext:
    """What a round knows: who it is, where it is, and how to address messages."""

    index: int
    n_agents: int
    stage: int
    position: np.ndarray
    world: AgentWorld
    mission: str
    segment: Segment
    attempt: int = 0
    seq: Iterator[int] = field(default_factory=itertools.count)

    def header(self, recipient: int) -> dict:
        """Envelope fields of a new message to ``recipient`` (takes the next sequence number)."""
        return {
            "mission": self.mission, "sender": self.index, "recipient": recipient,
            "stage": self.stage, "seq": next(self.seq),
        }

    def origin(self) -> np.ndarray:
        return np.asarray(self.position, dtype=np.float64).reshape(-1)


Outputs = list[Send | Decide | Fallback]


def _backward_to_left(ctx: RoundContext, choice: int) -> Send:
    """The backward pass of the chain protocols: ``choice`` for the left neighbour."""
    return Send(ctx.index - 1, ChainBackward(**ctx.header(ctx.index - 1), choice=choice, attempt=ctx.attempt))


def _mask_right(ctx: RoundContext, own: CandidateSet, values: np.ndarray) -> np.ndarray:
    """``values`` with candidates infeasible with the segment's fixed right path set to -inf."""
    if ctx.segment.right_path is None:
        return values
    ok = ctx.world.feasible_with(own, ctx.segment.right_path, "right")
    return np.where(ok, values, -np.inf)


class ChainRound:
    """Algorithm 3.3 along the segment: forward ``mu``, backward the choice."""

    name = "optimal"

    def __init__(self, ctx: RoundContext) -> None:
        self.ctx = ctx
        seg = ctx.segment
        w = ctx.world
        self.own = w.fixed(ctx.stage, ctx.position, seg.fixed) if seg.fixed is not None else w.candidates(ctx.stage, ctx.position)
        self.arg: np.ndarray | None = None

    def start(self) -> Outputs:
        c = self.ctx
        if not c.segment.first:
            return []
        mu = self.own.returns.astype(np.float64, copy=True)
        if c.segment.last:
            return self._finish_last(mu, None)
        return [self._forward(mu)]

    def _forward(self, mu: np.ndarray) -> Send:
        c = self.ctx
        desc = c.world.describe(c.position, self.own)
        return Send(c.index + 1, ChainForward(**c.header(c.index + 1), values=mu, attempt=c.attempt, **desc))

    def _finish_last(self, mu: np.ndarray, arg: np.ndarray | None) -> Outputs:
        c = self.ctx
        mu = _mask_right(c, self.own, mu)
        j = int(np.argmax(mu)) if mu.shape[0] else -1
        if j < 0 or mu[j] == -np.inf:
            return []  # nothing feasible: the deadline flies the contingency
        out: Outputs = [Decide(c.world.plan_of(self.own, j), f"{self.name}: candidate {j}")]
        if arg is not None:
            out.append(_backward_to_left(c, int(arg[j])))
        return out

    def receive(self, msg: Message) -> Outputs:
        c = self.ctx
        if isinstance(msg, ChainForward) and msg.sender == c.index - 1 and not c.segment.first:
            if msg.origin is None:
                return []
            link = c.world.link_from(msg.origin, msg.samples, c.position, self.own)
            if link.n_pred != msg.values.shape[0]:
                raise ValueError("chain_forward: values do not match the described candidates")
            mu, arg = forward_step(msg.values, self.own.returns, link)
            self.arg = arg
            if c.segment.last:
                return self._finish_last(mu, arg)
            return [self._forward(mu)]
        if isinstance(msg, ChainBackward) and msg.sender == c.index + 1 and not c.segment.last:
            choice = msg.choice
            if not 0 <= choice < self.own.size:
                raise ValueError(f"chain_backward: choice {choice} outside 0..{self.own.size - 1}")
            out: Outputs = [Decide(c.world.plan_of(self.own, choice), f"{self.name}: candidate {choice}")]
            if not c.segment.first and self.arg is not None:
                out.append(_backward_to_left(c, int(self.arg[choice])))
            return out
        return []


class BestPathsRound:
    """Algorithm 6.1 along the segment: forward the reduced set and ``mu``, backward the choice."""

    name = "best-paths"

    def __init__(self, ctx: RoundContext) -> None:
        self.ctx = ctx
        self.kept: np.ndarray | None = None  # (E, L, D) this agent's kept paths
        self.arg: np.ndarray | None = None

    def _fixed_set(self) -> tuple[np.ndarray, float]:
        c = self.ctx
        path = np.asarray(c.segment.fixed, dtype=np.float64)
        return path[None], c.world.path_value(c.stage, c.position, path)

    def start(self) -> Outputs:
        c = self.ctx
        if not c.segment.first:
            return []
        if c.segment.fixed is not None:
            self.kept, value = self._fixed_set()
            mu = np.array([value])
        else:
            best = c.world.myopic(c.stage, c.position, extra=c.segment.extra)
            keep = np.flatnonzero(best.values[0] > -np.inf)
            self.kept = c.world.to_paths(best.paths[0, keep])
            mu = best.values[0, keep]
        return self._next(mu)

    def _next(self, mu: np.ndarray) -> Outputs:
        c = self.ctx
        if mu.shape[0] == 0:
            return [Fallback()]
        assert self.kept is not None
        if c.segment.last:
            j = int(np.argmax(mu))
            out: Outputs = [Decide(self.kept[j], f"{self.name}: kept path {j}")]
            if self.arg is not None:
                out.append(_backward_to_left(c, int(self.arg[j])))
            return out
        samples = c.world.pack(self.kept)
        msg = ChainForward(**c.header(c.index + 1), origin=c.origin(), samples=samples, values=mu, attempt=c.attempt)
        return [Send(c.index + 1, msg)]

    def receive(self, msg: Message) -> Outputs:
        c = self.ctx
        if isinstance(msg, ChainForward) and msg.sender == c.index - 1 and not c.segment.first:
            if msg.origin is None or msg.samples is None:
                return []
            if c.segment.fixed is not None:
                path, value = self._fixed_set()
                own = c.world.fixed(c.stage, c.position, path[0])
                link = c.world.link_from(msg.origin, msg.samples, c.position, own)
                ok = np.zeros(msg.values.shape[0], dtype=bool)
                ok[link.predecessors(0)] = True
                constrained = np.where(ok, value, -np.inf)[:, None]
                cols, mu, arg = reduced_step(msg.values, constrained)
                self.kept = path[cols]
            else:
                best = c.world.constrained(c.stage, c.position, msg.origin, msg.samples, "left", extra=c.segment.extra)
                if best.values.shape[0] != msg.values.shape[0]:
                    raise ValueError("chain_forward: values do not match the kept paths")
                cols, mu, arg = reduced_step(msg.values, best.values)
                self.kept = c.world.to_paths(best.paths[arg, cols])
            self.arg = arg
            return self._next(mu)
        if isinstance(msg, ChainBackward) and msg.sender == c.index + 1 and self.kept is not None and not c.segment.last:
            j = msg.choice
            if not 0 <= j < len(self.kept):
                raise ValueError(f"chain_backward: choice {j} outside the kept set")
            out: Outputs = [Decide(self.kept[j], f"{self.name}: kept path {j}")]
            if not c.segment.first and self.arg is not None:
                out.append(_backward_to_left(c, int(self.arg[j])))
            return out
        return []


class LeaderRound:
    """Algorithm 5.1 with all the segment's waves batched into two concurrent sweeps (see
    module docs), then the completed sums relayed both ways; every agent decides alone."""

    name = "best-leader"

    def __init__(self, ctx: RoundContext) -> None:
        self.ctx = ctx
        self.n = ctx.n_agents
        self.paths: dict[int, np.ndarray] = {}  # wave leader -> this agent's path in it (L,) lateral
        self.rets: dict[int, float] = {}
        # Per leader (N,): the sum over the leader and the vehicles to its right (from the
        # rightward sweep), and over the vehicles to its left (leftward sweep); -inf: dead.
        self.right: np.ndarray | None = None
        self.left: np.ndarray | None = None
        self.decided = False
        self._held: Outputs = []  # a sums relay waiting for our decision (_relay_and_decide)
        seg = ctx.segment
        if seg.fixed is not None:
            fixed = np.asarray(seg.fixed, dtype=np.float64)
            self.own_alive = True
            self.paths[ctx.index] = ctx.world.pack(fixed[None])[0]
            self.rets[ctx.index] = ctx.world.path_value(ctx.stage, ctx.position, fixed)
        else:
            own = ctx.world.myopic(ctx.stage, ctx.position, extra=seg.extra)
            col = int(best_choice(own)[0])
            self.own_alive = col >= 0
            if self.own_alive:
                self.paths[ctx.index] = own.paths[0, col]
                self.rets[ctx.index] = float(own.values[0, col])

    def _sweep(self, direction: int, leaders: list[int], sums: list[float]) -> Send:
        c = self.ctx
        dst = c.index + direction
        if leaders:
            paths = c.world.pack(c.world.to_paths(np.stack([np.asarray(self.paths[m]) for m in leaders])))
        else:
            paths = c.world.pack(c.world.to_paths(np.zeros((0,) + c.world.path_shape)))
        msg = LeaderSweep(
            **c.header(dst), direction=direction, origin=c.origin(),
            leaders=np.asarray(leaders, dtype=np.int64), paths=paths,
            sums=np.asarray(sums, dtype=np.float64), attempt=c.attempt,
        )
        return Send(dst, msg)

    def _sums(self, direction: int, sums: np.ndarray) -> Send:
        c = self.ctx
        dst = c.index + direction
        return Send(dst, LeaderSums(**c.header(dst), direction=direction, sums=sums, attempt=c.attempt))

    def _own(self, left_side: bool) -> tuple[list[int], list[float]]:
        """This agent's own wave as a sweep starts it: the leader's return is counted in the
        right-hand sum (``0.0 + R``, the centralised accumulation order), so the left-hand sum
        starts at 0."""
        if not self.own_alive:
            return [], []
        start = 0.0 if left_side else 0.0 + self.rets[self.ctx.index]
        return [self.ctx.index], [start]

    @staticmethod
    def _vector(n: int, leaders: list[int], sums: list[float]) -> np.ndarray:
        out = np.full(n, -np.inf)
        out[leaders] = sums
        return out

    def start(self) -> Outputs:
        c = self.ctx
        seg = c.segment
        out: Outputs = []
        if seg.first and seg.last:
            self.right = self._vector(self.n, *self._own(False))
            self.left = self._vector(self.n, *self._own(True))
            return self._maybe_decide()
        if seg.first:
            out.append(self._sweep(+1, *self._own(False)))
        if seg.last:
            out.append(self._sweep(-1, *self._own(True)))
        return out

    def _extend(self, msg: LeaderSweep, side: str) -> tuple[list[int], list[float]]:
        """Extend the message's waves by this agent's constrained best paths."""
        c = self.ctx
        leaders, sums = [], []
        if not msg.leaders.shape[0]:
            return leaders, sums
        if c.segment.fixed is not None:
            fixed = np.asarray(c.segment.fixed, dtype=np.float64)
            own = c.world.fixed(c.stage, c.position, fixed)
            for b, m in enumerate(msg.leaders.tolist()):
                nb = c.world.to_paths(msg.paths[b : b + 1])[0]
                ok = bool(c.world.feasible_with(own, nb, side)[0])  # type: ignore[arg-type]
                if not ok:
                    continue
                self.paths[m] = c.world.pack(fixed[None])[0]
                self.rets[m] = float(own.returns[0])
                leaders.append(m)
                sums.append(float(msg.sums[b]) + self.rets[m])
            return leaders, sums
        best = c.world.constrained(c.stage, c.position, msg.origin, msg.paths, side, extra=c.segment.extra)  # type: ignore[arg-type]
        if best.values.shape[0] != msg.leaders.shape[0]:
            raise ValueError("leader_sweep: paths do not match leaders")
        cols = best_choice(best)
        for b, m in enumerate(msg.leaders.tolist()):
            col = int(cols[b])
            if col < 0:
                continue  # the wave dies here
            self.paths[m] = best.paths[b, col]
            self.rets[m] = float(best.values[b, col])
            leaders.append(m)
            sums.append(float(msg.sums[b]) + self.rets[m])
        return leaders, sums

    def receive(self, msg: Message) -> Outputs:
        c = self.ctx
        seg = c.segment
        if isinstance(msg, LeaderSweep) and msg.direction == +1 and msg.sender == c.index - 1 and not seg.first:
            leaders, sums = self._extend(msg, "left")
            own_l, own_s = self._own(False)
            leaders, sums = leaders + own_l, sums + own_s
            if not seg.last:
                return [self._sweep(+1, leaders, sums)]
            # Last of the segment: the right-hand sums are complete; relay them leftwards.
            self.right = self._vector(self.n, leaders, sums)
            return self._relay_and_decide([self._sums(-1, self.right)], -1)
        if isinstance(msg, LeaderSweep) and msg.direction == -1 and msg.sender == c.index + 1 and not seg.last:
            leaders, sums = self._extend(msg, "right")
            own_l, own_s = self._own(True)
            leaders, sums = leaders + own_l, sums + own_s
            if not seg.first:
                return [self._sweep(-1, leaders, sums)]
            self.left = self._vector(self.n, leaders, sums)
            return self._relay_and_decide([self._sums(+1, self.left)], +1)
        if isinstance(msg, LeaderSums) and self.right is None and msg.direction == -1 \
                and msg.sender == c.index + 1 and not seg.last:
            self.right = self._checked(msg)
            return self._relay_and_decide([] if seg.first else [self._sums(-1, self.right)], -1)
        if isinstance(msg, LeaderSums) and self.left is None and msg.direction == +1 \
                and msg.sender == c.index - 1 and not seg.first:
            self.left = self._checked(msg)
            return self._relay_and_decide([] if seg.last else [self._sums(+1, self.left)], +1)
        return []

    def _relay_and_decide(self, relay: Outputs, direction: int) -> Outputs:
        """Relay a completed sums vector on (``direction``) and decide if both are known. Where
        :func:`relays_after_deciding` says so, the relay waits for the decision: then it
        acknowledges the neighbour's sums it was decided with (no Ack needed), and leftwards
        it carries our next contingency (no ContingencyUpdate needed)."""
        decided = self._maybe_decide()
        held, self._held = self._held, []
        if relay and relays_after_deciding(self.ctx.index, self.n, direction):
            if not decided and not self.decided:  # the other vector is late: relay once decided
                self._held = held + relay
                return []
            return decided + relay + held
        return relay + decided + held

    def _checked(self, msg: LeaderSums) -> np.ndarray:
        if msg.sums.shape != (self.n,):
            raise ValueError("leader_sums: sums must have one entry per agent")
        return np.asarray(msg.sums, dtype=np.float64)

    def _maybe_decide(self) -> Outputs:
        """Once both sums are known: the best leader (the smallest index among equals)."""
        if self.decided or self.right is None or self.left is None:
            return []
        self.decided = True
        alive = (self.left > -np.inf) & (self.right > -np.inf)
        totals = np.full(self.n, -np.inf)
        totals[alive] = self.left[alive] + self.right[alive]  # left + right, as centralised
        m = int(np.argmax(totals))
        if totals[m] == -np.inf:
            # Every agent of the segment sees the same sums: each falls back on its own,
            # and the first one starts the optimum (no Restart needs relaying).
            return [Fallback(relay=False)]
        c = self.ctx
        if m not in self.paths:
            return []  # cannot happen with consistent sums: the deadline flies the contingency
        p = c.world.to_paths(np.asarray(self.paths[m])[None])[0]
        return [Decide(p, f"{self.name}: leader {m}")]


def relays_after_deciding(index: int, n_agents: int, direction: int) -> bool:
    """Whether best leader's agent ``index`` relays the sums going ``direction`` (-1 left,
    +1 right) only once it has decided. Left of the chain's middle the right-hand sums
    (relayed leftwards) arrive after the left-hand ones, right of it the left-hand sums
    (relayed rightwards) after the right-hand ones: waiting for the decision costs nothing
    when nothing fails. Fixed by position, so both ends of a link know it."""
    if direction < 0:
        return 2 * index < n_agents - 1
    return 2 * index > n_agents - 1


def make_round(algorithm: str, ctx: RoundContext):
    """The round object for ``algorithm`` (``attempt`` 1 is always the optimal fallback)."""
    if ctx.attempt > 0 or algorithm == "optimal":
        return ChainRound(ctx)
    if algorithm == "best-paths":
        return BestPathsRound(ctx)
    if algorithm == "best-leader":
        return LeaderRound(ctx)
    raise ValueError(f"unknown algorithm {algorithm!r}")
