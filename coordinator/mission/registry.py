"""Running missions on this machine, so that ``coopsearch fault MISSION ...`` can find one.

A mission that spawns its processes writes ``<runtime dir>/<mission>.json`` — the router
endpoint, the coordinator's pid, the mission key (hex) and whether its parts run in containers
(``can_disconnect``) — readable by its user only (directory 0700, file 0600), and removes it
when it ends. The runtime directory is
``$COOPSEARCH_RUNTIME_DIR``, else ``$XDG_RUNTIME_DIR/coopsearch``, else
``/tmp/coopsearch-<uid>``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from coordinator.errors import CoordinatorError
from netsim.keys import validate_mission

__all__ = ["runtime_dir", "register", "unregister", "lookup", "running", "pid_alive"]


def runtime_dir() -> Path:
    """The registry directory (created 0700 if missing)."""
    base = os.environ.get("COOPSEARCH_RUNTIME_DIR")
    if base:
        d = Path(base)
    elif os.environ.get("XDG_RUNTIME_DIR"):
        d = Path(os.environ["XDG_RUNTIME_DIR"]) / "coopsearch"
    else:
        d = Path("/tmp") / f"coopsearch-{os.getuid()}"
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    if d.stat().st_uid != os.getuid() or d.stat().st_mode & 0o077:
        raise CoordinatorError(f"{d}: the mission registry must be a private directory of this user")
    return d


def register(mission: str, endpoint: str, key: bytes | None, *, can_disconnect: bool = False) -> Path:
    """Record a running mission; returns the file written. ``can_disconnect``: its parts run
    in containers that a disconnect fault can take off the network."""
    validate_mission(mission)
    path = runtime_dir() / f"{mission}.json"
    data = {"mission": mission, "endpoint": endpoint, "pid": os.getpid(),
            "key": None if key is None else key.hex(), "can_disconnect": can_disconnect}
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        json.dump(data, fh)
    return path


def unregister(mission: str) -> None:
    """Forget a mission (no error if it is not registered)."""
    try:
        (runtime_dir() / f"{mission}.json").unlink()
    except (FileNotFoundError, CoordinatorError):
        pass


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` runs on this machine (another user's counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError):  # no such pid can exist
        return False
    return True


def running() -> list[dict[str, Any]]:
    """Every registered mission whose coordinator is still alive (stale files are removed)."""
    out = []
    for path in sorted(runtime_dir().glob("*.json")):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(data, dict) and isinstance(data.get("pid"), int) and pid_alive(data["pid"]):
            out.append(data)
        else:
            path.unlink(missing_ok=True)
    return out


def lookup(mission: str) -> dict[str, Any]:
    """The record of a running mission, or a :class:`CoordinatorError` naming the known ones."""
    for data in running():
        if data.get("mission") == mission:
            return data
    names = ", ".join(d["mission"] for d in running()) or "none"
    raise CoordinatorError(f"no running mission named {mission!r} on this machine (running: {names})")
