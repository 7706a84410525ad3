"""The pair directories of spawned missions: named after their coordinator's pid, so that a
mission removes those a coordinator killed with SIGKILL left behind."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from coordinator.mission import pair_dirs


@pytest.mark.unit
def test_pair_directories_name_their_owner() -> None:
    assert pair_dirs.owner_pid("coopsearch-pairs-1234-ab_c9") == 1234
    for name in ("coopsearch-pairs-ab_c9xyz", "coopsearch-pairs-12x-ab", "coopsearch-pairs-77-", "other-1-a"):
        assert pair_dirs.owner_pid(name) is None, name
    names = ["coopsearch-pairs-10-a", "coopsearch-pairs-11-b", "coopsearch-pairs-zz", "coopsearch-docker-10-a"]
    assert pair_dirs.stale(names, alive=lambda pid: pid == 11) == ["coopsearch-pairs-10-a"]


@pytest.mark.unit
def test_a_new_pair_directory_removes_those_of_dead_coordinators(tmp_path: Path) -> None:
    """A coordinator killed with SIGKILL leaves its directory; the next one removes it, and
    keeps those of live processes and those that are not pair directories of this kind."""
    pid_max = int(Path("/proc/sys/kernel/pid_max").read_text())
    dead = tmp_path / f"coopsearch-pairs-{pid_max + 1}-x1"  # no process has that pid
    live = tmp_path / f"coopsearch-pairs-{os.getppid()}-x2"
    old = tmp_path / "coopsearch-pairs-x3y4z5"
    for d in (dead, live, old):
        d.mkdir()
        (d / "pairs.npy").write_bytes(b"x")
    mine = Path(pair_dirs.make_pair_dir(str(tmp_path)))
    assert mine.name.startswith(f"coopsearch-pairs-{os.getpid()}-")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, old.name, mine.name])
