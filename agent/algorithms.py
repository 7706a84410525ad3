"""The planning algorithms an agent flies, by name, and their declarations by message kind.

:data:`ROUNDS` is the table the protocol makes its rounds from (:meth:`RoundTable.make`)
and the link and reliability layers read the rounds' declarations from
(:class:`~agent.rounds.Round`): by algorithm where a rule depends on what the stage runs
(which end of a link opens its handshake), by message kind where it concerns a message in
hand — which can be of a stage whose round does not exist here yet, or of the fallback.
"""

from __future__ import annotations

from collections.abc import Iterable

from netsim.messages import Message

from .chain_rounds import BestPathsRound, ChainRound
from .leader_round import LeaderRound
from .rounds import Round, RoundContext

__all__ = ["RoundTable", "ROUNDS", "make_round"]

_DECLARATIONS = ("answers", "confirms_link", "tells_left", "commits_recipient", "answered_by", "acknowledged_by")


def _declared(cls: type[Round], name: str) -> object:
    """A declaration of ``cls`` as written (a class method's function, not bound to ``cls``)."""
    value = getattr(cls, name)
    return getattr(value, "__func__", value)


class RoundTable:
    """Round classes by algorithm name, with the union of their declarations by kind.

    Parameters
    ----------
    rounds : iterable of Round subclasses
        Each under its ``name``; rounds that share a message kind must declare it alike.
    fallback : str
        The algorithm every attempt after the first runs (the exact optimum).
    """

    def __init__(self, rounds: Iterable[type[Round]], fallback: str) -> None:
        self._by_name: dict[str, type[Round]] = {cls.name: cls for cls in rounds}
        self.fallback = self._by_name[fallback]
        self._by_kind: dict[str, type[Round]] = {}
        for cls in self._by_name.values():
            for kind in cls.kinds:
                other = self._by_kind.setdefault(kind, cls)
                if any(_declared(other, d) != _declared(cls, d) for d in _DECLARATIONS):
                    raise TypeError(f"{cls.__name__} and {other.__name__} declare {kind!r} differently")
        #: Every planning kind (all reliable).
        self.kinds = frozenset(self._by_kind)
        #: Kinds that carry a committed sender's next contingency to its left neighbour.
        self.tells_left = frozenset().union(*(cls.tells_left for cls in self._by_name.values()))
        #: Kinds acknowledged by their recipient's next-stage beacon.
        self.commits_recipient = frozenset().union(*(cls.commits_recipient for cls in self._by_name.values()))
        self._confirms: dict[str, frozenset[int]] = {}
        for cls in self._by_name.values():
            for kind, directions in cls.confirms_link.items():
                self._confirms[kind] = self._confirms.get(kind, frozenset()) | directions

    def round_class(self, algorithm: str) -> type[Round]:
        """The round of ``algorithm``. Raises ValueError for an unknown one."""
        try:
            return self._by_name[algorithm]
        except KeyError:
            raise ValueError(f"unknown algorithm {algorithm!r}") from None

    def rules(self, algorithm: str) -> type[Round]:
        """Whose declarations a stage of ``algorithm`` follows before its round exists: the
        algorithm's round, or for an unknown one (whose round cannot be made) the fallback's."""
        return self._by_name.get(algorithm, self.fallback)

    def make(self, algorithm: str, ctx: RoundContext) -> Round:
        """The round for ``algorithm`` (any attempt after the first is the fallback)."""
        if ctx.attempt > 0:
            return self.fallback(ctx)
        return self.round_class(algorithm)(ctx)

    def owner(self, kind: str) -> type[Round] | None:
        """The round (one of those) whose messages are of ``kind``; None for no planning kind."""
        return self._by_kind.get(kind)

    def answered_by(self, msg: Message, index: int, n_agents: int) -> tuple[str, ...]:
        """:meth:`Round.answered_by` of ``msg``'s round; empty for no planning message."""
        cls = self._by_kind.get(msg.KIND)
        return () if cls is None else cls.answered_by(msg, index, n_agents)

    def acknowledged_by(self, msg: Message, index: int, n_agents: int) -> tuple[str, ...]:
        """:meth:`Round.acknowledged_by` of ``msg``'s round; empty for no planning message."""
        cls = self._by_kind.get(msg.KIND)
        return () if cls is None else cls.acknowledged_by(msg, index, n_agents)

    def confirms_link(self, kind: str, direction: int) -> bool:
        """Whether a message of ``kind`` travelling ``direction`` (+1 rightwards, -1
        leftwards) says its sender has decided the link up, in any algorithm: the early
        beacons of a stage are exchanged before its StageStart names the algorithm."""
        return direction in self._confirms.get(kind, ())


#: The algorithms of the distributed protocol; a failed heuristic falls back to the optimum.
ROUNDS = RoundTable((ChainRound, BestPathsRound, LeaderRound), fallback=ChainRound.name)


def make_round(algorithm: str, ctx: RoundContext) -> Round:
    """The round object for ``algorithm`` (``attempt`` 1 is always the optimal fallback)."""
    return ROUNDS.make(algorithm, ctx)
