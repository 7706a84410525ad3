"""Recording overhead: whole commands with and without ``--record``, interleaved pairs.

The paper's Example 1 (N = 7, L = 5, 30 stages): ``simulate``, ``mission --runtime memory`` and
``mission`` as processes, each flown without and with ``--record`` in turn (A, B, A, B, ...), so
the machine's drifts hit both alike. Per pair: the ratio of wall time and of CPU time (the
command and every process it started); reported: their geometric means, the goal (wall ≤ 1.10),
and the recording's bytes per stage. ``--record-agents`` on processes is measured the same way.

A whole command pays rerun's import once (about a second here), which no short run absorbs; so
the second table splits it off: the import, timed in a fresh interpreter that has already
imported what a run imports, and the recorder's own time in the run, per stage and against the
run's wall time.
"""

from __future__ import annotations

import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from . import table

__all__ = ["TITLE", "run", "render"]

TITLE = "recording overhead: Example 1 (N = 7, L = 5, 30 stages), whole commands with and without --record"

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenario" / "builtin" / "example1.toml"
GOAL = 1.10

#: name -> (arguments, extra arguments of the recorded side)
CASES: dict[str, tuple[list[str], list[str]]] = {
    "simulate": (["simulate", str(SCENARIO)], []),
    "mission (memory)": (["mission", str(SCENARIO), "--runtime", "memory"], []),
    "mission (processes)": (["mission", str(SCENARIO)], []),
    "mission (processes), agents too": (["mission", str(SCENARIO)], ["--record-agents"]),
}


def _timed(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one command (CPU: it and every process it waited for)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "coordinator.cli", *argv], check=True, stdout=subprocess.DEVNULL,
                   cwd=ROOT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _geomean(xs: list[float]) -> float:
    return math.exp(sum(math.log(x) for x in xs) / len(xs))


_IMPORT = """
import time, numpy, coordinator.cli.app, coordinator.mission
t = time.perf_counter(); import rerun, rerun.blueprint; print(time.perf_counter() - t)
"""


def _import_s() -> float:
    done = subprocess.run([sys.executable, "-c", _IMPORT], check=True, capture_output=True, text=True, cwd=ROOT)
    return float(done.stdout.strip())


def _in_process(tmp: Path) -> dict[str, Any]:
    """The recorder's own seconds inside one simulate and one in-memory mission (after the import)."""
    import rerun  # noqa: F401 - paid once, before the timings

    from coordinator.central.lattice import simulate
    from coordinator.mission import MemoryTeam, run_mission
    from coordinator.recording.session import MissionRecording, SimulationRecording
    from coordinator.recording.target import RecordTarget
    from scenario import load_scenario

    scenario = load_scenario(SCENARIO)
    spent = {"simulate": 0.0, "mission (memory)": 0.0}

    def timed(name: str, call: Any) -> Any:
        def wrapper(*args: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return call(*args)
            finally:
                spent[name] += time.perf_counter() - t0
        return wrapper

    t0 = time.perf_counter()
    simulate(scenario, "optimal")
    plain_sim = time.perf_counter() - t0
    rec = SimulationRecording(RecordTarget(tmp / "sim.rrd", recording_id="bench"))
    timed("simulate", rec.lattice)(scenario, "optimal")
    result = simulate(scenario, "optimal", on_stage=timed("simulate", rec.stage))
    timed("simulate", rec.lattice_done)(result)

    t0 = time.perf_counter()
    run_mission(scenario, "optimal", team=MemoryTeam(algorithm="optimal"))
    plain_mission = time.perf_counter() - t0
    mrec = MissionRecording(RecordTarget(tmp / "mission.rrd", recording_id="bench"), "optimal")
    for method in ("start", "stage", "finish", "close"):
        setattr(mrec, method, timed("mission (memory)", getattr(mrec, method)))
    run_mission(scenario, "optimal", team=MemoryTeam(algorithm="optimal"), recorder=mrec)
    stages = result.stages
    return {name: {"recorder_s": s, "per_stage_ms": s / stages * 1e3,
                   "of_run": s / (plain_sim if name == "simulate" else plain_mission)} for name, s in spent.items()}


def run(quick: bool = False) -> dict[str, Any]:
    pairs = 2 if quick else 5
    stages = 30
    out: dict[str, Any] = {"pairs": pairs, "stages": stages, "goal_wall_ratio": GOAL, "cases": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (argv, extra) in CASES.items():
            rrd = Path(tmp) / "bench.rrd"
            plain, recorded, sizes = [], [], []
            for _ in range(pairs):
                plain.append(_timed(argv))
                recorded.append(_timed([*argv, "--record", str(rrd), *extra]))
                sizes.append(rrd.stat().st_size)
            wall = [b[0] / a[0] for a, b in zip(plain, recorded, strict=True)]
            cpu = [b[1] / a[1] for a, b in zip(plain, recorded, strict=True)]
            out["cases"][name] = {
                "wall_s": [a[0] for a in plain], "wall_recorded_s": [b[0] for b in recorded],
                "cpu_s": [a[1] for a in plain], "cpu_recorded_s": [b[1] for b in recorded],
                "wall_ratio": _geomean(wall), "cpu_ratio": _geomean(cpu),
                "bytes_per_stage": sum(sizes) / len(sizes) / stages,
            }
        out["import_s"] = sorted(_import_s() for _ in range(3))[1]
        out["in_process"] = _in_process(Path(tmp))
    return out


def render(result: dict[str, Any]) -> str:
    goal = result["goal_wall_ratio"]
    rows = []
    for name, c in result["cases"].items():
        wall = sorted(c["wall_s"])[len(c["wall_s"]) // 2]
        rows.append([name, f"{wall:.2f}", f"{c['wall_ratio']:.3f}", f"{c['cpu_ratio']:.3f}",
                     "yes" if c["wall_ratio"] <= goal else "no", f"{c['bytes_per_stage'] / 1024:.1f}"])
    inner = [[name, f"{c['per_stage_ms']:.2f}", f"{100 * c['of_run']:.1f} %", "yes" if c["of_run"] <= goal - 1 else "no"]
             for name, c in result["in_process"].items()]
    return "\n".join([
        table(["command", "wall s (median, plain)", "wall ×", "CPU ×", f"≤ {goal:.2f}", "KiB per stage"], rows),
        f"({result['pairs']} interleaved pairs, geometric mean of the ratios)",
        "",
        f"rerun's import, once per command: {result['import_s']:.2f} s",
        table(["run (in this process)", "recorder ms per stage", "of the run's wall", f"≤ {100 * (goal - 1):.0f} %"],
              inner),
    ])
