"""The UAV: sans-I/O protocol state machines and the thin runner binding them to a transport."""

from .protocol import AgentProtocol, Committed
from .rounds import Decide, Send
from .sensor import LatticeSensor
from .world import AgentWorld, LatticeWorld

__all__ = ["AgentProtocol", "Committed", "Decide", "Send", "LatticeSensor", "AgentWorld", "LatticeWorld"]
