"""Paper-style figures of ``simulate`` and ``mission`` reports, and of sweeps (matplotlib, headless).

:mod:`coordinator.figures.report_data`
    What each figure needs, read and checked from a report's JSON (no matplotlib).
:mod:`coordinator.figures.style`
    The backend, colours, the lattice field image, saving.
:mod:`coordinator.figures.lattice`
    ``paths`` (Figures 8, 10) and ``compare`` (decentralised against centralised).
:mod:`coordinator.figures.links`
    ``links`` (link state per stage) and ``returns``.
:mod:`coordinator.figures.plane`
    ``plane`` (Figures 3-5, 9).
:mod:`coordinator.figures.renderer`
    :func:`render`: a report to the PNG of one kind.
:mod:`coordinator.figures.sweep_data`
    The statistics of a sweep's table of runs (no matplotlib).
:mod:`coordinator.figures.sweep`
    :func:`~coordinator.figures.sweep.plot_sweep`: a sweep's table of runs to one PNG of panels.

Importing this package loads no matplotlib; :func:`render` does, on first use.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .report_data import FigureKind, default_kind

__all__ = ["FigureKind", "default_kind", "render"]


def render(report: Any, path_png: str | Path, kind: FigureKind | None = None, *, source: str = "report") -> Path:
    """:func:`coordinator.figures.renderer.render`, importing matplotlib only now."""
    from .renderer import render as _render

    return _render(report, path_png, kind, source=source)
