"""The memory a process may plan with, and the one-line refusal above it (exit status 2).

Every command that plans estimates what its planning needs (:mod:`planners.memory`) and
compares it, before it starts, with ``--max-memory``: a size such as ``2G``, ``512M`` or plain
bytes (:func:`parse_size`), by default :data:`DEFAULT_FRACTION` of the memory available now
(:func:`available_memory`: the kernel's ``MemAvailable``, and no more than the headroom left
under this process's cgroup memory limits, v2 or v1, where any is set).
"""

from __future__ import annotations

import argparse
import os
import re
from dataclasses import dataclass
from pathlib import Path

from .errors import ScenarioError

__all__ = [
    "DEFAULT_FRACTION",
    "MemoryNeed",
    "MemoryLimit",
    "MemoryLimitError",
    "parse_size",
    "size_argument",
    "format_size",
    "meminfo_available",
    "cgroup_headroom",
    "available_memory",
    "memory_limit",
    "check_memory",
    "out_of_memory_message",
]

#: Share of the available memory a plan may take by default: the rest is for the interpreter,
#: the other processes of a mission, and what the estimate leaves out.
DEFAULT_FRACTION = 0.75

_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}
_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([KMGT]?)(?:I?B)?\s*$", re.IGNORECASE)
#: A cgroup v1 limit at or above this is "no limit" (the kernel writes a page-rounded 2^63 - 1).
_NO_LIMIT = 1 << 60


@dataclass(frozen=True)
class MemoryNeed:
    """What one command's planning needs.

    Attributes
    ----------
    bytes : int
        The estimate (an upper bound).
    what : str
        What needs it, e.g. ``"optimal for 3 UAVs at look-ahead 8"``.
    reduce : str
        What to make smaller, e.g. ``"the look-ahead or the number of UAVs"``.
    detail : str
        How the estimate splits, if it does (``"the coordinator 1.2 GiB, each of 3 agents 80.0 MiB"``).
    """

    bytes: int
    what: str
    reduce: str
    detail: str = ""


@dataclass(frozen=True)
class MemoryLimit:
    """The most a process may plan with, and where that figure came from (for the message)."""

    bytes: int
    origin: str


class MemoryLimitError(ScenarioError):
    """Planning would need more memory than the limit allows (exit status 2)."""


def parse_size(text: str) -> int:
    """Bytes of a size: ``2G``, ``1.5g``, ``512M``, ``64KiB``, ``4096`` (binary units, up to ``T``).

    Raises
    ------
    ValueError
        With the one-line reason, for anything else or a size of zero.
    """
    m = _SIZE.match(str(text))
    if m is None:
        raise ValueError(f"expected a size such as 2G, 512M or a number of bytes, got {text!r}")
    value = int(float(m.group(1)) * _UNITS[m.group(2).upper()])
    if value < 1:
        raise ValueError(f"expected a size of at least one byte, got {text!r}")
    return value


def size_argument(text: str) -> int:
    """:func:`parse_size` as an ``argparse`` type (``--max-memory SIZE``)."""
    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def format_size(n: int | float) -> str:
    """``n`` bytes for people: ``"56.7 GiB"``, ``"512.0 MiB"``, ``"900 B"``."""
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if value < 1024 or unit == "TiB":
            return f"{int(value)} B" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError("unreachable")  # pragma: no cover


def meminfo_available(text: str) -> int | None:
    """``MemAvailable`` of a ``/proc/meminfo`` text, in bytes (``None`` if absent)."""
    m = re.search(r"^MemAvailable:\s+(\d+)\s*kB", text, re.MULTILINE)
    return int(m.group(1)) * 1024 if m else None


def _read(path: Path) -> str | None:
    try:
        return path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError):
        return None


def _stat(text: str | None, key: str) -> int:
    if text is None:
        return 0
    m = re.search(rf"^{key}\s+(\d+)", text, re.MULTILINE)
    return int(m.group(1)) if m else 0


def _chain(mount: Path, inner: str) -> list[Path]:
    """The cgroup directory ``inner`` under ``mount`` and each parent up to the mount."""
    here = mount / inner.lstrip("/")
    out = []
    while True:
        if here.is_dir():
            out.append(here)
        if here == mount or mount not in here.parents:
            return out
        here = here.parent


def cgroup_headroom(self_cgroup: str, root: Path = Path("/sys/fs/cgroup")) -> int | None:
    """Bytes this process's cgroups still allow: the least ``limit - (usage - inactive file cache)``
    over the cgroup and its parents, v2 (``memory.max``) or v1 (``memory.limit_in_bytes``).

    ``self_cgroup`` is ``/proc/self/cgroup``'s text; ``None`` when no limit is set.
    """
    best: int | None = None
    for line in self_cgroup.splitlines():
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        ident, controllers, inner = parts
        if ident == "0" and controllers == "":
            for mount in (root, root / "unified"):
                if (mount / "cgroup.controllers").exists():
                    for d in _chain(mount, inner):
                        limit = (_read(d / "memory.max") or "max").strip()
                        if limit.isdigit():
                            used = int((_read(d / "memory.current") or "0").strip() or 0)
                            left = int(limit) - used + _stat(_read(d / "memory.stat"), "inactive_file")
                            best = left if best is None else min(best, left)
                    break
        elif "memory" in controllers.split(","):
            mount = root / "memory"
            for d in _chain(mount, inner) or ([mount] if mount.is_dir() else []):
                limit_text = (_read(d / "memory.limit_in_bytes") or "").strip()
                if limit_text.isdigit() and int(limit_text) < _NO_LIMIT:
                    used = int((_read(d / "memory.usage_in_bytes") or "0").strip() or 0)
                    left = int(limit_text) - used + _stat(_read(d / "memory.stat"), "total_inactive_file")
                    best = left if best is None else min(best, left)
    return None if best is None else max(0, best)


def available_memory() -> int | None:
    """Bytes this process can still use: ``MemAvailable``, within its cgroups' headroom (``None``: unknown)."""
    text = _read(Path("/proc/meminfo"))
    free = meminfo_available(text) if text is not None else None
    if free is None:
        try:
            free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            free = None
    headroom = cgroup_headroom(_read(Path("/proc/self/cgroup")) or "")
    if headroom is not None:
        free = headroom if free is None else min(free, headroom)
    return free


def memory_limit(max_memory: int | None, *, sharers: int = 1) -> MemoryLimit | None:
    """The limit a command plans under: ``--max-memory``'s bytes, else :data:`DEFAULT_FRACTION` of
    :func:`available_memory` split among ``sharers`` runs at once (``None`` when neither is known)."""
    if max_memory is not None:
        return MemoryLimit(int(max_memory), "--max-memory")
    free = available_memory()
    if free is None:
        return None
    share = f"{int(DEFAULT_FRACTION * 100)} %"
    among = f", shared by {sharers} runs at once" if sharers > 1 else ""
    return MemoryLimit(int(free * DEFAULT_FRACTION) // max(1, sharers),
                       f"--max-memory, by default {share} of the {format_size(free)} available{among}")


def check_memory(need: MemoryNeed, limit: MemoryLimit | None) -> None:
    """Refuse ``need`` above ``limit`` (nothing to check without one).

    Raises
    ------
    MemoryLimitError
        One line: the estimate, the limit and where it came from, what to reduce.
    """
    if limit is None or need.bytes <= limit.bytes:
        return
    detail = f" ({need.detail})" if need.detail else ""
    raise MemoryLimitError(f"{need.what} needs about {format_size(need.bytes)} of memory{detail}, more than the "
                           f"{format_size(limit.bytes)} allowed ({limit.origin}): reduce {need.reduce}")


def out_of_memory_message(exc: MemoryError) -> str:
    """The one line for a :class:`MemoryError` that planning met all the same."""
    detail = " ".join(str(exc).split())
    return f"out of memory{': ' + detail if detail else ''} (reduce the look-ahead or the number of UAVs)"
