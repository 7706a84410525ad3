"""``coopsearch view``: show a recording in rerun's viewer.

Usage::

    coopsearch view FILE.rrd                          # the desktop viewer (needs a display)
    coopsearch view FILE.rrd --web [--port PORT] [--no-browser]

``--web`` serves the recording to rerun's web viewer on 127.0.0.1 (the page on ``--port``,
default a free one), prints the URL to open and serves until Ctrl-C; it opens the URL in a
browser unless ``--no-browser`` or there is no display. The recording must be of the rerun
version coopsearch pins. Exit statuses: 0 the window was closed, 2 bad input (no such file,
not a recording, another rerun's recording, no display without ``--web``, a port in use),
1 the viewer failed, 130 Ctrl-C.
"""

from __future__ import annotations

import argparse

from coordinator.cli.app import Command, positive_int

__all__ = ["COMMANDS"]


def _configure_view(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", metavar="FILE.rrd", help="a recording written by this coopsearch's rerun")
    p.add_argument("--web", action="store_true", help="serve it to rerun's web viewer on 127.0.0.1")
    p.add_argument("--port", type=positive_int, metavar="PORT", help="--web: the page's port (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="--web: only print the URL, open no browser")


def run_view(args: argparse.Namespace) -> int:
    """``coopsearch view``: the desktop viewer, or with ``--web`` the web viewer."""
    # Imported here: `coopsearch --help` and the other subcommands never load the viewer.
    from coordinator.viewer import ViewerInputError, open_desktop, serve_web

    if not args.web and (args.port is not None or args.no_browser):
        raise ViewerInputError("--port and --no-browser go with --web")
    if args.web:
        return serve_web(args.recording, port=args.port, open_browser=not args.no_browser)
    return open_desktop(args.recording)


COMMANDS = [Command("view", "show a recording (.rrd) in rerun's desktop or web viewer", _configure_view,
                    "coordinator.cli.view_commands:run_view")]
