"""The mission's keys: one per agent, one for the netsim, one for the coordinator.

Each party holds only what it needs (:class:`Keyring`):

==============  ==========================================================================
party           holds
==============  ==========================================================================
agent *i*       K_i (signs what it sends), D_i (verifies what the netsim delivers to it),
                C (verifies the coordinator's stage starts, rejoins and shutdowns)
netsim          every K_i (verifies what agent *i* sends), K_N (from which every D_j),
                K_C (verifies stage positions and fault commands; signs its statistics)
coordinator     every K_i (verifies commits and hellos), K_C (from which C)
==============  ==========================================================================

D_j and C are derived (HMAC-SHA256 with a label), so a delivery key names one recipient: an
agent can neither sign as another agent nor forge a delivery into another agent's inbox.

Keys come from a *party file* (JSON, mode 0600) that ``coopsearch keys generate N DIR``
writes one of per party, or from a *mission secret* (hex) from which every party derives its
own keys: one file for the whole team, convenient on one machine, but then every holder can
derive every key (no per-agent identity). Keys travel in files or the environment
(``$COOPSEARCH_KEY_FILE``, ``$COOPSEARCH_KEY``), never on a command line, where ``ps`` would
show them.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from ..errors import NetsimError

__all__ = ["Party", "Keyring", "KEY_FORMAT", "load_keyring", "draw_secret", "party_file",
           "write_party_files"]

#: The ``format`` of a party file.
KEY_FORMAT = "coopsearch-keys/1"
_KEY_BYTES = 32
_MIN_SECRET_BYTES = 16


class Party(StrEnum):
    """Who holds a keyring."""

    AGENT = "agent"
    NETSIM = "netsim"
    COORDINATOR = "coordinator"


def _derive(key: bytes, label: str, index: int | None = None) -> bytes:
    info = f"coopsearch/{label}" + ("" if index is None else f"/{index}")
    return hmac.new(key, info.encode(), hashlib.sha256).digest()


@dataclass(frozen=True)
class Keyring:
    """The keys one party of a mission holds (see the module's table).

    Build with :meth:`from_secret` or :func:`load_keyring`; a key the party does not hold
    raises :class:`~netsim.errors.NetsimError` where it is asked for.
    """

    party: Party
    n_agents: int
    agent: int | None = None
    agents: Mapping[int, bytes] = field(default_factory=dict)
    deliveries: Mapping[int, bytes] = field(default_factory=dict)
    control: bytes | None = None
    coordinator: bytes | None = None
    netsim: bytes | None = None

    @classmethod
    def from_secret(cls, secret: bytes, party: Party, n_agents: int, agent: int | None = None) -> Keyring:
        """The keyring ``party`` derives from the mission secret ``secret``."""
        netsim, coordinator = _derive(secret, "netsim"), _derive(secret, "coordinator")
        return cls.from_party_keys(_party_keys(secret, party, n_agents, agent, netsim, coordinator),
                                   party, n_agents, agent)

    @classmethod
    def from_party_keys(cls, keys: Mapping[str, Any], party: Party, n_agents: int,
                        agent: int | None = None) -> Keyring:
        """The keyring of ``party`` from the keys of its party file (bytes values)."""
        if party is Party.AGENT:
            assert agent is not None
            return cls(party, n_agents, agent, agents={agent: keys["sign"]},
                       deliveries={agent: keys["deliver"]}, control=keys["control"])
        agents = dict(enumerate(keys["agents"]))
        coordinator = keys["coordinator"]
        if party is Party.NETSIM:
            netsim = keys["netsim"]
            return cls(party, n_agents, agents=agents, coordinator=coordinator, netsim=netsim,
                       deliveries={j: _derive(netsim, "deliver", j) for j in range(n_agents)})
        return cls(party, n_agents, agents=agents, coordinator=coordinator,
                   control=_derive(coordinator, "control"))

    def agent_key(self, i: int) -> bytes:
        """K_i: what agent ``i`` signs with."""
        return self._held(self.agents.get(i), f"agent {i}'s key")

    def delivery_key(self, j: int) -> bytes:
        """D_j: what the netsim signs its deliveries to agent ``j`` with."""
        return self._held(self.deliveries.get(j), f"the delivery key of agent {j}")

    def control_key(self) -> bytes:
        """C: what the coordinator signs its messages to the agents with."""
        return self._held(self.control, "the control key")

    def coordinator_key(self) -> bytes:
        """K_C: what the coordinator signs its messages to the netsim with (and the netsim its
        statistics)."""
        return self._held(self.coordinator, "the coordinator's key")

    def sender_key(self, sender: int) -> bytes | None:
        """The key a message from ``sender`` (an agent index, else the coordinator) is
        verified with here; None if this party holds none for it."""
        return self.agents.get(sender) if sender >= 0 else self.coordinator

    def _held(self, key: bytes | None, what: str) -> bytes:
        if key is None:
            raise NetsimError(f"the {self.party} keyring holds no {what}")
        return key


def _party_keys(secret: bytes, party: Party, n_agents: int, agent: int | None, netsim: bytes,
                coordinator: bytes) -> dict[str, Any]:
    if party is Party.AGENT:
        if agent is None or not 0 <= agent < n_agents:
            raise NetsimError(f"agent keys: agent {agent} is not in a team of {n_agents}")
        return {"sign": _derive(secret, "agent", agent), "deliver": _derive(netsim, "deliver", agent),
                "control": _derive(coordinator, "control")}
    keys: dict[str, Any] = {"agents": [_derive(secret, "agent", i) for i in range(n_agents)],
                            "coordinator": coordinator}
    if party is Party.NETSIM:
        keys["netsim"] = netsim
    return keys


def draw_secret() -> bytes:
    """A fresh mission secret (32 random bytes)."""
    return secrets.token_bytes(_KEY_BYTES)


def party_file(secret: bytes, party: Party, n_agents: int, agent: int | None = None) -> str:
    """The party file text (JSON) of ``party`` for the mission secret ``secret``."""
    netsim, coordinator = _derive(secret, "netsim"), _derive(secret, "coordinator")
    keys = _party_keys(secret, party, n_agents, agent, netsim, coordinator)
    doc: dict[str, Any] = {"format": KEY_FORMAT, "party": str(party), "agents": n_agents}
    if agent is not None:
        doc["agent"] = agent
    doc["keys"] = {k: [x.hex() for x in v] if isinstance(v, list) else v.hex() for k, v in keys.items()}
    return json.dumps(doc, separators=(",", ":")) + "\n"


def write_party_files(n_agents: int, directory: str | os.PathLike[str]) -> list[Path]:
    """Write one party file per party of a team of ``n_agents`` into ``directory`` (created
    0700 if missing): ``netsim.key``, ``coordinator.key``, ``agent-<i>.key``, each mode 0600,
    from a fresh secret that is then forgotten. Existing files are never overwritten.

    Raises
    ------
    NetsimError
        If a file exists already or cannot be written.
    """
    if n_agents < 1:
        raise NetsimError(f"keys: a team has at least 1 UAV, got {n_agents}")
    root = Path(directory)
    secret = draw_secret()
    parties = [(Party.NETSIM, None), (Party.COORDINATOR, None)] + [(Party.AGENT, i) for i in range(n_agents)]
    names = [f"{p}.key" if i is None else f"agent-{i}.key" for p, i in parties]
    try:
        root.mkdir(mode=0o700, parents=True, exist_ok=True)
        taken = [n for n in names if (root / n).exists()]
        if taken:
            raise NetsimError(f"{root / taken[0]} exists: give an empty directory")
        written = []
        for (party, i), name in zip(parties, names):
            fd = os.open(root / name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(party_file(secret, party, n_agents, i))
            written.append(root / name)
    except OSError as exc:
        raise NetsimError(f"keys: cannot write {exc.filename or root}: {exc.strerror}") from exc
    return written


def load_keyring(party: Party, n_agents: int, agent: int | None = None, *,
                 path: str | os.PathLike[str] | None = None,
                 env: Mapping[str, str] | None = None) -> Keyring | None:
    """The keyring of ``party`` (agent ``agent`` of a team of ``n_agents``); None without keys.

    Looks at ``path``, else ``$COOPSEARCH_KEY_FILE``, else ``$COOPSEARCH_KEY``. Either holds a
    party file (JSON, as :func:`party_file` writes) or a mission secret (hex, at least 16
    bytes). A key file must not be readable by group or others (mode 0600 or stricter).

    Raises
    ------
    NetsimError
        If the file is missing or too permissive, or its keys are not this party's: another
        party's file, another agent's, or a team of another size.
    """
    env = os.environ if env is None else env
    source = "$COOPSEARCH_KEY"
    if path is None and env.get("COOPSEARCH_KEY_FILE"):
        path = env["COOPSEARCH_KEY_FILE"]
    if path is not None:
        source = f"key file {path}"
        text = _read_private(path, source)
    elif env.get("COOPSEARCH_KEY"):
        text = env["COOPSEARCH_KEY"]
    else:
        return None
    text = text.strip()
    if text.startswith("{"):
        return _from_party_file(text, source, party, n_agents, agent)
    try:
        secret = bytes.fromhex(text)
    except ValueError as exc:
        raise NetsimError(f"{source}: neither a party file (JSON) nor a mission secret (hex)") from exc
    if len(secret) < _MIN_SECRET_BYTES:
        raise NetsimError(f"{source}: a mission secret has at least 16 bytes (32 hex digits)")
    return Keyring.from_secret(secret, party, n_agents, agent)


def _read_private(path: str | os.PathLike[str], source: str) -> str:
    try:
        st = os.stat(path)
        if st.st_mode & 0o077:
            raise NetsimError(f"{source}: mode {st.st_mode & 0o777:o} is readable by others; chmod 600 it")
        with open(path, encoding="ascii") as fh:
            return fh.read()
    except OSError as exc:
        raise NetsimError(f"{source}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise NetsimError(f"{source}: not a key file (not ASCII text)") from exc


_FIELDS = {Party.AGENT: ("sign", "deliver", "control"), Party.NETSIM: ("agents", "netsim", "coordinator"),
           Party.COORDINATOR: ("agents", "coordinator")}


def _from_party_file(text: str, source: str, party: Party, n_agents: int, agent: int | None) -> Keyring:
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise NetsimError(f"{source}: not a party file: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != KEY_FORMAT:
        raise NetsimError(f"{source}: not a party file of format {KEY_FORMAT}")
    whose = doc.get("party")
    if whose != party:
        name = f"agent {doc.get('agent')}'s" if whose == Party.AGENT else f"the {whose}'s"
        raise NetsimError(f"{source} holds {name} keys, not the {party}'s")
    if party is Party.AGENT and doc.get("agent") != agent:
        raise NetsimError(f"{source} holds agent {doc.get('agent')}'s keys, not agent {agent}'s")
    if doc.get("agents") != n_agents:
        raise NetsimError(f"{source} holds keys for a team of {doc.get('agents')}, not {n_agents}")
    raw = doc.get("keys")
    if not isinstance(raw, dict) or set(raw) != set(_FIELDS[party]):
        raise NetsimError(f"{source}: keys {sorted(raw) if isinstance(raw, dict) else raw!r} "
                          f"are not {sorted(_FIELDS[party])}")
    try:
        keys = {k: [bytes.fromhex(x) for x in v] if isinstance(v, list) else bytes.fromhex(v)
                for k, v in raw.items()}
    except (TypeError, ValueError) as exc:
        raise NetsimError(f"{source}: a key is not hex") from exc
    if "agents" in keys and len(keys["agents"]) != n_agents:
        raise NetsimError(f"{source}: {len(keys['agents'])} agent keys for a team of {n_agents}")
    return Keyring.from_party_keys(keys, party, n_agents, agent)
