"""``coopsearch sweep`` and ``coopsearch sweep-plot``: experiments over many missions.

Registered in :data:`coordinator.cli.COMMAND_MODULES` through :data:`COMMANDS`; Dask, pyarrow
and matplotlib are imported only when these commands run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from coordinator.cli.app import Command, add_json_argument, positive_int
from scenario import ScenarioError
from scenario.memory import DEFAULT_FRACTION, memory_limit, size_argument
from scenario.outputs import check_writable
from scenario.wording import counted

__all__ = ["COMMANDS"]


def _configure_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", metavar="EXPERIMENT.toml", help="a base scenario and axes (docs/formats.md)")
    p.add_argument("--out", required=True, metavar="DIR", help="where runs.parquet, runs.csv and the journal go")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=positive_int, metavar="K",
                       help="a local Dask cluster of K worker processes (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="an existing Dask cluster's scheduler, e.g. tcp://HOST:8786")
    where.add_argument("--no-dask", action="store_true", help="run one mission after another in this process")
    p.add_argument("--scheduler-timeout", type=float, default=10.0, metavar="SECONDS",
                   help="how long the scheduler may take to answer (default: %(default)s)")
    p.add_argument("--resume", action="store_true", help="go on with the sweep in DIR: skip the runs it finished")
    p.add_argument("--plot", metavar="FIG.png", help="also draw the sweep's figure (as sweep-plot does)")
    p.add_argument("--max-memory", type=size_argument, metavar="SIZE",
                   help="the most one run's planning may need (2G, 512M, bytes); a run above it is a row with its "
                        f"error (default: {int(DEFAULT_FRACTION * 100)} %% of the memory available, shared by the "
                        "runs at once; with --scheduler, that of each worker's machine)")
    add_json_argument(p)


def _eta(started: float, done: int, total: int) -> str:
    if done == 0:
        return ""
    left = (time.monotonic() - started) / done * (total - done)
    return f"ETA {int(left // 60)}m{int(left % 60):02d}s"


def _run_sweep(args: argparse.Namespace) -> int:
    from coordinator.cli import output
    from coordinator.cli.progress import Progress
    from coordinator.experiments import DaskEngine, LoopEngine, load_experiment, run_sweep

    if args.plot:
        check_writable(args.plot, "--plot")
    experiment = load_experiment(args.experiment)
    specs = experiment.runs()
    at_once = 1 if args.no_dask else (args.workers or os.cpu_count() or 1)
    if args.max_memory is not None or args.scheduler is None:
        limit = memory_limit(args.max_memory, sharers=at_once)
        specs = [replace(s, memory=limit) for s in specs]
    out = Path(args.out)
    engine = LoopEngine() if args.no_dask else DaskEngine(workers=args.workers, scheduler=args.scheduler,
                                                             connect_timeout_s=args.scheduler_timeout)
    bar = Progress(len(specs), label="sweep", enabled=None if not args.json else False)
    started = time.monotonic()
    seen = 0

    def progress(row: dict, done: int, failed: int) -> None:
        nonlocal seen
        bar.advance(done - seen, note=f"{failed} failed {_eta(started, done, len(specs))}".strip())
        seen = done

    try:
        result = run_sweep(specs, out, engine, resume=args.resume, on_row=progress)
    finally:
        bar.close()
    if args.plot:
        from coordinator.figures.sweep import plot_sweep

        plot_sweep(result.rows, args.plot, title=Path(args.experiment).name)
    if args.json:
        print(output.dumps({"experiment": args.experiment, "engine": engine.name, **result.to_json()}))
    else:
        print(f"{counted(len(result.rows), 'run')} ({result.ran} flown now, {result.skipped} from before, "
              f"{result.failed} failed) in {result.wall_s:.1f} s on {engine.name}")
        for name, path in result.files.items():
            print(f"  {name:<8} {path}")
    return 0


def _configure_sweep_plot(p: argparse.ArgumentParser) -> None:
    p.add_argument("directory", metavar="DIR", help="a sweep's output directory (its runs.parquet)")
    p.add_argument("-o", "--output", required=True, metavar="FIG.png", help="the PNG to write")


def _run_sweep_plot(args: argparse.Namespace) -> int:
    from coordinator.experiments import read_table
    from coordinator.figures.sweep import plot_sweep

    check_writable(args.output, "-o")
    rows = read_table(args.directory)
    if not rows:
        raise ScenarioError("the sweep's table has no rows", source=args.directory)
    plot_sweep(rows, args.output, title=Path(args.directory).name)
    return 0


COMMANDS = [
    Command("sweep", "fly every run of an experiment (axes over scenarios, algorithms, faults) on Dask into a table",
            _configure_sweep, "coordinator.cli.sweep_commands:_run_sweep"),
    Command("sweep-plot", "draw a sweep's table: return ratio, violations, messages and latency",
            _configure_sweep_plot, "coordinator.cli.sweep_commands:_run_sweep_plot"),
]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(0)
