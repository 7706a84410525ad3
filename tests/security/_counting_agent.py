"""``coopsearch agent``, plus a JSON dump of the runner's counters when it exits.

Test instrumentation only: real-process missions do not report their agents' rejection
counters anywhere (``MissionReport.agents`` stays empty over Zenoh), so the security tests
start the agents through this wrapper. It swaps :class:`agent.runner.AgentRunner` in
:mod:`agent.main` for a subclass that remembers its instance and, after the agent returns,
writes ``{"rejected": ..., "counters": ..., "exit": rc}`` to ``$COOPSEARCH_TEST_AGENT_STATS``.

Usage: ``python tests/security/_counting_agent.py --id N --connect EP ... SCENARIO``.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

import agent.main as agent_main
from agent.runner import AgentRunner

_RUNNERS: list[AgentRunner] = []


class CountingRunner(AgentRunner):
    """An :class:`AgentRunner` that registers itself for the exit dump."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _RUNNERS.append(self)


def main(argv: list[str]) -> int:
    """Run the agent, then dump its counters (even if it failed)."""
    agent_main.AgentRunner = CountingRunner  # type: ignore[misc]  # looked up at call time
    rc = 1
    try:
        rc = agent_main.main(argv)
    finally:
        out = os.environ.get("COOPSEARCH_TEST_AGENT_STATS")
        if out:
            r = _RUNNERS[-1] if _RUNNERS else None
            stats = {"exit": rc,
                     "rejected": dict(r.rejected) if r else {},
                     "counters": dict(r.protocol.counters) if r else {},
                     "done": bool(r and r.done),
                     "shutdown_reason": r.shutdown_reason if r else ""}
            with open(out, "w", encoding="utf-8") as fh:
                json.dump(stats, fh)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
