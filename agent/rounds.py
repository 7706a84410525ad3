"""One planning round per algorithm, as message-passing along the neighbour chain.

A round is created by :class:`agent.protocol.AgentProtocol` at the start of a stage and
fed the stage's radio messages; it answers with :class:`Send` and finally one
:class:`Decide`. It never touches a socket or a clock.

Message counts per stage when nothing fails (``N`` agents):

``optimal`` (Algorithm 3.3) and ``best-paths`` (Algorithm 6.1)
    ``N - 1`` :class:`ChainForward` (1 → N) carrying the sender's candidate geometry and
    ``mu``, then ``N - 1`` :class:`ChainBackward` (N → 1) carrying the choice:
    ``2 (N - 1)``.
``best-leader`` (Algorithm 5.1)
    All ``N`` waves travel batched: a right sweep 1 → N (``N - 1`` messages; agent ``v``
    extends every wave led from its left and adds its own), a left sweep N → 1 carrying
    the completed right-hand sums (``N - 1``), and the decision 1 → N (``N - 1``):
    ``3 (N - 1)``.

If a heuristic finds no feasible plan the team falls back to ``optimal`` (as the
centralised planner does): the agent that notices starts attempt 1, announced with
:class:`Restart` hops back to agent 0 where it starts — ``(n) + 2 (N - 1)`` more messages.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from netsim.messages import ChainBackward, ChainForward, LeaderDecision, LeaderSweep, Message
from planners.best_paths import reduced_step
from planners.chain_dp import forward_step
from planners.myopic import best_choice

from .world import AgentWorld

__all__ = ["Send", "Decide", "Fallback", "RoundContext", "ChainRound", "BestPathsRound", "LeaderRound", "make_round"]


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
    fallback: bool = False


@dataclass(frozen=True)
class Fallback:
    """Output: the heuristic found no feasible plan here; the team must fall back to optimal."""


@dataclass
class RoundContext:
    """What a round knows: who it is, where it is, and how to address messages."""

    index: int
    n_agents: int
    stage: int
    position: np.ndarray
    world: AgentWorld
    mission: str
    attempt: int = 0
    seq: Iterator[int] = field(default_factory=itertools.count)

    def header(self, recipient: int) -> dict:
        """Envelope fields of a new message to ``recipient`` (takes the next sequence number)."""
        return {
            "mission": self.mission, "sender": self.index, "recipient": recipient,
            "stage": self.stage, "seq": next(self.seq),
        }


Outputs = list[Send | Decide | Fallback]


class ChainRound:
    """Algorithm 3.3 along the chain: forward ``mu``, backward the choice."""

    name = "optimal"

    def __init__(self, ctx: RoundContext) -> None:
        self.ctx = ctx
        self.own = ctx.world.candidates(ctx.stage, ctx.position)
        self.arg: np.ndarray | None = None

    def start(self) -> Outputs:
        c = self.ctx
        if c.index > 0:
            return []
        mu = self.own.returns.astype(np.float64, copy=True)
        if c.n_agents == 1:
            return self._finish_last(mu, None)
        return [self._forward(mu)]

    def _forward(self, mu: np.ndarray) -> Send:
        c = self.ctx
        desc = c.world.describe(c.position, self.own)
        msg = ChainForward(**c.header(c.index + 1), values=mu, attempt=c.attempt, **desc)
        return Send(c.index + 1, msg)

    def _finish_last(self, mu: np.ndarray, arg: np.ndarray | None) -> Outputs:
        c = self.ctx
        j = int(np.argmax(mu)) if mu.shape[0] else -1
        if j < 0 or mu[j] == -np.inf:
            return []  # nothing feasible: the deadline will fly the contingency
        out: Outputs = [Decide(c.world.plan_of(c.position, self.own, j), f"{self.name}: choice {j}")]
        if arg is not None:
            out.append(Send(c.index - 1, ChainBackward(**c.header(c.index - 1), choice=int(arg[j]), attempt=c.attempt)))
        return out

    def receive(self, msg: Message) -> Outputs:
        c = self.ctx
        if isinstance(msg, ChainForward) and msg.sender == c.index - 1:
            link = c.world.link_from(msg.origin, msg.samples, c.position, self.own)
            mu, arg = forward_step(msg.values, self.own.returns, link)
            self.arg = arg
            if c.index == c.n_agents - 1:
                return self._finish_last(mu, arg)
            return [self._forward(mu)]
        if isinstance(msg, ChainBackward) and msg.sender == c.index + 1:
            return self._backward(msg.choice, self.arg)
        return []

    def _backward(self, choice: int, arg: np.ndarray | None) -> Outputs:
        c = self.ctx
        if not 0 <= choice < self.own.size:
            return []
        out: Outputs = [Decide(c.world.plan_of(c.position, self.own, choice), f"{self.name}: choice {choice}")]
        if c.index > 0 and arg is not None:
            out.append(Send(c.index - 1, ChainBackward(**c.header(c.index - 1), choice=int(arg[choice]), attempt=c.attempt)))
        return out


class BestPathsRound:
    """Algorithm 6.1 along the chain: forward the reduced set and ``mu``, backward the choice."""

    name = "best-paths"

    def __init__(self, ctx: RoundContext) -> None:
        self.ctx = ctx
        self.kept: np.ndarray | None = None  # (E, L, D) positions of this agent's kept paths
        self.arg: np.ndarray | None = None

    def start(self) -> Outputs:
        c = self.ctx
        if c.index > 0:
            return []
        best = c.world.myopic(c.stage, c.position)
        keep = np.flatnonzero(best.values[0] > -np.inf)
        self.kept = best.paths[0, keep]
        return self._next(best.values[0, keep])

    def _next(self, mu: np.ndarray) -> Outputs:
        c = self.ctx
        if mu.shape[0] == 0:
            return [Fallback()]
        if c.index == c.n_agents - 1:
            j = int(np.argmax(mu))
            out: Outputs = [Decide(self._plan(j), f"{self.name}: endpoint {j}")]
            if self.arg is not None:
                out.append(Send(c.index - 1, ChainBackward(**c.header(c.index - 1), choice=int(self.arg[j]), attempt=c.attempt)))
            return out
        assert self.kept is not None
        samples = np.asarray(self.kept)
        msg = ChainForward(
            **c.header(c.index + 1), origin=np.asarray(c.position, dtype=np.float64).reshape(-1),
            samples=samples, values=mu, attempt=c.attempt,
        )
        return [Send(c.index + 1, msg)]

    def _plan(self, j: int) -> np.ndarray:
        assert self.kept is not None
        p = np.asarray(self.kept[j], dtype=np.float64)
        return p[:, None] if p.ndim == 1 else p

    def receive(self, msg: Message) -> Outputs:
        c = self.ctx
        if isinstance(msg, ChainForward) and msg.sender == c.index - 1 and msg.samples is not None:
            if msg.origin is None:
                return []
            best = c.world.constrained(c.stage, c.position, msg.origin, msg.samples, "left")
            cols, mu, arg = reduced_step(msg.values, best.values)
            self.kept = best.paths[arg, cols]
            self.arg = arg
            return self._next(mu)
        if isinstance(msg, ChainBackward) and msg.sender == c.index + 1 and self.kept is not None:
            j = msg.choice
            if not 0 <= j < len(self.kept):
                return []
            out: Outputs = [Decide(self._plan(j), f"{self.name}: endpoint {j}")]
            if c.index > 0 and self.arg is not None:
                out.append(Send(c.index - 1, ChainBackward(**c.header(c.index - 1), choice=int(self.arg[j]), attempt=c.attempt)))
            return out
        return []


class LeaderRound:
    """Algorithm 5.1 with all ``N`` waves batched into three sweeps (see module docs)."""

    name = "best-leader"

    def __init__(self, ctx: RoundContext) -> None:
        self.ctx = ctx
        n = ctx.n_agents
        self.paths: dict[int, np.ndarray] = {}  # wave leader -> this agent's path in it (L, D)
        self.rets: dict[int, float] = {}
        own = ctx.world.myopic(ctx.stage, ctx.position)
        col = int(best_choice(own)[0])
        self.own_alive = col >= 0
        if self.own_alive:
            self.paths[ctx.index] = own.paths[0, col]
            self.rets[ctx.index] = float(own.values[0, col])
        self.right_sums: np.ndarray | None = None
        self.n = n

    def _origin(self) -> np.ndarray:
        return np.asarray(self.ctx.position, dtype=np.float64).reshape(-1)

    def _sweep(self, direction: int, leaders: list[int], sums: list[float], right: np.ndarray | None) -> Send:
        c = self.ctx
        dst = c.index + direction
        if leaders:
            paths = np.stack([np.asarray(self.paths[m]) for m in leaders])
        else:
            paths = np.zeros((0, c.world.lookahead), dtype=np.int64)
        msg = LeaderSweep(
            **c.header(dst), direction=direction, origin=self._origin(),
            leaders=np.asarray(leaders, dtype=np.int64), paths=paths,
            sums=np.asarray(sums, dtype=np.float64), right_sums=right, attempt=c.attempt,
        )
        return Send(dst, msg)

    def start(self) -> Outputs:
        c = self.ctx
        if c.index != 0:
            return []
        leaders = [0] if self.own_alive else []
        sums = [0.0 + self.rets[0]] if self.own_alive else []
        if self.n == 1:
            right = np.full(1, -np.inf)
            if self.own_alive:
                right[0] = sums[0]
            return self._decide_at_zero([], [], right)
        return [self._sweep(+1, leaders, sums, None)]

    def _extend(self, msg: LeaderSweep, side: str) -> tuple[list[int], list[float]]:
        """Extend the message's waves by this agent's constrained best paths."""
        c = self.ctx
        leaders, sums = [], []
        if msg.leaders.shape[0]:
            best = c.world.constrained(c.stage, c.position, msg.origin, msg.paths, side)  # type: ignore[arg-type]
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
        if isinstance(msg, LeaderSweep) and msg.direction == +1 and msg.sender == c.index - 1:
            leaders, sums = self._extend(msg, "left")
            if self.own_alive:
                leaders.append(c.index)
                sums.append(0.0 + self.rets[c.index])
            if c.index < self.n - 1:
                return [self._sweep(+1, leaders, sums, None)]
            # Last agent: the right-hand sums are complete; start the left sweep.
            right = np.full(self.n, -np.inf)
            right[leaders] = sums
            self.right_sums = right
            mine = [c.index] if right[c.index] > -np.inf else []
            return [self._sweep(-1, mine, [0.0] * len(mine), right)]
        if isinstance(msg, LeaderSweep) and msg.direction == -1 and msg.sender == c.index + 1:
            if msg.right_sums is None or msg.right_sums.shape != (self.n,):
                return []
            self.right_sums = msg.right_sums
            leaders, sums = self._extend(msg, "right")
            if c.index == 0:
                return self._decide_at_zero(leaders, sums, msg.right_sums)
            if self.own_alive and msg.right_sums[c.index] > -np.inf:
                leaders.append(c.index)
                sums.append(0.0)
            return [self._sweep(-1, leaders, sums, msg.right_sums)]
        if isinstance(msg, LeaderDecision) and msg.sender == c.index - 1:
            return self._commit(msg.leader)
        return []

    def _decide_at_zero(self, leaders: list[int], left: list[float], right: np.ndarray) -> Outputs:
        totals = np.full(self.n, -np.inf)
        for m, s in zip(leaders, left):
            if right[m] > -np.inf:
                totals[m] = s + float(right[m])
        if self.own_alive and right[0] > -np.inf:
            totals[0] = 0.0 + float(right[0])
        m = int(np.argmax(totals))
        if totals[m] == -np.inf:
            return [Fallback()]
        return self._commit(m)

    def _commit(self, leader: int) -> Outputs:
        c = self.ctx
        if leader not in self.paths:
            return []
        p = np.asarray(self.paths[leader], dtype=np.float64)
        out: Outputs = [Decide(p[:, None] if p.ndim == 1 else p, f"{self.name}: leader {leader}")]
        if c.index < self.n - 1:
            out.append(Send(c.index + 1, LeaderDecision(**c.header(c.index + 1), leader=leader, attempt=c.attempt)))
        return out


def make_round(algorithm: str, ctx: RoundContext):
    """The round object for ``algorithm`` (``attempt`` 1 is always the optimal fallback)."""
    if ctx.attempt > 0 or algorithm == "optimal":
        return ChainRound(ctx)
    if algorithm == "best-paths":
        return BestPathsRound(ctx)
    if algorithm == "best-leader":
        return LeaderRound(ctx)
    raise ValueError(f"unknown algorithm {algorithm!r}")
