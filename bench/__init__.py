"""Benchmarks: ``make bench`` (``python -m bench``) runs every module registered below.

A benchmark module provides

* ``TITLE: str`` — one line shown above its tables;
* ``run(quick: bool) -> dict`` — measures and returns a JSON-serialisable result;
* ``render(result: dict) -> str`` — the readable tables of that result.

``bench/__main__.py`` prints ``render(result)`` and writes the result to
``bench/results/<name>.json`` (gitignored). Adding a benchmark is one line in
:data:`BENCHMARKS`.
"""

from __future__ import annotations

__all__ = ["BENCHMARKS"]

#: name -> importable module (imported only when that benchmark runs).
BENCHMARKS: dict[str, str] = {
    "planners": "bench.planners",
    "plane": "bench.plane",
    "distributed": "bench.distributed",
    "faults": "bench.faults",
}
