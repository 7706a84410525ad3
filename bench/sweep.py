"""Sweep throughput: many in-memory runs on Dask against a plain loop over the same runs.

A generated experiment of N = 7, L = 3, 20 stages (the three protocols, seeds, and uniform loss),
flown three ways in one benchmark run: a plain loop in this process, a local Dask cluster of one
worker, and one of two workers (one per core here). Reported: runs per second for each, the Dask
overhead (one worker's time against the loop's), and whether the whole sweep meets its goal (1,000
runs within 5 minutes on 2 cores). ``--quick`` flies 60 runs instead of 1,000.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from . import table

__all__ = ["TITLE", "run", "render"]

TITLE = "sweep: in-memory runs (N = 7, L = 3, 20 stages) in a loop and on Dask"

GOAL_RUNS, GOAL_S, GOAL_OVERHEAD = 1000, 300.0, 1.10


def _experiment(directory: Path, runs: int) -> Path:
    seeds = -(-runs // (3 * 2))  # enough seeds; the first ``runs`` runs are flown
    path = directory / "bench.toml"
    path.write_text('[generator]\nn_vehicles = 7\nlookahead = 3\nstages = 20\nfield_seed = 2003\n'
                    f'[axes]\nalgorithm = ["optimal", "best-leader", "best-paths"]\nloss = [0.0, 0.2]\n'
                    f"seed = {list(range(seeds))}\n")
    return path


def run(quick: bool = False) -> dict[str, Any]:
    from coordinator.experiments import DaskEngine, LoopEngine, load_experiment, run_sweep

    runs = 60 if quick else GOAL_RUNS
    out: dict[str, Any] = {"runs": runs, "goal_s": GOAL_S, "goal_overhead": GOAL_OVERHEAD, "engines": {}}
    with tempfile.TemporaryDirectory() as tmp:
        specs = load_experiment(_experiment(Path(tmp), runs)).runs()[:runs]
        for name, engine in (("loop", LoopEngine()), ("dask, 1 worker", DaskEngine(workers=1)),
                             ("dask, 2 workers", DaskEngine(workers=2))):
            t0 = time.perf_counter()
            result = run_sweep(specs, Path(tmp) / name.replace(" ", "_").replace(",", ""), engine)
            wall = time.perf_counter() - t0
            out["engines"][name] = {"wall_s": wall, "runs_per_s": runs / wall, "failed": result.failed}
    loop = out["engines"]["loop"]["wall_s"]
    out["dask_overhead"] = out["engines"]["dask, 1 worker"]["wall_s"] / loop
    out["scaled_to_goal_s"] = out["engines"]["dask, 2 workers"]["wall_s"] * GOAL_RUNS / runs
    return out


def render(result: dict[str, Any]) -> str:
    rows = [[name, f"{e['wall_s']:.1f}", f"{e['runs_per_s']:.2f}", str(e["failed"])]
            for name, e in result["engines"].items()]
    overhead, goal = result["dask_overhead"], result["goal_overhead"]
    scaled = result["scaled_to_goal_s"]
    return "\n".join([
        table(["engine", f"wall s ({result['runs']} runs)", "runs per s", "failed"], rows),
        f"Dask overhead (1 worker against the loop): {overhead:.3f}× (goal ≤ {goal:.2f}: "
        f"{'met' if overhead <= goal else 'missed'})",
        f"{GOAL_RUNS} runs on 2 workers: {scaled:.0f} s (goal ≤ {result['goal_s']:.0f} s: "
        f"{'met' if scaled <= result['goal_s'] else 'missed'})",
    ])
