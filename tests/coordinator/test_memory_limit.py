"""``--max-memory``: sizes, the machine's available memory and cgroup limits, and the refusal."""

from __future__ import annotations

from pathlib import Path

import pytest

from scenario import memory
from scenario.memory import (
    MemoryLimit,
    MemoryLimitError,
    MemoryNeed,
    cgroup_headroom,
    check_memory,
    format_size,
    meminfo_available,
    memory_limit,
    parse_size,
)

pytestmark = pytest.mark.unit


@pytest.mark.parametrize(("text", "size"), [
    ("2G", 2 << 30), ("512M", 512 << 20), ("1.5g", 3 << 29), ("64KiB", 64 << 10), ("4096", 4096), ("1T", 1 << 40),
    (" 3 MB ", 3 << 20),
])
def test_sizes(text: str, size: int) -> None:
    assert parse_size(text) == size


@pytest.mark.parametrize("text", ["", "12X", "G", "-1G", "0", "1.5.2M", "2 GB extra"])
def test_bad_sizes_say_what_is_expected(text: str) -> None:
    with pytest.raises(ValueError, match="expected a size"):
        parse_size(text)


def test_sizes_for_people() -> None:
    assert [format_size(n) for n in (900, 1536, 56.7 * 2**30)] == ["900 B", "1.5 KiB", "56.7 GiB"]


def test_meminfo() -> None:
    text = "MemTotal:       24000000 kB\nMemFree:         1000 kB\nMemAvailable:   22000000 kB\n"
    assert meminfo_available(text) == 22000000 * 1024
    assert meminfo_available("MemTotal: 1 kB\n") is None


def _write(directory: Path, **files: str) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (directory / name.replace("_", ".", 1)).write_text(text)


def test_cgroup_v2_headroom_is_the_least_along_the_path(tmp_path: Path) -> None:
    _write(tmp_path, cgroup_controllers="memory\n")
    _write(tmp_path / "app", memory_max="max\n", memory_current="100\n")
    _write(tmp_path / "app" / "job", memory_max=f"{4 << 30}\n", memory_current=f"{3 << 30}\n",
           memory_stat=f"anon 1\ninactive_file {1 << 30}\n")
    # 4 GiB limit, 3 GiB used of which 1 GiB is file cache the kernel can drop: 2 GiB left.
    assert cgroup_headroom("0::/app/job\n", tmp_path) == 2 << 30
    _write(tmp_path / "app", memory_max=f"{1 << 30}\n", memory_current=f"{512 << 20}\n")
    assert cgroup_headroom("0::/app/job\n", tmp_path) == 512 << 20


def test_cgroup_v1_and_no_limit(tmp_path: Path) -> None:
    _write(tmp_path / "memory", memory_limit_in_bytes="9223372036854771712\n", memory_usage_in_bytes="5\n")
    assert cgroup_headroom("4:memory:/elsewhere\n0::/\n", tmp_path) is None
    _write(tmp_path / "memory", memory_limit_in_bytes=f"{2 << 30}\n", memory_usage_in_bytes=f"{1 << 30}\n",
           memory_stat="total_inactive_file 0\n")
    assert cgroup_headroom("4:memory:/elsewhere\n", tmp_path) == 1 << 30


def test_the_default_limit_is_a_share_of_the_available_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(memory, "available_memory", lambda: 8 << 30)
    limit = memory_limit(None)
    assert limit is not None and limit.bytes == 6 << 30 and "75 %" in limit.origin and "8.0 GiB" in limit.origin
    assert memory_limit(None, sharers=2).bytes == 3 << 30  # type: ignore[union-attr]
    assert memory_limit(1 << 20) == MemoryLimit(1 << 20, "--max-memory")
    monkeypatch.setattr(memory, "available_memory", lambda: None)
    assert memory_limit(None) is None


def test_a_need_above_the_limit_is_refused_in_one_line() -> None:
    need = MemoryNeed(3 << 30, "optimal for 3 UAVs", "the look-ahead or the number of UAVs", "each agent 1.0 GiB")
    check_memory(need, MemoryLimit(4 << 30, "--max-memory"))
    check_memory(need, None)
    with pytest.raises(MemoryLimitError) as err:
        check_memory(need, MemoryLimit(1 << 30, "--max-memory"))
    assert str(err.value) == ("optimal for 3 UAVs needs about 3.0 GiB of memory (each agent 1.0 GiB), more than the "
                              "1.0 GiB allowed (--max-memory): reduce the look-ahead or the number of UAVs")
    assert err.value.exit_status == 2
