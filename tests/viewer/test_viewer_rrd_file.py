"""An .rrd file's header: real files written by rerun's SDK, and crafted bad ones, each refused
by ``coopsearch view`` with exit status 2 and one line."""

from __future__ import annotations

from pathlib import Path

import pytest
from _cli import one_line_error, run

from coordinator.viewer import rrd_file
from coordinator.viewer.errors import ViewerInputError
from coordinator.viewer.rrd_file import (
    HEADER_SIZE,
    Compression,
    HeaderProblem,
    Prerelease,
    RerunVersion,
    RrdHeaderError,
    check_recording,
    parse_header,
    read_header,
    version_problem,
    viewer_version,
)

pytestmark = pytest.mark.unit

PINNED = RerunVersion(0, 46, 1)
#: Compression LZ4, serializer protobuf, reserved zeros: what the SDK writes.
OPTIONS = bytes((1, 2, 0, 0))


def header(version: bytes, options: bytes = OPTIONS, magic: bytes = b"RRF2") -> bytes:
    return magic + version + options


def test_the_installed_viewer_is_the_pinned_one() -> None:
    assert viewer_version() == PINNED


def test_a_recording_of_the_sdk_starts_with_its_version(recording: Path) -> None:
    raw = recording.read_bytes()[:HEADER_SIZE]
    assert raw[:8] == bytes.fromhex("52 52 46 32 00 2e 01 00")
    parsed = read_header(recording)
    assert parsed.version == PINNED and str(parsed.version) == "0.46.1"
    assert parsed.compression is Compression.LZ4
    assert check_recording(recording) == parsed


@pytest.mark.parametrize(("version", "text"), [
    (RerunVersion(0, 46, 1), "0.46.1"),
    (RerunVersion(1, 2, 3, Prerelease.RC, 4), "1.2.3-rc.4"),
    (RerunVersion(0, 47, 0, Prerelease.ALPHA, 63), "0.47.0-alpha.63"),
    (RerunVersion(0, 47, 0, Prerelease.DEV_ALPHA, 1), "0.47.0-alpha.1+dev"),
])
def test_a_version_survives_its_four_bytes_and_its_text(version: RerunVersion, text: str) -> None:
    assert RerunVersion.from_bytes(version.to_bytes()) == version
    assert str(version) == text and RerunVersion.parse(text) == version


def test_version_bytes_are_major_minor_patch_meta() -> None:
    assert RerunVersion.from_bytes(bytes((0, 46, 1, 0))) == PINNED
    assert RerunVersion.from_bytes(bytes((1, 2, 3, 0b0100_0101))) == RerunVersion(1, 2, 3, Prerelease.RC, 5)
    assert RerunVersion.from_bytes(bytes(4)) == RerunVersion(0, 2, 0)  # before rerun wrote a version
    assert RerunVersion.parse("0.47.0rc2") == RerunVersion(0, 47, 0, Prerelease.RC, 2)
    with pytest.raises(ValueError):
        RerunVersion.parse("0.46")


@pytest.mark.parametrize(("data", "problem"), [
    (b"", HeaderProblem.EMPTY),
    (b"RRF", HeaderProblem.TRUNCATED),
    (b"RRF2\x00\x2e", HeaderProblem.TRUNCATED),
    (b"PK\x03\x04 a zip file", HeaderProblem.NOT_RRD),
    (b"\x89PNG\r\n\x1a\n0000", HeaderProblem.NOT_RRD),
    (header(bytes((0, 20, 0, 0)), magic=b"RRF1"), HeaderProblem.OLD_FORMAT),
    (header(bytes((0, 46, 1, 0)), bytes((9, 2, 0, 0))), HeaderProblem.BAD_OPTIONS),
    (header(bytes((0, 46, 1, 0)), bytes((1, 1, 0, 0))), HeaderProblem.BAD_OPTIONS),
    (header(bytes((0, 46, 1, 0)), bytes((1, 2, 0, 7))), HeaderProblem.BAD_OPTIONS),
])
def test_bad_headers_are_named(data: bytes, problem: HeaderProblem) -> None:
    with pytest.raises(RrdHeaderError) as exc:
        parse_header(data)
    assert exc.value.problem is problem


def test_only_the_pinned_version_is_shown() -> None:
    assert version_problem(PINNED, PINNED) is None
    older = version_problem(RerunVersion(0, 45, 0), PINNED, "a.rrd")
    assert older is not None and "0.45.0" in older and "0.46.1" in older and "rerun rrd migrate a.rrd" in older
    newer = version_problem(RerunVersion(0, 47, 0), PINNED)
    assert newer is not None and "0.47.0" in newer and "0.46.1" in newer and "migrate" not in newer
    rc = version_problem(RerunVersion(0, 46, 1, Prerelease.RC, 1), PINNED)
    assert rc is not None and "migrate" in rc


# --- through the command line -------------------------------------------------------


def _write(tmp_path: Path, data: bytes) -> Path:
    path = tmp_path / "bad.rrd"
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(("data", "expected"), [
    (header(bytes((0, 45, 0, 0))), ["recorded by rerun 0.45.0", "rerun 0.46.1", "rerun rrd migrate"]),
    (header(bytes((0, 47, 2, 0))), ["recorded by rerun 0.47.2", "rerun 0.46.1"]),
    (header(bytes((0, 46, 1, 0b1000_0011))), ["recorded by rerun 0.46.1-alpha.3", "rerun 0.46.1"]),
    (header(bytes((0, 20, 0, 0)), magic=b"RRF1"), ["older than 0.23"]),
    (b"\x00\xffgarbage, not a recording at all", ["not an .rrd recording", "00 ff 67 61"]),
    (b"", ["empty file"]),
    (b"RRF2\x00", ["truncated .rrd header", "5 of 12 bytes"]),
])
def test_view_refuses_a_bad_recording_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                   data: bytes, expected: list[str]) -> None:
    path = _write(tmp_path, data)
    for argv in (["view", path], ["view", path, "--web", "--no-browser"]):
        code, out, err = run(capsys, *argv)
        line = one_line_error(err)
        assert code == 2 and out == ""
        assert line.startswith(f"coopsearch: error: {path}: ")
        for text in expected:
            assert text in line, line


def test_view_refuses_a_missing_file_and_a_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "view", tmp_path / "missing.rrd")
    assert code == 2 and one_line_error(err) == f"coopsearch: error: {tmp_path / 'missing.rrd'}: no such file"
    code, _, err = run(capsys, "view", tmp_path, "--web")
    assert code == 2 and "is a directory" in one_line_error(err)


def test_view_refuses_an_unreadable_file(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path, header(bytes((0, 46, 1, 0))))

    def denied(*args: object, **kwargs: object) -> None:
        raise PermissionError(13, "Permission denied", str(path))

    # Root reads files whatever their mode: refuse the read itself.
    monkeypatch.setattr(rrd_file, "open", denied, raising=False)
    with pytest.raises(ViewerInputError):
        check_recording(path)
    code, _, err = run(capsys, "view", path)
    assert code == 2 and one_line_error(err) == f"coopsearch: error: {path}: cannot read it: Permission denied"
