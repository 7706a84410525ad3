"""Launch and supervise the processes of a mission: the netsim (router) and N agents.

Every child is started with :mod:`subprocess` (never forked from a process holding a
Zenoh session), with ``--watch-stdin`` and a pipe on its stdin: if this process dies,
the pipe closes and the child exits. :meth:`Processes.stop` closes the pipes, waits,
then terminates and finally kills whatever is left, so no process outlives the mission
(on success, failure, or Ctrl-C).
"""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from coordinator.errors import CoordinatorError

__all__ = ["LaunchError", "Child", "Processes"]


class LaunchError(CoordinatorError):
    """A child process could not be started or did not become ready."""


@dataclass
class Child:
    """One supervised child process."""

    name: str
    proc: subprocess.Popen
    stderr_tail: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return int(self.proc.pid)


def _python_cmd(module: str, args: Sequence[str]) -> list[str]:
    return [sys.executable, "-m", module, *args]


class Processes:
    """The children of one mission.

    Parameters
    ----------
    env : dict, optional
        Extra environment for every child.
    """

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.children: list[Child] = []
        self.env = {**os.environ, **(env or {})}
        # Children must import this project even when it is run from a checkout.
        root = str(Path(__file__).resolve().parents[2])
        self.env["PYTHONPATH"] = os.pathsep.join(p for p in (root, self.env.get("PYTHONPATH", "")) if p)

    def spawn(self, name: str, module: str, args: Sequence[str], ready_line: str | None = None,
              timeout_s: float = 30.0, env: Mapping[str, str] | None = None) -> Child:
        """Start ``python -m module args --watch-stdin`` (with ``env`` added to this team's
        environment: the child's own keys); optionally wait for a stdout line."""
        try:
            proc = subprocess.Popen(
                _python_cmd(module, [*args, "--watch-stdin"]),
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                env={**self.env, **(env or {})}, text=True, bufsize=1,
            )
        except OSError as exc:
            raise LaunchError(f"cannot start {name}: {exc}") from exc
        child = Child(name, proc)
        self.children.append(child)
        lines: queue.SimpleQueue[str | None] = queue.SimpleQueue()

        def pump_out() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.put(line)
            lines.put(None)

        def pump_err() -> None:
            assert proc.stderr is not None
            for line in proc.stderr:
                child.stderr_tail.append(line.rstrip())
                del child.stderr_tail[:-20]

        threading.Thread(target=pump_out, name=f"{name}-out", daemon=True).start()
        threading.Thread(target=pump_err, name=f"{name}-err", daemon=True).start()
        if ready_line is not None:
            deadline = time.monotonic() + timeout_s
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LaunchError(f"{name} did not become ready within {timeout_s:.0f} s")
                try:
                    line = lines.get(timeout=left)
                except queue.Empty:
                    continue
                if line is None:
                    proc.wait(timeout=5)
                    tail = "; ".join(child.stderr_tail[-3:]) or f"exit status {proc.returncode}"
                    raise LaunchError(f"{name} exited before it was ready: {tail}")
                if line.startswith(ready_line):
                    break
        return child

    def failed(self) -> list[Child]:
        """Children that have exited with a non-zero status."""
        return [c for c in self.children if c.proc.poll() not in (None, 0)]

    def stop(self, grace_s: float = 5.0) -> None:
        """Close every child's stdin, wait ``grace_s``, then terminate, then kill."""
        for c in self.children:
            try:
                if c.proc.stdin is not None:
                    c.proc.stdin.close()
            except OSError:
                pass
        deadline = time.monotonic() + grace_s
        for c in self.children:
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.terminate()
        for c in self.children:
            try:
                c.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                c.proc.kill()
                c.proc.wait(timeout=2.0)

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
