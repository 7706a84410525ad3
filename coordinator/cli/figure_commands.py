"""``coopsearch figure REPORT.json -o FIG.png [--kind KIND]``: a report drawn in the paper's style.

Registered in :data:`coordinator.cli.COMMAND_MODULES` through :data:`COMMANDS`; matplotlib is
imported only when a figure is drawn (here or by ``simulate``/``mission --figure``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from typing import Any

from coordinator.cli.app import Command
from coordinator.figures import FigureKind
from scenario import ScenarioError
from scenario.outputs import check_writable

__all__ = ["COMMANDS", "write_figure"]


def write_figure(report: Mapping[str, Any], path: str, kind: FigureKind | None = None,
                 source: str = "report") -> None:
    """Draw ``report`` as ``kind`` (default: the report's own) to the PNG ``path``."""
    from coordinator.figures import render

    render(report, path, kind, source=source)


def _load(path: str) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ScenarioError(f"cannot read the report: {exc.strerror or exc}", source=path) from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"not a JSON report (not UTF-8 text: {exc.reason})", source=path) from exc
    try:
        return json.loads(text)
    except ValueError as exc:
        line = getattr(exc, "lineno", None)
        raise ScenarioError(f"not a JSON report ({getattr(exc, 'msg', exc)})", source=path, line=line) from exc


def _kind(text: str) -> FigureKind:
    try:
        return FigureKind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"unknown kind {text!r} (choose from {', '.join(FigureKind)})") from None


def _configure_figure(p: argparse.ArgumentParser) -> None:
    p.add_argument("report", metavar="REPORT.json", help="a simulate or mission --json report (docs/formats.md)")
    p.add_argument("-o", "--output", required=True, metavar="FIG.png", help="the PNG to write")
    p.add_argument("--kind", type=_kind, metavar="KIND",
                   help=f"{', '.join(FigureKind)} (default: plane for a plane report, compare for a lattice "
                        "mission, paths for a lattice simulation)")


def _run_figure(args: argparse.Namespace) -> int:
    check_writable(args.output, "-o")
    write_figure(_load(args.report), args.output, args.kind, source=args.report)
    return 0


COMMANDS = [
    Command("figure", "draw a simulate or mission report as a paper-style figure (PNG)", _configure_figure,
            "coordinator.cli.figure_commands:_run_figure"),
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
