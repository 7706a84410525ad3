"""The temporary directory a spawned mission shares its agents' precomputed lattice pairs in.

Each is named ``coopsearch-pairs-<pid>-<random>`` after the coordinator process that made it.
The coordinator removes its own when the mission ends, however it ends (Ctrl-C and SIGTERM
included); one killed with SIGKILL cannot, so every spawned mission first removes the
directories whose owner process is gone.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterable

from .registry import pid_alive

__all__ = ["PREFIX", "owner_pid", "stale", "remove_stale", "make_pair_dir"]

PREFIX = "coopsearch-pairs-"


def owner_pid(name: str) -> int | None:
    """The pid in a pair directory's name, or ``None`` if the name is not one of ours."""
    if not name.startswith(PREFIX):
        return None
    pid, sep, rest = name[len(PREFIX):].partition("-")
    if not sep or not rest or not pid.isdigit():
        return None
    return int(pid)


def stale(names: Iterable[str], alive: Callable[[int], bool]) -> list[str]:
    """The pair directories among ``names`` whose owner process is not ``alive``."""
    out = []
    for name in names:
        pid = owner_pid(name)
        if pid is not None and not alive(pid):
            out.append(name)
    return sorted(out)


def remove_stale(directory: str | None = None) -> list[str]:
    """Remove this user's pair directories in ``directory`` (default: the temporary one) whose
    owner process is gone; returns their paths."""
    base = directory or tempfile.gettempdir()
    try:
        names = [e.name for e in os.scandir(base) if e.name.startswith(PREFIX) and e.is_dir(follow_symlinks=False)
                 and e.stat(follow_symlinks=False).st_uid == os.getuid()]
    except OSError:
        return []
    removed = []
    for name in stale(names, pid_alive):
        path = os.path.join(base, name)
        shutil.rmtree(path, ignore_errors=True)
        removed.append(path)
    return removed


def make_pair_dir(directory: str | None = None) -> str:
    """A new pair directory owned by this process, after removing the stale ones."""
    remove_stale(directory)
    return tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-", dir=directory)
