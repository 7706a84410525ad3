"""The chain rounds: optimal (Algorithm 3.3) and best paths (Algorithm 6.1) along a segment.

Both pass forward along the segment, head to tail, what the sender's choices are worth,
and backward, tail to head, the choice. Per stage and segment of ``m`` agents, when
nothing fails: ``m - 1`` :class:`~netsim.messages.ChainForward` (head → tail) carrying the
sender's candidate geometry (optimal: its candidate set; best paths: its reduced set) and
``mu``, then ``m - 1`` :class:`~netsim.messages.ChainBackward` carrying the choice:
``2 (m - 1)``.

Acknowledgements (declared on :class:`ChainRounds`). The backward pass ends on the left,
so the left end of each link commits later and opens the link's beacon handshake. The
forward goes only over a link its sender knows is up, so it acknowledges the right end's
answer to its sender's beacon (whose Ack waits for it); the backward answers, and so
acknowledges, the forward; and its recipient commits on it, so the recipient's next-stage
beacon acknowledges the backward (after the final stage, or where no beacon follows at
once, an Ack does). A fault-free link then carries 4 messages a stage: two beacons, the
forward and the backward (8 if every message had its own Ack). A committed agent's
backward carries the contingency it flies next to its left neighbour.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from netsim.messages import ChainBackward, ChainForward, Message
from planners import CandidateSet
from planners.best_paths import reduced_step
from planners.chain_dp import forward_step

from .rounds import Decide, Fallback, Outputs, Round, RoundContext, Send

__all__ = ["ChainRounds", "ChainRound", "BestPathsRound"]


class ChainRounds(Round):
    """What the chain rounds declare alike (they share their message kinds)."""

    kinds: ClassVar[frozenset[str]] = frozenset({ChainForward.KIND, ChainBackward.KIND})
    answers: ClassVar[dict[str, str]] = {ChainBackward.KIND: ChainForward.KIND}
    confirms_link: ClassVar[dict[str, frozenset[int]]] = {ChainForward.KIND: frozenset({+1})}
    tells_left: ClassVar[frozenset[str]] = frozenset({ChainBackward.KIND})
    commits_recipient: ClassVar[frozenset[str]] = frozenset({ChainBackward.KIND})

    @classmethod
    def beacon_acked_by(cls, index: int, peer: int, n_agents: int, answer: bool) -> tuple[str, ...]:
        """The right neighbour's beacon is acknowledged by our forward to it (the left end
        has nothing else to send it first)."""
        return (ChainForward.KIND,) if peer == index + 1 else ()


def _backward_to_left(ctx: RoundContext, choice: int) -> Send:
    """The backward pass of the chain protocols: ``choice`` for the left neighbour."""
    return Send(ctx.index - 1, ChainBackward(**ctx.header(ctx.index - 1), choice=choice, attempt=ctx.attempt))


def _mask_right(ctx: RoundContext, own: CandidateSet, values: np.ndarray) -> np.ndarray:
    """``values`` with candidates infeasible with the segment's fixed right path set to -inf."""
    if ctx.segment.right_path is None:
        return values
    ok = ctx.world.feasible_with(own, ctx.segment.right_path, "right")
    return np.where(ok, values, -np.inf)


class ChainRound(ChainRounds):
    """Algorithm 3.3 along the segment: forward ``mu``, backward the choice."""

    name: ClassVar[str] = "optimal"

    def __init__(self, ctx: RoundContext) -> None:
        super().__init__(ctx)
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


class BestPathsRound(ChainRounds):
    """Algorithm 6.1 along the segment: forward the reduced set and ``mu``, backward the choice."""

    name: ClassVar[str] = "best-paths"

    @classmethod
    def prepares(cls, index: int) -> bool:
        """Only the chain's first agent: the others start from their neighbour's kept paths."""
        return index == 0

    def __init__(self, ctx: RoundContext) -> None:
        super().__init__(ctx)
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
