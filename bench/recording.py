"""Recording overhead: whole commands with and without ``--record``, interleaved pairs.

The paper's Example 1 (N = 7, L = 5, 30 stages): ``simulate``, ``mission --runtime memory`` and
``mission`` as processes, each flown without and with ``--record`` in turn (A, B, A, B, ...), so
the machine's drifts hit both alike. Per pair: the ratio of wall time and of CPU time (the
command and every process it started); reported: their geometric means, the goal (wall ≤ 1.10),
and the recording's bytes per stage. ``--record-agents`` on processes is measured the same way.

A whole command pays rerun's import once (about half a second here), which no short run
absorbs; so the second table splits it off: the import, timed in a fresh interpreter that has
already imported what a run imports, and what recording costs the run's own thread (per stage,
once, and waiting for the recorder at the end), against the run's wall time.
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
    """Where a recorded run's own time goes, after rerun's import.

    ``simulate`` records in its own process: the stream's opening and closing (once), and each
    stage's log calls. A mission hands its events to the recorder process: what the run pays is
    putting them on the queue (each stage, and the setup and report once), and at the end the
    wait for the recorder to finish the file.
    """
    import rerun  # noqa: F401 - paid once, before the timings

    from coordinator.central.lattice import simulate
    from coordinator.mission import MemoryTeam, run_mission
    from coordinator.recording.session import SimulationRecording
    from coordinator.recording.target import RecordTarget
    from coordinator.recording.writer import MissionRecordingProcess
    from scenario import load_scenario

    scenario = load_scenario(SCENARIO)
    spent: dict[str, float] = {}

    def timed(name: str, call: Any) -> Any:
        def wrapper(*args: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return call(*args)
            finally:
                spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
        return wrapper

    t0 = time.perf_counter()
    result = simulate(scenario, "optimal")
    plain_sim = time.perf_counter() - t0
    rec = SimulationRecording(RecordTarget(tmp / "sim.rrd", recording_id="bench"))
    timed("simulate once", rec.lattice)(scenario, "optimal")
    result = simulate(scenario, "optimal", on_stage=timed("simulate stages", rec.stage))
    timed("simulate once", rec.lattice_done)(result)

    t0 = time.perf_counter()
    run_mission(scenario, "optimal", team=MemoryTeam(algorithm="optimal"))
    plain_mission = time.perf_counter() - t0
    mrec = MissionRecordingProcess(RecordTarget(tmp / "mission.rrd", recording_id="bench"), "optimal")
    mrec.start = timed("mission once", mrec.start)  # type: ignore[method-assign]
    mrec.stage = timed("mission stages", mrec.stage)  # type: ignore[method-assign]
    mrec.send = timed("mission once", mrec.send)  # type: ignore[method-assign]  # the report, in finish
    mrec.close = timed("mission wait", mrec.close)  # type: ignore[method-assign]
    run_mission(scenario, "optimal", team=MemoryTeam(algorithm="optimal"), recorder=mrec)
    stages = result.stages
    # ``send`` also runs inside ``stage`` and ``start``: count it once.
    once = spent.get("mission once", 0.0) - spent.get("mission stages", 0.0)
    return {
        "simulate": {"per_stage_ms": spent["simulate stages"] / stages * 1e3,
                     "once_ms": spent["simulate once"] * 1e3, "wait_ms": 0.0,
                     "of_run": (spent["simulate stages"] + spent["simulate once"]) / plain_sim},
        "mission (memory)": {"per_stage_ms": spent["mission stages"] / stages * 1e3, "once_ms": once * 1e3,
                             "wait_ms": spent["mission wait"] * 1e3,
                             "of_run": (spent["mission stages"] + once) / plain_mission},
    }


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
    inner = [[name, f"{c['per_stage_ms']:.2f}", f"{c['once_ms']:.0f}", f"{c['wait_ms']:.0f}", f"{100 * c['of_run']:.1f} %",
              "yes" if c["of_run"] <= goal - 1 else "no"] for name, c in result["in_process"].items()]
    return "\n".join([
        table(["command", "wall s (median, plain)", "wall ×", "CPU ×", f"≤ {goal:.2f}", "KiB per stage"], rows),
        f"({result['pairs']} interleaved pairs, geometric mean of the ratios)",
        "",
        f"rerun's import, once per command: {result['import_s']:.2f} s",
        table(["the run's own thread", "ms per stage", "ms once", "ms waiting at the end", "of the run's wall",
               f"≤ {100 * (goal - 1):.0f} %"], inner),
    ])
