"""The interface of a planning round: message-passing along a segment of the chain.

A round is created by :class:`agent.protocol.AgentProtocol` once it knows, for the
stage, which of its two radio links work (see :mod:`agent.links`). The agents
between two broken links form a *segment*; with every link up the segment is the whole
team and the rounds are exactly the paper's algorithms. A round is fed the stage's
planning messages and answers with :class:`Send` and finally one :class:`Decide`; it
never touches a socket or a clock, and never sees a beacon or an Ack. The algorithms
themselves are in :mod:`agent.chain_rounds` (optimal, best paths) and
:mod:`agent.leader_round` (best leader); :mod:`agent.algorithms` names them.

Segments (faults). Across a link that is down for the stage:

* the vehicle on the right (the segment's *head*) flies its contingency: its candidate
  set is that one path;
* the vehicle on the left (the segment's *tail*) plans constrained to the right
  vehicle's last known contingency (Algorithm 4.3 against a fixed path). If it has heard
  none since the last stage the link was up (the neighbour may have flown a plan then:
  :meth:`~agent.links.LinkSensing.current`) it flies its own.

So every pair across a broken link is (plan feasible with contingency) or (contingency,
contingency), and contingencies of a once-feasible team are mutually feasible.

If a heuristic finds no feasible plan the segment falls back to ``optimal`` (as the
centralised planner does): for best paths the agent that notices relays a
:class:`~netsim.messages.Restart` back to the segment's first agent, which starts attempt
1; for best leader every agent sees the empty totals itself and the first one starts.

What a round declares. Beyond :meth:`Round.start` and :meth:`Round.receive`, each round
class says, in class attributes and class methods, how its messages relate to one another
and to the links: which of its messages answer (and so acknowledge) which, which travel only
over a link their sender has decided up (and so acknowledge the answer to its beacon),
which carry the sender's next contingency to its left neighbour, which end of a link opens
the beacon handshake. The link sensing (:mod:`agent.links`) and the reliability layer
(:mod:`agent.reliability`) read acknowledgements off these declarations and know no
algorithm; they are class-level because a message of a stage can arrive before that stage's
round exists (or after it has been replaced by the fallback).
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from netsim.messages import Message

from .world import AgentWorld

__all__ = ["Send", "Decide", "Fallback", "Segment", "RoundContext", "Outputs", "Round"]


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


class Round(ABC):
    """One agent's part in a planning algorithm for one stage, on its segment.

    Subclasses implement :meth:`start` and :meth:`receive` and declare, for the layers
    below that know no algorithm, how their messages acknowledge one another (see the
    module docstring). Rounds that share a message kind must declare it alike.

    Attributes
    ----------
    name : str
        The algorithm, as the coordinator names it (and in each decision's detail).
    kinds : frozenset of str
        Kinds of the planning messages the round sends and receives; all are reliable
        (retransmitted until acknowledged).
    answers : mapping of str to str
        For a kind of ours that answers a neighbour's message of the same stage and
        attempt, the kind it answers: the answer acknowledges that message, so neither
        needs an Ack for it.
    confirms_link : mapping of str to frozenset of int
        Kinds sent to a neighbour only over a link their sender has decided up, with the
        directions they travel (+1 rightwards, -1 leftwards): such a message tells its
        recipient that the sender has the answer to its beacon.
    tells_left : frozenset of str
        Kinds sent to the left neighbour that, once the sender has committed, carry the
        contingency it flies next (sparing a ContingencyUpdate).
    commits_recipient : frozenset of str
        Kinds on which their recipient commits the stage: its next stage's beacon to their
        sender then says they arrived.
    """

    name: ClassVar[str]
    kinds: ClassVar[frozenset[str]] = frozenset()
    answers: ClassVar[Mapping[str, str]] = {}
    confirms_link: ClassVar[Mapping[str, frozenset[int]]] = {}
    tells_left: ClassVar[frozenset[str]] = frozenset()
    commits_recipient: ClassVar[frozenset[str]] = frozenset()

    def __init__(self, ctx: RoundContext) -> None:
        self.ctx = ctx

    @abstractmethod
    def start(self) -> Outputs:
        """What this agent does as the round begins (its links are decided)."""

    @abstractmethod
    def receive(self, msg: Message) -> Outputs:
        """Handle one planning message of the stage (duplicates are filtered before)."""

    # -- declarations ------------------------------------------------------------------

    @classmethod
    def opener(cls, left: int, n_agents: int) -> int:
        """Which end of the link between agents ``left`` and ``left + 1`` opens its beacon
        handshake (the other answers): the end that commits the stage before later, so that
        its beacon is answered at once (the netsim holds a beacon until both ends have
        committed) and the end the next stage waits for knows the link two hops after its
        commit. By default the left end."""
        return left

    @classmethod
    def prepares(cls, index: int) -> bool:
        """Whether agent ``index`` has its world compute ahead what its round starts from
        (:meth:`~agent.world.AgentWorld.prepare`)."""
        return True

    @classmethod
    def answered_by(cls, msg: Message, index: int, n_agents: int) -> tuple[str, ...]:
        """Kinds of a message that agent ``index`` sends ``msg``'s sender, in ``msg``'s
        stage, that acknowledge ``msg`` (so its Ack can wait for one; see
        :meth:`~agent.reliability.Reliability.defer`). By default those of :attr:`answers`."""
        return tuple(kind for kind, answered in cls.answers.items() if answered == msg.KIND)

    @classmethod
    def acknowledged_by(cls, msg: Message, index: int, n_agents: int) -> tuple[str, ...]:
        """Kinds of agent ``index``'s messages to ``msg``'s sender, of ``msg``'s stage and
        attempt, that ``msg`` acknowledges. By default the kind it answers (:attr:`answers`)."""
        answered = cls.answers.get(msg.KIND)
        return () if answered is None else (answered,)

    @classmethod
    def beacon_acked_by(cls, index: int, peer: int, n_agents: int, answer: bool) -> tuple[str, ...]:
        """Agent ``index`` opened its link to ``peer`` and hears ``peer``'s beacon (``answer``:
        it answers ours): the kinds of our message to ``peer`` that will acknowledge it, so
        that its Ack can wait; empty for an Ack at once. By default empty."""
        return ()
