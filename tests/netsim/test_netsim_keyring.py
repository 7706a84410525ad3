"""Each party's keys: derived from a mission secret or read from its own party file."""

from __future__ import annotations

import os
import stat

import pytest

from netsim import messages as m
from netsim.errors import NetsimError

pytestmark = pytest.mark.unit

SECRET = bytes(range(32))


def _env_file(path) -> dict[str, str]:
    return {"COOPSEARCH_KEY_FILE": str(path)}


def test_no_keys_is_none() -> None:
    assert m.load_keyring(m.Party.AGENT, 3, 0, env={}) is None


def test_parties_derived_from_one_secret_agree() -> None:
    netsim = m.Keyring.from_secret(SECRET, m.Party.NETSIM, 3)
    coordinator = m.Keyring.from_secret(SECRET, m.Party.COORDINATOR, 3)
    agents = [m.Keyring.from_secret(SECRET, m.Party.AGENT, 3, i) for i in range(3)]
    for i, a in enumerate(agents):
        assert a.agent_key(i) == netsim.agent_key(i) == coordinator.agent_key(i)
        assert a.delivery_key(i) == netsim.delivery_key(i)
        assert a.control_key() == coordinator.control_key()
    assert netsim.coordinator_key() == coordinator.coordinator_key()
    # Every key is distinct: no agent's key signs for another, nor as the netsim or coordinator.
    every = [k for a in agents for k in (a.agent_key(a.agent), a.delivery_key(a.agent))]
    every += [agents[0].control_key(), netsim.coordinator_key(), netsim.netsim]
    assert len(set(every)) == len(every)


def test_an_agent_holds_only_its_own_keys() -> None:
    a = m.Keyring.from_secret(SECRET, m.Party.AGENT, 3, 1)
    with pytest.raises(NetsimError, match="agent 0's key"):
        a.agent_key(0)
    with pytest.raises(NetsimError, match="delivery key of agent 2"):
        a.delivery_key(2)
    with pytest.raises(NetsimError, match="coordinator's key"):
        a.coordinator_key()
    assert a.netsim is None


def test_generated_files_are_private_and_each_party_reads_only_its_own(tmp_path) -> None:
    written = m.write_party_files(3, tmp_path / "keys")
    assert sorted(p.name for p in written) == ["agent-0.key", "agent-1.key", "agent-2.key", "coordinator.key",
                                               "netsim.key"]
    assert stat.S_IMODE(os.stat(tmp_path / "keys").st_mode) == 0o700
    assert all(stat.S_IMODE(os.stat(p).st_mode) == 0o600 for p in written)
    keys = tmp_path / "keys"
    netsim = m.load_keyring(m.Party.NETSIM, 3, path=keys / "netsim.key", env={})
    coordinator = m.load_keyring(m.Party.COORDINATOR, 3, env=_env_file(keys / "coordinator.key"))
    agent = m.load_keyring(m.Party.AGENT, 3, 2, path=keys / "agent-2.key", env={})
    assert netsim and coordinator and agent
    assert agent.agent_key(2) == netsim.agent_key(2) == coordinator.agent_key(2)
    assert agent.delivery_key(2) == netsim.delivery_key(2)
    assert agent.control_key() == coordinator.control_key()
    assert netsim.coordinator_key() == coordinator.coordinator_key()
    text = (keys / "agent-2.key").read_text()
    assert coordinator.coordinator_key().hex() not in text and netsim.agent_key(1).hex() not in text
    with pytest.raises(NetsimError, match="agent 2's keys, not agent 1's"):
        m.load_keyring(m.Party.AGENT, 3, 1, path=keys / "agent-2.key", env={})
    with pytest.raises(NetsimError, match="the netsim's keys, not the coordinator's"):
        m.load_keyring(m.Party.COORDINATOR, 3, path=keys / "netsim.key", env={})
    with pytest.raises(NetsimError, match="a team of 3, not 4"):
        m.load_keyring(m.Party.NETSIM, 4, path=keys / "netsim.key", env={})
    with pytest.raises(NetsimError, match="exists"):
        m.write_party_files(3, keys)


def test_two_generations_share_no_key(tmp_path) -> None:
    m.write_party_files(2, tmp_path / "a")
    m.write_party_files(2, tmp_path / "b")
    a = m.load_keyring(m.Party.NETSIM, 2, path=tmp_path / "a" / "netsim.key", env={})
    b = m.load_keyring(m.Party.NETSIM, 2, path=tmp_path / "b" / "netsim.key", env={})
    assert a and b and a.agent_key(0) != b.agent_key(0)


def test_a_mission_secret_in_a_file_or_the_environment(tmp_path) -> None:
    p = tmp_path / "key"
    p.write_text("cd" * 32 + "\n")
    os.chmod(p, 0o644)
    with pytest.raises(NetsimError, match="chmod 600"):
        m.load_keyring(m.Party.NETSIM, 2, path=p, env={})
    os.chmod(p, 0o600)
    from_file = m.load_keyring(m.Party.AGENT, 2, 1, env=_env_file(p))
    assert from_file == m.Keyring.from_secret(b"\xcd" * 32, m.Party.AGENT, 2, 1)
    from_env = m.load_keyring(m.Party.AGENT, 2, 1, env={"COOPSEARCH_KEY": "cd" * 32})
    assert from_env == from_file
    party = m.party_file(SECRET, m.Party.AGENT, 2, 1)
    assert m.load_keyring(m.Party.AGENT, 2, 1, env={"COOPSEARCH_KEY": party}) == \
        m.Keyring.from_secret(SECRET, m.Party.AGENT, 2, 1)


@pytest.mark.parametrize("text, match", [
    ("abcd", "at least 16 bytes"),
    ("zz" * 16, "neither a party file"),
    ('{"format": "other"}', "not a party file of format"),
    ('{"format": "coopsearch-keys/1", "party": "agent", "agent": 0, "agents": 2, "keys": {"sign": "00"}}',
     "keys"),
    ('{"format": "coopsearch-keys/1", "party": "agent", "agent": 0, "agents": 2, '
     '"keys": {"sign": "zz", "deliver": "00", "control": "00"}}', "not hex"),
    ("{not json", "not a party file"),
])
def test_bad_keys_are_one_line_errors(text: str, match: str) -> None:
    with pytest.raises(NetsimError, match=match):
        m.load_keyring(m.Party.AGENT, 2, 0, env={"COOPSEARCH_KEY": text})


def test_missing_file(tmp_path) -> None:
    with pytest.raises(NetsimError, match="key file"):
        m.load_keyring(m.Party.NETSIM, 2, path=tmp_path / "missing", env={})
