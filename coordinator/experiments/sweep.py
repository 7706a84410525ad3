"""A sweep: every run of an experiment, on an engine, into a journal and a table.

Engines run :func:`~coordinator.experiments.runs.fly_run` over run descriptions and hand back
each row as it finishes:

* :class:`DaskEngine` — Dask distributed: a local cluster of ``workers`` processes (spawned, one
  thread each), or an existing cluster's scheduler (``tcp://HOST:8786``) whose workers import the
  installed package;
* :class:`LoopEngine` — the same runs one after another in this process (the benchmark's
  reference, and a sweep with no Dask at all).

:func:`run_sweep` skips the runs a journal already holds (``resume``), appends every finished row
to it at once (so Ctrl-C keeps them), and writes the table in the experiment's order, so the same
experiment and seeds give the same table on any engine and any number of workers.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from coordinator.errors import CoordinatorError
from scenario import ScenarioError

from .runs import RunSpec, fly_run
from .table import JOURNAL, Journal, read_journal, write_table

__all__ = ["Engine", "LoopEngine", "DaskEngine", "SweepError", "SweepResult", "run_sweep"]

Row = dict[str, Any]


class SweepError(CoordinatorError):
    """A sweep that cannot start: its Dask scheduler does not answer (exit status 1)."""


class Engine(Protocol):
    """Runs descriptions, handing each row to ``on_row`` as it finishes (in any order)."""

    name: str

    def run(self, specs: Sequence[RunSpec], on_row: Callable[[Row], None]) -> None:
        """Run every spec; return when all are done."""


class LoopEngine:
    """One run after another, in this process."""

    name = "loop"

    def run(self, specs: Sequence[RunSpec], on_row: Callable[[Row], None]) -> None:
        for spec in specs:
            on_row(fly_run(spec))


class DaskEngine:
    """Runs on Dask distributed: a local cluster (``workers`` processes) or ``scheduler``'s.

    Parameters
    ----------
    workers : int, optional
        Local cluster size (default: the machine's cores).
    scheduler : str, optional
        Address of a running scheduler, ``tcp://HOST:PORT``.
    connect_timeout_s : float
        How long the scheduler may take to answer.
    """

    def __init__(self, *, workers: int | None = None, scheduler: str | None = None,
                 connect_timeout_s: float = 10.0) -> None:
        self.workers = workers or os.cpu_count() or 1
        self.scheduler = scheduler
        self.connect_timeout_s = connect_timeout_s
        self.name = f"dask {scheduler}" if scheduler else f"dask local, {self.workers} workers"

    def _client(self) -> tuple[Any, Any]:
        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                return Client(self.scheduler, timeout=f"{self.connect_timeout_s}s", set_as_default=False), None
            except (OSError, TimeoutError, ValueError) as exc:
                raise SweepError(f"cannot reach the Dask scheduler {self.scheduler}: "
                                 f"{' '.join(str(exc).split()) or type(exc).__name__}") from exc
        # Workers log nothing a user needs (a run's failure is its row); their shutdown chatter
        # (heartbeats to a scheduler already gone) is not shown.
        cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.CRITICAL)
        return Client(cluster, set_as_default=False), cluster

    def run(self, specs: Sequence[RunSpec], on_row: Callable[[Row], None]) -> None:
        from distributed import as_completed

        client, cluster = self._client()
        try:
            futures = [client.submit(fly_run, spec, key=f"coopsearch-run-{spec.key}", pure=False) for spec in specs]
            for future in as_completed(futures, loop=client.loop):
                on_row(future.result())
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


@dataclass
class SweepResult:
    """What a sweep did."""

    rows: list[Row]
    ran: int
    skipped: int
    failed: int
    wall_s: float
    files: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"runs": len(self.rows), "ran": self.ran, "skipped": self.skipped, "failed": self.failed,
                "wall_s": self.wall_s, "files": self.files}


def run_sweep(specs: Sequence[RunSpec], out: Path, engine: Engine, *, resume: bool = False,
              on_row: Callable[[Row, int, int], None] | None = None) -> SweepResult:
    """Run ``specs`` on ``engine`` into ``out`` (see the module docstring).

    ``on_row(row, done, failed)`` follows the progress. On Ctrl-C the journal keeps every
    finished row and the table is written from them before the interrupt goes on.

    Raises
    ------
    ScenarioError
        ``out`` holds another sweep's journal and ``resume`` is not set, or is not a directory.
    """
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"{out} is not a directory", source="command line", key="--out")
    out.mkdir(parents=True, exist_ok=True)
    finished = read_journal(out)
    if finished and not resume:
        raise ScenarioError(f"{out / JOURNAL} holds a sweep's rows: --resume to go on with it, or another --out",
                            source="command line", key="--out")
    wanted = {s.key for s in specs}
    todo = [s for s in specs if s.key not in finished]
    rows = {k: r for k, r in finished.items() if k in wanted}
    failed = sum(1 for r in rows.values() if r.get("error"))
    ran = 0
    t0 = time.monotonic()
    journal = Journal(out)

    def take(row: Row) -> None:
        nonlocal failed, ran
        journal.append(row)
        rows[row["key"]] = row
        ran += 1
        failed += bool(row.get("error"))
        if on_row is not None:
            on_row(row, len(rows), failed)

    try:
        engine.run(todo, take)
    finally:
        journal.close()
        index = {s.key: s.index for s in specs}
        ordered = sorted(rows.values(), key=lambda r: index[r["key"]])
        for r in ordered:
            r["index"] = index[r["key"]]
        parquet, csv = write_table(out, ordered)
    return SweepResult(ordered, ran, len(specs) - len(todo), failed, time.monotonic() - t0,
                       {"parquet": str(parquet), "csv": str(csv), "journal": str(out / JOURNAL)})
