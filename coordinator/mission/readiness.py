"""Waiting for a team to come up, in words: what it waits for, and what never came.

A team's start-up has three steps, each a :class:`Phase`: the netsim's router answers, every
agent's liveliness token is there, every agent has said Hello. While one lasts, the team hands a
:class:`Waiting` to whoever shows progress (a live line on a terminal); when it times out, the
error names the agents missing (:func:`not_ready_message`) and, from the netsim's statistics,
the ones whose messages it refused for their MAC (:func:`key_differs`). Pure functions.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

__all__ = ["Phase", "Waiting", "id_ranges", "not_ready_message", "refused_for_mac", "key_differs"]

#: What :func:`key_differs` adds for each missing agent whose MACs the netsim refused.
KEY_DIFFERS = "the netsim refused its messages for their MAC: its key differs"


class Phase(StrEnum):
    """A step of a team's start-up."""

    ROUTER = "router"  # the netsim's router does not answer yet
    UP = "up"  # agents whose liveliness token is not there yet
    HELLO = "hello"  # agents up that have not said Hello


def id_ranges(ids: Iterable[int]) -> str:
    """``[0, 1, 2, 5, 7, 8]`` as ``"0-2, 5, 7, 8"`` (runs of three or more as ranges)."""
    out: list[str] = []
    run: list[int] = []
    for i in sorted(set(ids)):
        if run and i != run[-1] + 1:
            out.append(_run_text(run))
            run = []
        run.append(i)
    if run:
        out.append(_run_text(run))
    return ", ".join(out)


def _run_text(run: list[int]) -> str:
    if len(run) >= 3:
        return f"{run[0]}-{run[-1]}"
    return ", ".join(str(i) for i in run)


def _agents(ids: Sequence[int]) -> str:
    return f"agent {ids[0]}" if len(ids) == 1 else f"agents {id_ranges(ids)}"


@dataclass(frozen=True)
class Waiting:
    """What a team's start-up is waiting for right now.

    Attributes
    ----------
    phase : Phase
    missing : tuple of int
        The agents it waits for (none while waiting for the router).
    n_agents : int
    elapsed_s, timeout_s : float
        Since the start-up began, and how long it may take.
    endpoint : str
        The netsim's router.
    """

    phase: Phase
    missing: tuple[int, ...]
    n_agents: int
    elapsed_s: float
    timeout_s: float
    endpoint: str = ""

    def line(self) -> str:
        """One line for a terminal, e.g. ``waiting for agents 1, 4 to come up (5 of 7 up; 12 s of 60 s)``."""
        clock = f"{self.elapsed_s:.0f} s of {self.timeout_s:.0f} s"
        if self.phase is Phase.ROUTER:
            return f"waiting for the netsim's router at {self.endpoint} ({clock})"
        done = self.n_agents - len(self.missing)
        if self.phase is Phase.UP:
            return f"waiting for {_agents(self.missing)} to come up ({done} of {self.n_agents} up; {clock})"
        return f"waiting for {_agents(self.missing)} to say Hello ({done} of {self.n_agents} did; {clock})"


def not_ready_message(phase: Phase, missing: Sequence[int], timeout_s: float) -> str:
    """The error of a start-up that timed out in ``phase``, naming the agents it waited for."""
    if phase is Phase.ROUTER:
        return f"the netsim's router did not answer within {timeout_s:.0f} s"
    if phase is Phase.UP:
        return f"{_agents(missing)} did not come up within {timeout_s:.0f} s (no liveliness token)"
    return f"{_agents(missing)} did not say Hello within {timeout_s:.0f} s (up, but no Hello the coordinator accepted)"


def refused_for_mac(missing: Iterable[int], stats: Mapping[str, Any]) -> list[int]:
    """The agents of ``missing`` whose messages the netsim refused for their MAC, by its
    statistics' ``refused_by_sender`` (agent id as a string -> count)."""
    refused = stats.get("refused_by_sender", {})
    if not isinstance(refused, Mapping):
        return []
    out = []
    for i in missing:
        count = refused.get(str(i), 0)
        if isinstance(count, int | float) and count > 0:
            out.append(int(i))
    return sorted(out)


def key_differs(message: str, missing: Iterable[int], stats: Mapping[str, Any]) -> str:
    """``message``, plus for each missing agent whose MACs the netsim refused: its key differs."""
    named = refused_for_mac(missing, stats)
    return "; ".join([message, *(f"agent {i}: {KEY_DIFFERS}" for i in named)])
