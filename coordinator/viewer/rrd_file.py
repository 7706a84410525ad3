"""An ``.rrd`` recording's header: which rerun wrote it, and whether this viewer can show it.

Every ``.rrd`` file starts with a 12-byte stream header::

    bytes 0..3   magic        b"RRF2" (b"RRF0" and b"RRF1" were used before rerun 0.23)
    bytes 4..7   version      major, minor, patch, meta of the rerun that wrote the file
    bytes 8..11  options      compression (0 off, 1 LZ4), serializer (2 protobuf), 0, 0

The meta byte tags pre-releases: ``10NNNNNN`` is ``-alpha.N``, ``11NNNNNN`` ``-alpha.N+dev``,
``01NNNNNN`` ``-rc.N`` and ``00000000`` a release (so 0.46.1 writes ``00 2e 01 00``). A version
of all zeros stands for 0.2.0, which wrote no version.

Recordings are shown by the viewer of the rerun that wrote them: coopsearch pins one
rerun-sdk, and :func:`check_recording` refuses a recording of any other version, naming both.
:func:`parse_header` and :func:`version_problem` do no I/O.
"""

from __future__ import annotations

import enum
import importlib.metadata
import re
from dataclasses import dataclass
from pathlib import Path

from coordinator.viewer.errors import ViewerInputError

__all__ = [
    "RRD_MAGIC",
    "OLD_RRD_MAGICS",
    "HEADER_SIZE",
    "Prerelease",
    "Compression",
    "RerunVersion",
    "RrdHeader",
    "HeaderProblem",
    "RrdHeaderError",
    "parse_header",
    "read_header",
    "viewer_version",
    "version_problem",
    "check_recording",
]

RRD_MAGIC = b"RRF2"
OLD_RRD_MAGICS = (b"RRF0", b"RRF1")
HEADER_SIZE = 12

#: The distribution whose ``rerun`` binary views recordings (pinned in pyproject.toml).
RERUN_DISTRIBUTION = "rerun-sdk"

_TAG_MASK = 0b1100_0000
_VALUE_MASK = 0b0011_1111


class Prerelease(enum.Enum):
    """The meta byte's tag (its two high bits)."""

    RELEASE = 0b0000_0000
    RC = 0b0100_0000
    ALPHA = 0b1000_0000
    DEV_ALPHA = 0b1100_0000


class Compression(enum.IntEnum):
    """How the recording's messages are compressed (the first options byte)."""

    OFF = 0
    LZ4 = 1


#: The one serializer rerun writes now (1 was MessagePack, removed).
PROTOBUF_SERIALIZER = 2


@dataclass(frozen=True)
class RerunVersion:
    """A rerun version as an ``.rrd`` header encodes it: ``major.minor.patch[-alpha.N[+dev]|-rc.N]``."""

    major: int
    minor: int
    patch: int
    prerelease: Prerelease = Prerelease.RELEASE
    build: int = 0

    @classmethod
    def from_bytes(cls, data: bytes) -> RerunVersion:
        """From the header's four version bytes."""
        if len(data) != 4:
            raise ValueError(f"a rerun version is 4 bytes, got {len(data)}")
        if data == bytes(4):
            return cls(0, 2, 0)
        major, minor, patch, meta = data
        tag = Prerelease(meta & _TAG_MASK)
        return cls(major, minor, patch, tag, 0 if tag is Prerelease.RELEASE else meta & _VALUE_MASK)

    def to_bytes(self) -> bytes:
        """The header's four version bytes."""
        meta = 0 if self.prerelease is Prerelease.RELEASE else self.prerelease.value | (self.build & _VALUE_MASK)
        return bytes((self.major, self.minor, self.patch, meta))

    @classmethod
    def parse(cls, text: str) -> RerunVersion:
        """From a version string: ``0.46.1``, ``0.47.0-rc.2``, ``0.47.0-alpha.1+dev``, or a
        Python package's spelling of the same (``0.47.0rc2``, ``0.47.0a1``)."""
        m = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)(?:-?(alpha|a|rc)\.?(\d+)(\+dev)?)?", text.strip())
        if m is None:
            raise ValueError(f"not a rerun version: {text!r}")
        major, minor, patch = (int(g) for g in m.group(1, 2, 3))
        if m.group(4) is None:
            return cls(major, minor, patch)
        if m.group(4) == "rc":
            tag = Prerelease.RC
        else:
            tag = Prerelease.DEV_ALPHA if m.group(6) else Prerelease.ALPHA
        return cls(major, minor, patch, tag, int(m.group(5)))

    @property
    def release(self) -> tuple[int, int, int]:
        """``(major, minor, patch)``: what orders two versions (a pre-release precedes its release)."""
        return (self.major, self.minor, self.patch)

    def __str__(self) -> str:
        base = f"{self.major}.{self.minor}.{self.patch}"
        suffix = {
            Prerelease.RELEASE: "",
            Prerelease.RC: f"-rc.{self.build}",
            Prerelease.ALPHA: f"-alpha.{self.build}",
            Prerelease.DEV_ALPHA: f"-alpha.{self.build}+dev",
        }[self.prerelease]
        return base + suffix


@dataclass(frozen=True)
class RrdHeader:
    """What an ``.rrd`` file's first 12 bytes say."""

    version: RerunVersion
    compression: Compression


class HeaderProblem(enum.Enum):
    """Why a file's first bytes are not a header this viewer reads."""

    EMPTY = "empty file, not an .rrd recording"
    NOT_RRD = "not an .rrd recording"
    OLD_FORMAT = "an .rrd recording of a rerun older than 0.23"
    TRUNCATED = "truncated .rrd header"
    BAD_OPTIONS = "unreadable .rrd header"


class RrdHeaderError(ValueError):
    """A file's first bytes are not an ``.rrd`` header; ``problem`` says why, the message says more."""

    def __init__(self, problem: HeaderProblem, detail: str = "") -> None:
        super().__init__(f"{problem.value} ({detail})" if detail else problem.value)
        self.problem = problem


def parse_header(data: bytes) -> RrdHeader:
    """The header at the start of ``data`` (a file's first :data:`HEADER_SIZE` bytes or more).

    Raises
    ------
    RrdHeaderError
        With the :class:`HeaderProblem`: empty, wrong magic, pre-0.23 magic, fewer than 12
        bytes, options this format does not have.
    """
    if not data:
        raise RrdHeaderError(HeaderProblem.EMPTY)
    magic = bytes(data[: len(RRD_MAGIC)])
    if magic in OLD_RRD_MAGICS:
        raise RrdHeaderError(HeaderProblem.OLD_FORMAT, f"magic {magic.decode()}")
    if not RRD_MAGIC.startswith(magic):
        raise RrdHeaderError(HeaderProblem.NOT_RRD, f"it starts with {magic.hex(' ')}, not {RRD_MAGIC.decode()}")
    if len(data) < HEADER_SIZE:
        raise RrdHeaderError(HeaderProblem.TRUNCATED, f"{len(data)} of {HEADER_SIZE} bytes")
    compression, serializer, *reserved = data[8:HEADER_SIZE]
    if compression not in set(Compression):
        raise RrdHeaderError(HeaderProblem.BAD_OPTIONS, f"unknown compression {compression}")
    if serializer != PROTOBUF_SERIALIZER:
        raise RrdHeaderError(HeaderProblem.BAD_OPTIONS, f"unknown serializer {serializer}")
    if any(reserved):
        raise RrdHeaderError(HeaderProblem.BAD_OPTIONS, f"reserved bytes {bytes(reserved).hex(' ')}")
    return RrdHeader(RerunVersion.from_bytes(bytes(data[4:8])), Compression(compression))


def read_header(path: str | Path) -> RrdHeader:
    """The header of the file at ``path``.

    Raises
    ------
    OSError
        The file cannot be opened or read.
    RrdHeaderError
        It does not start with an ``.rrd`` header.
    """
    with open(path, "rb") as f:
        return parse_header(f.read(HEADER_SIZE))


def viewer_version() -> RerunVersion:
    """The version of the installed rerun-sdk, whose ``rerun`` binary views recordings."""
    return RerunVersion.parse(importlib.metadata.version(RERUN_DISTRIBUTION))


def version_problem(recorded: RerunVersion, viewer: RerunVersion, path: str = "FILE") -> str | None:
    """Why the viewer of version ``viewer`` does not show a recording by ``recorded``, or None."""
    if recorded == viewer:
        return None
    older = recorded.release < viewer.release or (
        recorded.release == viewer.release and recorded.prerelease is not Prerelease.RELEASE)
    if older:
        return (f"recorded by rerun {recorded}, but coopsearch views with rerun {viewer} (pinned): "
                f"convert it with `rerun rrd migrate {path}`")
    return f"recorded by rerun {recorded}, newer than coopsearch's rerun {viewer} (pinned): view it with rerun {recorded}"


def check_recording(path: str | Path) -> RrdHeader:
    """The header of the recording at ``path``, if this coopsearch's viewer can show it.

    Raises
    ------
    ViewerInputError
        One line naming ``path``: no such file, not a file, unreadable, not an ``.rrd``
        recording, or a recording of another rerun version (both versions named).
    """
    p = Path(path)
    if not p.exists():
        raise ViewerInputError(f"{path}: no such file")
    if p.is_dir():
        raise ViewerInputError(f"{path}: is a directory, not an .rrd recording")
    try:
        header = read_header(p)
    except OSError as exc:
        raise ViewerInputError(f"{path}: cannot read it: {exc.strerror or exc}") from exc
    except RrdHeaderError as exc:
        raise ViewerInputError(f"{path}: {exc}") from exc
    problem = version_problem(header.version, viewer_version(), str(path))
    if problem is not None:
        raise ViewerInputError(f"{path}: {problem}")
    return header
