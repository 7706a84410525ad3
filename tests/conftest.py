"""Every test is of exactly one kind, so that ``-m`` selects the suite's parts.

``unit``: logic in this process, no network; ``memory``: whole missions on the in-memory network
(virtual time); ``processes``: real OS processes and Zenoh sessions. ``make test-fast`` runs the
first two.
"""

from __future__ import annotations

import pytest

KINDS = ("unit", "memory", "processes")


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
