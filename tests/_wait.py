"""Waiting for a condition in tests, instead of sleeping for a guessed time.

A test that needs something to have happened in another process or thread (telemetry reached
the netsim, a mission registered, a fault applied) waits for *that*, observed: a counter in
the netsim's statistics, a file, a process list. The timeout only bounds how long a test
waits, so that a hung test fails naming what it waited for instead of hanging; no test's
verdict depends on how fast the machine is. This module is the one place that polls.

Importable from every test directory as ``_wait``: ``tests/conftest.py`` puts ``tests/`` on
``sys.path``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

__all__ = ["poll_until", "wait_until"]

T = TypeVar("T")

#: Pause between two evaluations of a condition.
INTERVAL_S = 0.01


def poll_until(predicate: Callable[[], T], timeout_s: float) -> T:
    """Evaluate ``predicate()`` until it returns something truthy or ``timeout_s`` passes;
    return its last value (falsy on timeout)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(INTERVAL_S)


def wait_until(predicate: Callable[[], T], timeout_s: float, what: str | Callable[[], str]) -> T:
    """Evaluate ``predicate()`` until it returns something truthy; return that value.

    Raises
    ------
    AssertionError
        ``timed out after <timeout_s> s waiting for <what>`` if it is still falsy after
        ``timeout_s`` seconds (``what`` may be a callable, evaluated then, to say more).
    """
    value = poll_until(predicate, timeout_s)
    if not value:
        text = what() if callable(what) else what
        raise AssertionError(f"timed out after {timeout_s:g} s waiting for {text}")
    return value
