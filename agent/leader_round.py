"""The best-leader round (Algorithm 5.1) along a segment, its waves batched into two sweeps.

All waves run in two sweeps at once: rightwards from the first agent (``m - 1``
:class:`~netsim.messages.LeaderSweep` in a segment of ``m`` agents; agent ``v`` extends
every wave led from its left and adds its own) and leftwards from the last (``m - 1``; waves
led from its right). A wave's right and left halves are independent (each vehicle is
constrained by its neighbour on the leader's side only), so when the sweeps reach the ends
the last agent holds every wave's right-hand sum and the first agent every left-hand one.
These are relayed across the segment (``2 (m - 1)`` :class:`~netsim.messages.LeaderSums`)
and every agent picks the same best leader from the same two vectors: ``4 (m - 1)``
messages, with the decision ``2 (m - 1)`` hops from the start, as for the chain DP.

Acknowledgements (declared on :class:`LeaderRound`). Commits end at both ends of the
chain, so the end of a link further from the chain's middle opens its beacon handshake
(the left one on a tie). A sweep goes only over a link its sender has decided up, so it
acknowledges the answer to its sender's beacon; the sums answer, and so acknowledge, the
sweep that passed their sender on the way to the segment's end. Off the middle, the sums an
agent relays only once it has decided (:func:`relays_after_deciding`) acknowledge the sums
it decided with, and leftwards carry its next contingency instead of a ContingencyUpdate.
The answering end of a link starts planning, and so relays the sweeps, only once it knows
the link; the opener's sweep reaches it no later than the other sweep does, so it can be
the Ack of the answer (:meth:`LeaderRound.beacon_acked_by`), except on the link left of the
middle of an even chain, whose answer is acknowledged at once. A fault-free link then
carries 8 to 11 messages a stage (N = 7: 52 a stage; 14 a link with an Ack for each): two
beacons, two sweeps, two sums and their Acks, and right of the chain's middle a contingency
update and its Ack.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from netsim.messages import LeaderSums, LeaderSweep, Message
from planners.myopic import best_choice

from .rounds import Decide, Fallback, Outputs, Round, RoundContext, Send

__all__ = ["LeaderRound", "relays_after_deciding"]


class LeaderRound(Round):
    """Algorithm 5.1 with all the segment's waves batched into two concurrent sweeps (see
    module docs), then the completed sums relayed both ways; every agent decides alone."""

    name: ClassVar[str] = "best-leader"
    kinds: ClassVar[frozenset[str]] = frozenset({LeaderSweep.KIND, LeaderSums.KIND})
    answers: ClassVar[dict[str, str]] = {LeaderSums.KIND: LeaderSweep.KIND}
    confirms_link: ClassVar[dict[str, frozenset[int]]] = {LeaderSweep.KIND: frozenset({+1, -1})}
    tells_left: ClassVar[frozenset[str]] = frozenset({LeaderSums.KIND})

    @classmethod
    def opener(cls, left: int, n_agents: int) -> int:
        """The end further from the chain's middle (the left one on a tie)."""
        return left + 1 if 2 * left + 2 > n_agents else left

    @classmethod
    def answered_by(cls, msg: Message, index: int, n_agents: int) -> tuple[str, ...]:
        """A sweep is acknowledged by the sums; a neighbour's sums, where agent ``index``
        relays the sums going on only once it has decided, by that relay."""
        if isinstance(msg, LeaderSums) and relays_after_deciding(index, n_agents, -msg.direction) \
                and msg.sender == index - msg.direction:
            return (LeaderSums.KIND,)
        return super().answered_by(msg, index, n_agents)

    @classmethod
    def acknowledged_by(cls, msg: Message, index: int, n_agents: int) -> tuple[str, ...]:
        """Sums acknowledge our sweep; relayed once their sender had decided, with our sums,
        they acknowledge those too."""
        if isinstance(msg, LeaderSums) and relays_after_deciding(msg.sender, n_agents, msg.direction) \
                and msg.sender == index - msg.direction:
            return (LeaderSweep.KIND, LeaderSums.KIND)
        return super().acknowledged_by(msg, index, n_agents)

    @classmethod
    def beacon_acked_by(cls, index: int, peer: int, n_agents: int, answer: bool) -> tuple[str, ...]:
        """The answer to our beacon is acknowledged by our sweep to ``peer`` where that comes
        in time (:meth:`sweep_in_time`)."""
        return (LeaderSweep.KIND,) if answer and cls.sweep_in_time(index, peer, n_agents) else ()

    @staticmethod
    def sweep_in_time(index: int, peer: int, n_agents: int) -> bool:
        """Whether agent ``index``'s sweep to ``peer``, the end that answered its beacon, can
        be the acknowledgement of that answer: ``peer`` starts planning, and so relays the
        sweeps, only once it knows the link, and it needs to no sooner than the other sweep
        reaches it. A sweep from the left end reaches agent ``j`` after ``j`` hops, one from
        the right end after ``N - 1 - j``; on a tie both wait for the later one, which is
        what the stage waits for anyway. Only the link left of the middle of an even chain
        fails this (its right end's leftward sweep comes a hop before our rightward one)."""
        far = n_agents - 1 - peer
        return peer <= far if peer == index + 1 else far <= peer

    def __init__(self, ctx: RoundContext) -> None:
        super().__init__(ctx)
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
        leaders: list[int] = []
        sums: list[float] = []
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
