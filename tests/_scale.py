"""How much of the suite's random sampling runs: all of it, or a fraction for the quick loop.

``make test`` runs every property test with its full number of examples; ``make test-fast``
sets ``COOPSEARCH_TEST_SCALE`` below 1 to run a sample of each. Importable from every test
directory as ``_scale`` (``tests/conftest.py`` puts ``tests/`` on ``sys.path``).
"""

from __future__ import annotations

import os

__all__ = ["SCALE", "examples"]


def _scale() -> float:
    text = os.environ.get("COOPSEARCH_TEST_SCALE", "1")
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"COOPSEARCH_TEST_SCALE: expected a number in (0, 1], got {text!r}") from None
    if not 0 < value <= 1:
        raise ValueError(f"COOPSEARCH_TEST_SCALE: expected a number in (0, 1], got {value}")
    return value


#: The fraction of every property test's examples that runs.
SCALE: float = _scale()


def examples(n: int) -> int:
    """``n`` examples scaled by :data:`SCALE` (at least one)."""
    return max(1, round(n * SCALE))
