"""Real-process missions for the fault tests: start ``coopsearch mission --json`` as a
subprocess, collect its report, and make sure none of its processes outlive it."""

from __future__ import annotations

import json
import os
import secrets
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from _faults_common import random_field, write_faults, write_scenario
from _wait import poll_until

from planners import LatticeSpec

#: The child modules a mission spawns (what a stray process would be running).
CHILD_MODULES = ("agent.main", "netsim.relay")


def coopsearch() -> list[str]:
    """The console script next to this interpreter (else ``python -m coordinator.cli``)."""
    script = Path(sys.executable).with_name("coopsearch")
    return [str(script)] if script.exists() else [sys.executable, "-m", "coordinator.cli"]


def mission_name(tag: str) -> str:
    """A fresh mission name: it marks every process of the mission on its command line."""
    return f"tf{tag}{secrets.token_hex(3)}"


def lattice_files(directory: Path, n: int, *, stages: int, lookahead: int = 3, seed: int = 0,
                  comm_range: float | None = None) -> Path:
    """A lattice scenario of ``n`` UAVs spaced 3 apart (band (1, 5), U = -2..2); its TOML path."""
    spec = LatticeSpec(lookahead=lookahead, min_separation=1, max_separation=5)
    positions = [4 + 3 * i for i in range(n)]
    field = random_field(seed, (stages + lookahead + 1, positions[-1] + 8))
    return write_scenario(directory, positions=positions, spec=spec, field=field, stages=stages,
                          comm_range=comm_range)


def processes_of(mission: str) -> list[tuple[int, str]]:
    """``(pid, command line)`` of live child processes (agent, netsim) of ``mission``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
            status = (d / "status").read_text()
        except OSError:
            continue
        if "State:\tZ" in status:
            continue  # a zombie is dead; its parent merely has not reaped it yet
        words = [a.decode(errors="replace") for a in argv if a]
        if mission in words and any(m in words for m in CHILD_MODULES):
            out.append((int(d.name), " ".join(words)))
    return out


class MissionRun:
    """One ``coopsearch mission ... --json`` subprocess; use as a context manager (cleans up)."""

    def __init__(self, scenario: Path, *, stages: int, deadline_s: float = 1.0, period_s: float | None = None,
                 faults: list[dict[str, Any]] | None = None, seed: int = 0, algorithm: str = "optimal",
                 tag: str = "", runtime_dir: Path | None = None, workdir: Path | None = None) -> None:
        self.mission = mission_name(tag)
        self.argv = [*coopsearch(), "mission", str(scenario), "--json", "--stages", str(stages),
                     "--deadline", repr(deadline_s), "--seed", str(seed), "--algorithm", algorithm,
                     "--mission", self.mission]
        if period_s is not None:
            self.argv += ["--period", repr(period_s)]
        if faults:
            path = write_faults((workdir or scenario.parent) / f"{self.mission}.faults.toml", faults)
            self.argv += ["--faults", str(path)]
        self.env = dict(os.environ)
        if runtime_dir is not None:
            self.env["COOPSEARCH_RUNTIME_DIR"] = str(runtime_dir)
        self.proc: subprocess.Popen | None = None
        self.stdout = ""
        self.stderr = ""

    def start(self) -> MissionRun:
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=self.env)
        return self

    def wait(self, timeout_s: float = 90.0) -> dict[str, Any]:
        """Wait for the mission; its JSON report (AssertionError with stderr if it failed)."""
        assert self.proc is not None
        self.stdout, self.stderr = self.proc.communicate(timeout=timeout_s)
        assert self.proc.returncode == 0, f"mission exited {self.proc.returncode}: {self.stderr[-2000:]}"
        return json.loads(self.stdout)

    def stray(self, grace_s: float = 3.0) -> list[tuple[int, str]]:
        """Child processes of this mission still alive ``grace_s`` after it ended (the
        mission reaps its children before it exits: normally none, at once)."""
        left: list[tuple[int, str]] = []

        def gone() -> bool:
            left[:] = processes_of(self.mission)
            return not left

        poll_until(gone, grace_s)
        return left

    def cleanup(self) -> None:
        """Kill the mission process and any of its children still alive (by pid)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            try:
                self.proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        for pid, _ in processes_of(self.mission):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def __enter__(self) -> MissionRun:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.cleanup()


def gaps_ok(report: dict[str, Any], lo: float = 1, hi: float = 5) -> bool:
    """Every spacing of the flown trajectory strictly inside (lo, hi), recomputed."""
    traj = np.asarray(report["trajectory"])
    gaps = np.diff(traj, axis=1)
    return bool(((gaps > lo) & (gaps < hi)).all())
