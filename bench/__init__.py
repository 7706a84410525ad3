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

__all__ = ["BENCHMARKS", "table"]

#: name -> importable module (imported only when that benchmark runs).
BENCHMARKS: dict[str, str] = {
    "planners": "bench.planners",
    "plane": "bench.plane",
    "distributed": "bench.distributed",
    "faults": "bench.faults",
    "transport": "bench.transport",
    "containers": "bench.containers",
    "recording": "bench.recording",
    "sweep": "bench.sweep",
    "flood": "bench.flood",
}


def table(headers: list[str], rows: list[list[str]]) -> str:
    """Rows under headers and a rule: the first column left-aligned, numbers right-aligned."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in rows]
    return "\n".join([line, sep, *body])
