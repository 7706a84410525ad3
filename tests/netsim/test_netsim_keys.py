"""The key layout."""

from __future__ import annotations

import pytest

from netsim import keys
from netsim.errors import NetsimError

pytestmark = pytest.mark.unit


def test_layout():
    m = "mission-1"
    assert keys.radio_tx(m, 3) == "coopsearch/mission-1/radio/tx/3"
    assert keys.radio_tx_all(m) == "coopsearch/mission-1/radio/tx/*"
    assert keys.radio_rx(m, 0) == "coopsearch/mission-1/radio/rx/0"
    assert keys.telemetry(m, 2) == "coopsearch/mission-1/telemetry/2"
    assert keys.telemetry_all(m) == "coopsearch/mission-1/telemetry/*"
    assert keys.control_stage(m) == "coopsearch/mission-1/control/stage"
    assert keys.control_commit(m, 1) == "coopsearch/mission-1/control/commit/1"
    assert keys.control_commit_all(m) == "coopsearch/mission-1/control/commit/*"
    assert keys.control_hello(m, 1) == "coopsearch/mission-1/control/hello/1"
    assert keys.alive(m, "netsim", 0) == "coopsearch/mission-1/alive/netsim/0"
    assert keys.alive_all(m) == "coopsearch/mission-1/alive/*/*"
    assert keys.alive_all(m, "agent") == "coopsearch/mission-1/alive/agent/*"
    assert keys.netsim_stats(m) == "coopsearch/mission-1/netsim/stats"
    assert keys.netsim_fault(m) == "coopsearch/mission-1/netsim/fault"


@pytest.mark.parametrize("name", ["", "a/b", "a*", "$x", "a b", "-a", "é", "x" * 65, 3, None,
                                  "a?b", "a#b"])
def test_invalid_missions(name):
    with pytest.raises(NetsimError, match="mission"):
        keys.validate_mission(name)


def test_ids_and_parsing():
    for bad in (-1, True, 1.0, "1"):
        with pytest.raises(NetsimError):
            keys.radio_tx("m", bad)
    with pytest.raises(NetsimError):
        keys.alive("m", "intruder", 0)
    assert keys.last_id("coopsearch/m/radio/tx/12") == 12
    for bad in ("coopsearch/m/radio/tx/x", "coopsearch/m/radio/tx/+1", "a/ 1", "a/"):
        with pytest.raises(NetsimError):
            keys.last_id(bad)
    assert keys.parse_alive("coopsearch/m/alive/agent/4") == ("agent", 4)
    with pytest.raises(NetsimError):
        keys.parse_alive("coopsearch/m/alive/ghost/4")
