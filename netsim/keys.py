"""The Zenoh key layout of a mission, in one place.

Every key of a mission lives under ``coopsearch/<mission>/``::

    radio/tx/<sender>          agent -> netsim. The ONLY key an agent publishes radio traffic on;
                               the netsim subscribes to ``radio/tx/*`` and checks that the header's
                               sender equals <sender>.
    radio/rx/<recipient>       netsim -> agent inbox. Only the netsim publishes here, after the
                               link model allowed the delivery.
    telemetry/<agent>          agent -> netsim: true position, on start and on rejoin.
    control/stage              coordinator -> all agents: StageStart, Shutdown.
    control/commit/<agent>     agent -> coordinator and netsim: Commit (its plan's row 0 is the
                               UAV's position in the next stage: the netsim's telemetry).
    control/hello/<agent>      agent -> coordinator: Hello (once, on start).
    alive/<role>/<id>          liveliness tokens (role: agent, coordinator, netsim).
    netsim/stats               queryable of the netsim: replies with its JSON statistics.
    netsim/fault               live fault commands to the netsim (FaultCommand).
    netsim/stage               coordinator -> netsim only: StagePositions, the netsim's stage
                               clock (every UAV's position at the start of each stage).

Agents never publish on ``radio/rx/*``: everything one agent says to another passes through the
netsim, which is what lets it enforce the communication range. (Zenoh access control can enforce
this for untrusted clients; inside the process model it is enforced by the transports.)

Agent and recipient ids in keys are decimal agent indices (``>= 0``); the coordinator and the
netsim use fixed ids (see :mod:`netsim.messages`: ``COORDINATOR = -1``, ``NETSIM = -2``), which only
appear in liveliness keys.
"""

from __future__ import annotations

import re

from .errors import NetsimError

__all__ = [
    "PREFIX",
    "ROLES",
    "validate_mission",
    "mission_prefix",
    "radio_tx",
    "radio_tx_all",
    "radio_rx",
    "telemetry",
    "telemetry_all",
    "control_stage",
    "control_commit",
    "control_commit_all",
    "control_hello",
    "control_hello_all",
    "alive",
    "alive_all",
    "netsim_stats",
    "netsim_fault",
    "netsim_stage",
    "last_id",
    "parse_alive",
]

PREFIX = "coopsearch"
ROLES = ("agent", "coordinator", "netsim")

# Key-expression safe: no '/', '*', '$', '?', '#', whitespace; never empty; bounded like the
# wire header's mission field.
_MISSION_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")


def validate_mission(name: object) -> str:
    """Return ``name`` if it is a valid mission name, else raise.

    Parameters
    ----------
    name : object
        Candidate mission name: 1 to 64 characters from ``[A-Za-z0-9_-]``, starting with a letter
        or digit, so it is a single safe chunk of a Zenoh key expression.

    Returns
    -------
    str
        The same name.

    Raises
    ------
    NetsimError
        If the name is not a string of that form.
    """
    if not isinstance(name, str) or _MISSION_RE.fullmatch(name) is None:
        raise NetsimError(
            f"invalid mission name {name!r}: use 1-64 characters of [A-Za-z0-9_-], "
            "starting with a letter or digit"
        )
    return name


def _agent(i: object) -> str:
    # bool is an int subclass; an id of True would silently become key "True".
    if isinstance(i, bool) or not isinstance(i, int) or i < 0:
        raise NetsimError(f"invalid agent id {i!r}: expected an int >= 0")
    return str(i)


def mission_prefix(mission: str) -> str:
    """``coopsearch/<mission>``."""
    return f"{PREFIX}/{validate_mission(mission)}"


def radio_tx(mission: str, sender: int) -> str:
    """Key on which agent ``sender`` publishes all its radio traffic (to the netsim)."""
    return f"{mission_prefix(mission)}/radio/tx/{_agent(sender)}"


def radio_tx_all(mission: str) -> str:
    """Wildcard matching every agent's radio transmissions (the netsim subscribes to it)."""
    return f"{mission_prefix(mission)}/radio/tx/*"


def radio_rx(mission: str, recipient: int) -> str:
    """Inbox of agent ``recipient``; only the netsim publishes here."""
    return f"{mission_prefix(mission)}/radio/rx/{_agent(recipient)}"


def telemetry(mission: str, agent: int) -> str:
    """Telemetry (true position) of ``agent``."""
    return f"{mission_prefix(mission)}/telemetry/{_agent(agent)}"


def telemetry_all(mission: str) -> str:
    """Wildcard matching every agent's telemetry."""
    return f"{mission_prefix(mission)}/telemetry/*"


def control_stage(mission: str) -> str:
    """Coordinator -> agents broadcast: StageStart and Shutdown."""
    return f"{mission_prefix(mission)}/control/stage"


def control_commit(mission: str, agent: int) -> str:
    """Agent -> coordinator: the committed plan of ``agent``."""
    return f"{mission_prefix(mission)}/control/commit/{_agent(agent)}"


def control_commit_all(mission: str) -> str:
    """Wildcard matching every agent's commits."""
    return f"{mission_prefix(mission)}/control/commit/*"


def control_hello(mission: str, agent: int) -> str:
    """Agent -> coordinator: Hello on start."""
    return f"{mission_prefix(mission)}/control/hello/{_agent(agent)}"


def control_hello_all(mission: str) -> str:
    """Wildcard matching every agent's Hello."""
    return f"{mission_prefix(mission)}/control/hello/*"


def alive(mission: str, role: str, ident: int) -> str:
    """Liveliness token key of one process: ``alive/<role>/<id>``."""
    if role not in ROLES:
        raise NetsimError(f"invalid role {role!r}: expected one of {ROLES}")
    if isinstance(ident, bool) or not isinstance(ident, int):
        raise NetsimError(f"invalid id {ident!r}: expected an int")
    return f"{mission_prefix(mission)}/alive/{role}/{ident}"


def alive_all(mission: str, role: str | None = None) -> str:
    """Wildcard over the liveliness tokens of one role, or of every role if ``role`` is None."""
    if role is None:
        return f"{mission_prefix(mission)}/alive/*/*"
    if role not in ROLES:
        raise NetsimError(f"invalid role {role!r}: expected one of {ROLES}")
    return f"{mission_prefix(mission)}/alive/{role}/*"


def netsim_stats(mission: str) -> str:
    """Queryable of the netsim; a ``get`` returns one JSON reply with its statistics."""
    return f"{mission_prefix(mission)}/netsim/stats"


def netsim_fault(mission: str) -> str:
    """Live fault commands to the netsim (encoded :class:`netsim.messages.FaultCommand`)."""
    return f"{mission_prefix(mission)}/netsim/fault"


def netsim_stage(mission: str) -> str:
    """The netsim's stage clock (encoded :class:`netsim.messages.StagePositions`)."""
    return f"{mission_prefix(mission)}/netsim/stage"


def last_id(key: str) -> int:
    """The integer id in the last chunk of ``key`` (e.g. the sender of ``radio/tx/3``).

    Raises
    ------
    NetsimError
        If the last chunk is not a decimal integer.
    """
    chunk = key.rsplit("/", 1)[-1]
    try:
        # int() accepts '+3', ' 3', '٣'; insist on plain ASCII digits with an optional '-'.
        if not re.fullmatch(r"-?[0-9]{1,9}", chunk):
            raise ValueError(chunk)
        return int(chunk)
    except ValueError as exc:
        raise NetsimError(f"key {key!r} does not end in an integer id") from exc


def parse_alive(key: str) -> tuple[str, int]:
    """Split a liveliness key ``.../alive/<role>/<id>`` into ``(role, id)``.

    Raises
    ------
    NetsimError
        If the key is not of that form.
    """
    parts = key.split("/")
    if len(parts) < 3 or parts[-3] != "alive" or parts[-2] not in ROLES:
        raise NetsimError(f"not a liveliness key: {key!r}")
    return parts[-2], last_id(key)
