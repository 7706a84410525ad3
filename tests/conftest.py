"""Shared by every test directory: the test kinds, and one import path for the helpers.

Every test is of exactly one kind, so that ``-m`` selects the suite's parts: ``unit`` (logic in
this process, no network), ``memory`` (whole missions on the in-memory network, virtual time),
``processes`` (real OS processes and Zenoh sessions). ``make test-fast`` runs the first two.

This file not being in a package, pytest (``prepend`` import mode, the default) puts its
directory, ``tests/``, on ``sys.path`` when it loads it, before any test module: so the test
modules of every directory import :mod:`_wait` (waiting for a condition instead of sleeping)
and :mod:`_scale` (how much of the random sampling runs) from this one place.
"""

from __future__ import annotations

import pytest

KINDS = ("unit", "memory", "processes", "containers")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Refuse to run a test that is not marked with exactly one kind."""
    bad = []
    for item in items:
        kinds = {m.name for m in item.iter_markers() if m.name in KINDS}
        if len(kinds) != 1:
            bad.append(f"{item.nodeid}: {sorted(kinds) or 'no kind'}")
    if bad:
        raise pytest.UsageError("every test needs exactly one of the markers " + ", ".join(KINDS) + ":\n  "
                                + "\n  ".join(bad[:20]))
