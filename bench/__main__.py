"""Run the registered benchmarks: ``python -m bench [--quick] [--only NAME]``.

Prints each benchmark's tables and writes ``bench/results/<name>.json`` with the
measurements and the machine they were taken on.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from . import BENCHMARKS

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def machine() -> dict[str, object]:
    """Where the numbers were measured."""
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer stages and repetitions (a smoke test)")
    parser.add_argument("--only", choices=sorted(BENCHMARKS), metavar="NAME", help=f"one of: {', '.join(BENCHMARKS)}")
    parser.add_argument("--out", type=Path, default=RESULTS_DIR, help="directory for the JSON results")
    args = parser.parse_args(argv)

    names = [args.only] if args.only else list(BENCHMARKS)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in names:
        module = importlib.import_module(BENCHMARKS[name])
        print(f"== {name}: {module.TITLE}{' (quick)' if args.quick else ''}", flush=True)
        started = datetime.now(UTC).isoformat(timespec="seconds")
        t0 = time.perf_counter()
        result = module.run(quick=args.quick)
        wall = time.perf_counter() - t0
        print(module.render(result))
        record = {
            "benchmark": name,
            "quick": args.quick,
            "started_utc": started,
            "wall_s": wall,
            "machine": machine(),
            "result": result,
        }
        path = args.out / f"{name}.json"
        path.write_text(json.dumps(record, indent=2) + "\n")
        print(f"-- {name}: {wall:.1f} s, written to {path}\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
