"""What one agent spends handling each kind of message, with caches warm and cold.

Used by :mod:`bench.distributed` to say where a distributed stage's time goes. The same
scenario flies in-process on the memory network (the identical runner and protocol code the
agent processes run); every :meth:`AgentRunner.handle` call is timed with the calling
thread's CPU clock, by message kind, less what :meth:`AgentProtocol.prepare_next` spent in it
(it runs after the call's messages are sent, off the critical path). Two passes:

``warm``
    As the code runs in one process that does nothing else — the conditions under which the
    centralised planner it is compared with runs.
``cold``
    The caches are flushed before every handler call (a sum over :data:`EVICT_MB` MiB, more
    than the machine's last-level cache; not timed). An agent process meets every message
    like this: between two of its messages the eight other processes of the mission, and
    the host's other guests, have run on the same two cores and filled their caches.

The chain protocols' critical path is then, per stage, the first agent's stage start, the
forward handlers of agents 1..N-1 and the backward handlers of agents N-2..0
(:func:`chain_critical_path_s`); best leader's two sweeps run concurrently, then the sums,
so its path is approximated the same way with sweep and sums in place of forward and
backward.
"""

from __future__ import annotations

import statistics
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["EVICT_MB", "handler_costs", "chain_critical_path_s"]

#: Flushed before every handler call of the cold pass (MiB; the VM reports a 32 MiB L3).
EVICT_MB = 64

@contextmanager
def _timed_handlers(evict: np.ndarray | None) -> Iterator[dict[str, list[float]]]:
    """Time every AgentRunner.handle call by message kind (thread CPU seconds) while active."""
    from agent.protocol import AgentProtocol
    from agent.runner import AgentRunner
    from netsim.errors import MessageError
    from netsim.messages import peek_header

    times: dict[str, list[float]] = defaultdict(list)
    original, original_prepare = AgentRunner.handle, AgentProtocol.prepare_next
    ahead = [0.0]  # prepare_next's share of the current call: after the sends, off the path

    def prepare_next(self: AgentProtocol) -> None:
        t0 = time.thread_time()
        original_prepare(self)
        ahead[0] += time.thread_time() - t0

    def handle(self: AgentRunner, channel: str, payload: bytes) -> None:
        try:
            kind = peek_header(payload).kind
        except MessageError:
            kind = channel
        if evict is not None:
            evict.sum()  # touches every line of the buffer: the caches now hold it, not us
        ahead[0] = 0.0
        t0 = time.thread_time()
        original(self, channel, payload)
        times[kind].append(time.thread_time() - t0 - ahead[0])

    AgentRunner.handle = handle  # type: ignore[method-assign]
    AgentProtocol.prepare_next = prepare_next  # type: ignore[method-assign]
    try:
        yield times
    finally:
        AgentRunner.handle = original  # type: ignore[method-assign]
        AgentProtocol.prepare_next = original_prepare  # type: ignore[method-assign]


def handler_costs(path: Path, algorithm: str, stages: int) -> dict[str, Any]:
    """Median handler CPU per message kind (seconds), warm and cold, for one protocol.

    The first pass of each kind is discarded (imports and one-off caches); the scenario at
    ``path`` flies ``stages`` stages in each measured pass.
    """
    from coordinator.mission.memory_team import run_lattice_memory_mission
    from scenario import load_scenario

    scenario = load_scenario(path, stages=stages)
    assert scenario.team is not None and scenario.lattice is not None
    field = scenario.lattice.field

    def fly() -> None:
        run_lattice_memory_mission(
            spec=scenario.spec, field=field.rows, x_min=field.x_min, positions=np.asarray(scenario.team.positions),
            algorithm=algorithm, stages=stages, comm_range=scenario.team.comm_range,
        )

    fly()  # warm-up: imports, the spacing-pair caches
    out: dict[str, Any] = {"stages": stages, "evict_mb": EVICT_MB}
    for name, evict in (("warm", None), ("cold", np.ones(EVICT_MB * 1024 * 1024 // 8))):
        with _timed_handlers(evict) as times:
            fly()
        out[name] = {k: {"median_s": statistics.median(v), "calls": len(v)} for k, v in sorted(times.items())}
    return out


def chain_critical_path_s(costs: dict[str, Any], kinds: tuple[str, str], n: int, which: str) -> float | None:
    """Handler CPU on a stage's critical path (seconds): the first agent's stage start and
    ``n - 1`` handlers of each of the protocol's two planning ``kinds`` (``which``: warm or
    cold)."""
    right, left = kinds
    c = costs.get(which, {})
    if not all(k in c for k in ("stage_start", right, left)):
        return None
    return c["stage_start"]["median_s"] + (n - 1) * (c[right]["median_s"] + c[left]["median_s"])
