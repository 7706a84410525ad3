"""The UAV: sans-I/O protocol state machines and the thin runner binding them to a transport."""

from .links import LinkStatus
from .protocol import AgentProtocol, Committed, Phase
from .rounds import Decide, Round, Send
from .sensor import LatticeSensor
from .world import AgentWorld, LatticeWorld

__all__ = ["AgentProtocol", "Committed", "Phase", "LinkStatus", "Round", "Decide", "Send", "LatticeSensor",
           "AgentWorld", "LatticeWorld"]
