"""Link sensing: each stage, whether the radio link to each chain neighbour works.

A three-message handshake per link, carrying both ends' contingencies: one end *opens* it
with a :class:`~netsim.messages.Beacon`, the other *answers* with its own (``answers`` = the
opener's sequence number, which acknowledges it), and the opener acknowledges the answer. A
link is *up* for the stage once the neighbour's beacon has arrived *and* our own has been
acknowledged, so both directions work; it is *down* if that has not happened within the
probe time (``probe_fraction`` of the stage budget) or the neighbour's liveliness token is
gone, and a beacon that arrives after that gets no answer. The end that opens is the one
that commits the stage before later (which one depends on the algorithm:
:meth:`~agent.rounds.Round.opener`); if both open, each acknowledges the other's beacon.

The acknowledgement of our beacon can also come implied: a planning message that travels
only over a link its sender has decided up (:attr:`~agent.rounds.Round.confirms_link`) says
that the sender has our answer; and the Ack of the answer to our beacon can wait for such a
message of ours (:meth:`~agent.rounds.Round.beacon_acked_by`).

The beacons of stage ``k + 1`` go out as soon as the agent commits stage ``k`` (unless the
coordinator said ``k`` is the final stage), not when ``k + 1`` starts: the exchange then
runs while the rest of the team finishes ``k``, and a stage usually starts with its links
decided, so planning begins at once. The netsim routes such an early beacon with the
positions of *its* stage (it holds it until both ends' commits of the stage before, which
say where each will be, are in); the verdict is the same as if it had been sent at the
start. Early beacons are not retransmitted before their stage starts: until the neighbour
commits too the netsim holds them, so an early copy would only queue behind the first; the
stage's start retransmits one not yet acknowledged.

Beacons carry the sender's contingency: what each neighbour flies next is remembered here,
for a stage in which the link to it is down (:meth:`LinkSensing.current`). A neighbour flies
a plan of its own only in a stage whose round it ran with us, over a link we decided up, and
its report of what it flies after that plan can be lost (the stage may end before it is
retransmitted, and the neighbour crash): so only a report heard since the last stage the link
was up here says what it flies now.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from netsim.messages import Ack, Beacon, Message

from .algorithms import ROUNDS, RoundTable
from .reliability import Reliability
from .rounds import Send

__all__ = ["LinkStatus", "Link", "Known", "LinkSensing"]


class LinkStatus(IntEnum):
    """An agent's view of one of its links for a stage, as it reports it (in
    :class:`~agent.protocol.Committed`, and on the wire in a Commit's ``left_link`` and
    ``right_link``: keep the values)."""

    NONE = -1  # no neighbour on that side
    DOWN = 0
    UP = 1


@dataclass
class Link:
    """This end of one link's handshake for a stage.

    Attributes
    ----------
    peer : int
    alive : bool
        The neighbour's liveliness token was there when the stage began.
    heard : bool
        The neighbour's beacon has arrived.
    acked : bool
        Ours has been acknowledged (by an Ack, the answer or a planning message).
    beacon_seq : int or None
        Sequence number of our beacon, once made.
    status : LinkStatus or None
        The verdict, UP or DOWN; None while undecided.
    """

    peer: int
    alive: bool = True
    heard: bool = False
    acked: bool = False
    beacon_seq: int | None = None
    status: LinkStatus | None = None

    def resolve(self) -> None:
        """Up once both directions are known to work."""
        if self.status is None and self.heard and self.acked and self.alive:
            self.status = LinkStatus.UP

    def decide_down(self) -> bool:
        """Down, if still undecided; returns whether it was."""
        if self.status is not None:
            return False
        self.status = LinkStatus.DOWN
        return True


@dataclass
class Known:
    """A neighbour's contingency as last heard: the path for stage ``stage``."""

    stage: int
    path: np.ndarray


class LinkSensing:
    """One agent's links to its chain neighbours: liveliness, the handshakes of the current
    stage and of the next one (probed early), and the neighbours' last heard contingencies.

    Beacons go out through ``radio`` (retransmitted until acknowledged); which end opens a
    link and when the Ack of a beacon can wait follow the declarations of the stage's round
    in ``rounds``, by the algorithm named at each call.
    """

    def __init__(self, *, index: int, n_agents: int, counters: Counter[str], radio: Reliability,
                 rounds: RoundTable = ROUNDS) -> None:
        self.index = index
        self.n_agents = n_agents
        self.counters = counters
        self.radio = radio
        self.rounds = rounds
        #: Liveliness of each chain neighbour.
        self.alive = {p: True for p in (index - 1, index + 1) if 0 <= p < n_agents}
        #: The links of stage :attr:`stage` (None: no stage under way).
        self.links: dict[int, Link] = {}
        self.stage: int | None = None
        #: Time by which an undecided link of the stage is down.
        self.probe_at = float("inf")
        # Links of stage ``_early_stage`` probed on committing the stage before it, each
        # with our beacon (None while it has only been heard).
        self._early: dict[int, tuple[Link, Send | None]] = {}
        self._early_stage: int | None = None
        self._known: dict[int, Known] = {}
        # The last stage whose link to each neighbour was up here (absent: none yet).
        self._up: dict[int, int] = {}

    # -- neighbours ----------------------------------------------------------------------

    def is_neighbour(self, peer: int) -> bool:
        return peer in self.alive

    def set_alive(self, peer: int, alive: bool) -> bool:
        """Record a neighbour's liveliness; False if ``peer`` is no chain neighbour."""
        if peer not in self.alive:
            return False
        self.alive[peer] = alive
        return True

    def learn(self, peer: int, stage: int, path: np.ndarray, like: np.ndarray) -> None:
        """``peer`` flies ``path`` from ``stage`` on, unless it is not a path like ``like``
        (authentic but nonsensical: ignored and counted) or older than what we know."""
        if np.shape(path) != like.shape or not np.isfinite(path).all():
            self.counters["bad_contingency"] += 1
            return
        known = self._known.get(peer)
        if known is None or stage >= known.stage:
            self._known[peer] = Known(stage, np.asarray(path, dtype=np.float64))

    def known(self, peer: int) -> Known | None:
        """What ``peer`` was last heard to fly next."""
        return self._known.get(peer)

    def current(self, peer: int) -> Known | None:
        """What ``peer`` flies from the current stage on, as far as known for sure: its newest
        report, unless that is not newer than the last stage the link to ``peer`` was up here
        (``peer`` may have flown a plan in it, whose report of what follows was lost). None
        then, and when nothing was heard."""
        known = self._known.get(peer)
        if known is None:
            return None
        up = self._up.get(peer)
        link = self.links.get(peer)
        if link is not None and link.status == LinkStatus.UP and self.stage is not None:
            up = self.stage
        if up is not None and known.stage <= up:
            self.counters["stale_contingency"] += 1
            return None
        return known

    # -- the stage's links -----------------------------------------------------------------

    def link(self, peer: int) -> Link | None:
        """Our link to ``peer`` for the current stage."""
        return self.links.get(peer)

    def view(self, peer: int) -> LinkStatus:
        """The link to ``peer`` as reported: NONE without one, else UP or (undecided too) DOWN."""
        link = self.links.get(peer)
        if link is None:
            return LinkStatus.NONE
        return LinkStatus.UP if link.status == LinkStatus.UP else LinkStatus.DOWN

    def undecided(self) -> bool:
        return any(link.status is None for link in self.links.values())

    def expire(self) -> None:
        """The probe time has passed: every undecided link is down."""
        for link in self.links.values():
            if link.decide_down():
                self.counters["link_down"] += 1

    def opens(self, peer: int, algorithm: str) -> bool:
        """Whether this agent opens the handshake of its link to ``peer`` in ``algorithm``."""
        return self.index == self.rounds.rules(algorithm).opener(min(self.index, peer), self.n_agents)

    def begin_stage(self, stage: int, now: float, probe_at: float, algorithm: str,
                    contingency: np.ndarray) -> list[Send]:
        """The links of ``stage``: down to a neighbour that is gone, taken over if probed
        early (an unacknowledged beacon is retransmitted from now on), else opened here if
        this end opens. Returns the beacons to send."""
        early = self._early if self._early_stage == stage else {}
        self._early, self._early_stage = {}, None
        self._note_up()
        self.links, self.stage, self.probe_at = {}, stage, probe_at
        out: list[Send] = []
        for peer, alive in self.alive.items():
            if not alive:
                self.links[peer] = Link(peer, alive=False, status=LinkStatus.DOWN)
            elif peer in early:
                # Probed since our last commit: our beacon is out (and maybe acknowledged).
                link, send = early[peer]
                self.links[peer] = link
                if not link.acked:
                    self.radio.track(send, now)  # type: ignore[arg-type]
                link.resolve()
            else:
                link = self.links[peer] = Link(peer)
                if self.opens(peer, algorithm):
                    send = self._beacon(peer, stage, contingency)
                    link.beacon_seq = send.message.seq
                    self.counters["opened_link"] += 1
                    out += self.radio.send(send, now)
        return out

    def reset(self) -> None:
        """No stage under way (a rejoin): drop the stage's links and the early ones."""
        self._note_up()
        self.links, self.stage = {}, None
        self._early, self._early_stage = {}, None

    def _note_up(self) -> None:
        """The current stage's links are dropped: remember which were up (see :meth:`current`)."""
        if self.stage is None:
            return
        for peer, link in self.links.items():
            if link.status == LinkStatus.UP:
                self._up[peer] = self.stage

    def probe_next(self, stage: int, algorithm: str, contingency: np.ndarray) -> list[Send]:
        """On committing the stage before ``stage``: open the links of ``stage`` that this end
        opens (see the module docstring). Returns the beacons to send."""
        out: list[Send] = []
        self._early, self._early_stage = {}, stage
        for peer, alive in self.alive.items():
            if alive and self.opens(peer, algorithm):
                send = self._beacon(peer, stage, contingency)
                self._early[peer] = (Link(peer, beacon_seq=send.message.seq), send)
                self.counters["sent_beacon"] += 1
                self.counters["opened_link"] += 1
                out.append(send)
        return out

    def find(self, peer: int, stage: int) -> tuple[Link | None, bool]:
        """Our link to ``peer`` for ``stage``, and whether it is one probed early (the stage
        has not begun here)."""
        if self.stage is not None and stage == self.stage:
            return self.links.get(peer), False
        if stage == self._early_stage and peer in self._early:
            return self._early[peer][0], True
        return None, False

    # -- handshake -------------------------------------------------------------------------

    def for_beacon(self, peer: int, stage: int) -> tuple[Link | None, bool]:
        """The link a beacon of ``peer`` for ``stage`` belongs to (see :meth:`find`); one of the
        stage probed early that we do not open is made on hearing it. None for a later stage."""
        link, early = self.find(peer, stage)
        if link is None and stage == self._early_stage:
            link, early = Link(peer), True
            self._early[peer] = (link, None)
        return link, early

    def heard(self, link: Link, msg: Beacon, now: float, early: bool, algorithm: str,
              contingency: np.ndarray) -> list[Send] | None:
        """A first copy of the neighbour's beacon on ``link``: it opens the handshake (we
        answer it) or it answers ours (we acknowledge it). Returns what to send, or None if
        the link was decided down without it (answering now could make the neighbour see it
        up)."""
        self.learn(msg.sender, msg.stage, msg.contingency, contingency)
        if link.status == LinkStatus.DOWN:
            self.counters["late_beacon"] += 1
            return None
        link.heard = True
        out: list[Send] = []
        if link.beacon_seq is None:
            # It opens the handshake: our beacon answers it, and so acknowledges it.
            send = self._beacon(msg.sender, msg.stage, contingency, answers=msg.seq)
            link.beacon_seq = send.message.seq
            if early:
                self._early[msg.sender] = (link, send)  # retransmitted once the stage begins
                self.counters["sent_beacon"] += 1
                out.append(send)
            else:
                out += self.radio.send(send, now)
        else:
            answer = msg.answers == link.beacon_seq
            if answer:
                self._beacon_acked(link, early)
            ack = self.radio.ack(msg)
            kinds = self.rounds.rules(algorithm).beacon_acked_by(self.index, msg.sender, self.n_agents, answer)
            out += self.radio.defer(msg, ack, now, kinds) if kinds else self.radio.acks([ack])
        if not early:
            link.resolve()
        return out

    def confirms(self, msg: Message) -> bool:
        """Whether ``msg`` travels only over a link its sender has decided up (any round's
        declaration: see :meth:`~agent.algorithms.RoundTable.confirms_link`)."""
        return self.rounds.confirms_link(msg.KIND, self.index - msg.sender)

    def confirmed(self, msg: Message) -> bool:
        """``msg`` (see :meth:`confirms`) says its sender has the answer to its beacon, and so
        has our beacon: whether that completes a link of the current stage."""
        link, early = self.find(msg.sender, msg.stage)
        if link is not None and link.beacon_seq is not None and self._beacon_acked(link, early) and not early:
            link.resolve()
            return True
        return False

    def acked_early(self, msg: Ack) -> bool:
        """An Ack of a beacon probed early: noted (not in the outbox: the stage's start
        retransmits it if unacknowledged); False if ``msg`` is of no early stage."""
        if self._early_stage is None or msg.stage != self._early_stage:
            return False
        probe = self._early.get(msg.sender)
        if probe is None or probe[0].beacon_seq != msg.acked_seq or probe[0].acked:
            self.counters["duplicate_ack"] += 1
            return True
        probe[0].acked = True
        return True

    def acked(self, peer: int, seq: int) -> None:
        """An Ack of our message ``seq`` to ``peer`` of the current stage: if it is our beacon,
        the link may be up."""
        link = self.links.get(peer)
        if link is not None and link.beacon_seq == seq:
            link.acked = True
            link.resolve()

    def _beacon_acked(self, link: Link, early: bool) -> bool:
        """An answer or a planning message says our beacon on ``link`` arrived; False if we
        knew already."""
        if link.acked:
            return False
        link.acked = True
        self.counters["implied_ack"] += 1
        if not early:
            self.radio.forget(link.beacon_seq)  # type: ignore[arg-type]
        return True

    def _beacon(self, peer: int, stage: int, contingency: np.ndarray, answers: int = -1) -> Send:
        """Our beacon of ``stage`` to ``peer`` (answering its beacon ``answers``, or opening)."""
        return Send(peer, Beacon(**self.radio.header(peer, stage), contingency=contingency, answers=answers))
