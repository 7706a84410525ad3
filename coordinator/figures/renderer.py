"""One report, one figure: :func:`render` reads what the kind needs from the report and draws it."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .lattice import draw_compare, draw_paths
from .links import draw_links, draw_returns
from .plane import draw_plane
from .report_data import FigureKind, comparison, default_kind, flight, lattice_world, link_map, plane_choice

__all__ = ["render"]


def _title(report: Mapping[str, Any]) -> str:
    what = "mission" if "centralised" in report else "simulate"
    return f"{what} {report.get('algorithm', '')}".strip()


def _paths(report: Any, out: Path, source: str) -> Path:
    return draw_paths(lattice_world(report, source), flight(report, source), out, title=_title(report))


def _compare(report: Any, out: Path, source: str) -> Path:
    return draw_compare(comparison(report, source), out, title=_title(report))


def _links(report: Any, out: Path, source: str) -> Path:
    return draw_links(link_map(report, source), out, title=_title(report))


def _returns(report: Any, out: Path, source: str) -> Path:
    return draw_returns(comparison(report, source), out, title=_title(report))


def _plane(report: Any, out: Path, source: str) -> Path:
    choice = plane_choice(report, source)
    return draw_plane(choice.scene, choice.choices, out, choice.title)


_DRAW: dict[FigureKind, Callable[[Any, Path, str], Path]] = {
    FigureKind.PATHS: _paths,
    FigureKind.COMPARE: _compare,
    FigureKind.LINKS: _links,
    FigureKind.RETURNS: _returns,
    FigureKind.PLANE: _plane,
}


def render(report: Any, path_png: str | Path, kind: FigureKind | None = None, *, source: str = "report") -> Path:
    """Draw ``report`` (parsed ``--json`` output) as ``kind`` (default: :func:`default_kind`) to a PNG.

    Raises
    ------
    ScenarioError
        The report lacks what the kind needs (names ``source`` and the key), or the PNG
        cannot be written.
    """
    chosen = default_kind(report, source) if kind is None else kind
    return _DRAW[chosen](report, Path(path_png), source)
