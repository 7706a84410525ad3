"""One run of a sweep: a picklable description, and the function that flies it into a table row.

A :class:`RunSpec` is plain data (the scenario as TOML text, the algorithm, the seed, the fault
rates, the runtime), so a Dask worker on another machine flies it from its own installed
package. :func:`fly_run` is the public entry point: it flies exactly what

    coopsearch mission SCENARIO --runtime R --algorithm A --seed S --faults F

flies, with ``SCENARIO`` the spec's scenario and ``F`` its :meth:`RunSpec.faults_toml` (a
``loss`` fault of probability ``loss`` for the whole mission, and crashes and link cuts drawn
from the seed at the given rates, all on stage boundaries), and returns the row: the axis values
and the outcome (:data:`ROW_COLUMNS`). A run that fails is a row with its ``error``, and so is
one whose planning would need more memory than it may take (checked before it flies).
"""

from __future__ import annotations

import hashlib
import json
import statistics
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coordinator.mission.team import Runtime
from scenario.memory import MemoryLimit

__all__ = ["Runtime", "RunSpec", "fly_run", "AXIS_COLUMNS", "OUTCOME_COLUMNS", "ROW_COLUMNS", "CRASH_STAGES"]

#: How long a drawn crash keeps an agent down, stages.
CRASH_STAGES = 2
#: Salt of the fault draws, so they never repeat the link model's draws of the same seed.
_FAULT_STREAM = 0x5EED


#: A row's axis columns (every row has them all, varied or not).
AXIS_COLUMNS = ("algorithm", "seed", "comm_range", "loss", "n_vehicles", "lookahead", "stages", "crash_rate",
                "link_down_rate", "runtime")
#: A row's outcome columns.
OUTCOME_COLUMNS = ("team_return", "centralised_return", "return_ratio", "matches_centralised", "violations",
                   "vehicle_stages", "contingency_stages", "messages_sent", "messages_delivered", "messages_dropped",
                   "bytes", "messages_per_stage", "latency_median_s", "latency_p95_s", "wall_s", "version", "error",
                   "key", "index")
ROW_COLUMNS = AXIS_COLUMNS + OUTCOME_COLUMNS


@dataclass(frozen=True)
class RunSpec:
    """What one run flies (picklable; see the module docstring).

    Attributes
    ----------
    scenario_toml : str
        The lattice scenario, as a file's text (a CSV field by absolute path).
    algorithm : str
    seed : int
        The link model's seed, and the fault draws'.
    loss, crash_rate, link_down_rate : float
    runtime : Runtime
    n_vehicles, lookahead, stages : int
    comm_range : float
    index : int
        Its place in the experiment's order (the table's row order).
    key : str
        A hash of everything above but ``index``: the row's identity for ``--resume``.
    memory : MemoryLimit, optional
        The most the run's planning may take on its machine (default: what
        :func:`scenario.memory.memory_limit` allows there); not part of ``key``.
    """

    scenario_toml: str
    algorithm: str
    seed: int
    loss: float
    crash_rate: float
    link_down_rate: float
    runtime: Runtime
    n_vehicles: int
    lookahead: int
    stages: int
    comm_range: float
    index: int
    key: str
    memory: MemoryLimit | None = None

    @classmethod
    def of(cls, scenario: Mapping[str, Any], *, algorithm: str, seed: int, loss: float, crash_rate: float,
           link_down_rate: float, runtime: Runtime, index: int) -> RunSpec:
        """The spec of a run of ``scenario`` (TOML data)."""
        import tomli_w

        text = tomli_w.dumps(dict(scenario))
        team, lattice, mission = scenario["team"], scenario["lattice"], scenario.get("mission", {})
        comm_range = float(team.get("comm_range", team["max_separation"]))
        what = {"scenario": text, "algorithm": algorithm, "seed": seed, "loss": loss, "crash_rate": crash_rate,
                "link_down_rate": link_down_rate, "runtime": str(runtime)}
        key = hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]
        return cls(text, algorithm, int(seed), float(loss), float(crash_rate), float(link_down_rate), Runtime(runtime),
                   len(team["positions"]), int(lattice.get("lookahead", 3)), int(mission.get("stages", 1)), comm_range,
                   int(index), key)

    def axis_values(self) -> dict[str, Any]:
        return {"algorithm": self.algorithm, "seed": self.seed, "comm_range": self.comm_range, "loss": self.loss,
                "n_vehicles": self.n_vehicles, "lookahead": self.lookahead, "stages": self.stages,
                "crash_rate": self.crash_rate, "link_down_rate": self.link_down_rate, "runtime": str(self.runtime)}

    def faults_toml(self) -> str | None:
        """The run's fault schedule (``docs/faults.md``), or None when it has no faults."""
        rng = np.random.default_rng([self.seed, _FAULT_STREAM])
        faults: list[str] = []
        if self.loss > 0:
            faults.append(f'[[fault]]\nkind = "loss"\np = {self.loss!r}\n')
        if self.crash_rate > 0:
            for agent in range(self.n_vehicles):
                k = 0
                while k < self.stages:
                    if rng.random() < self.crash_rate:
                        faults.append(f'[[fault]]\nkind = "crash"\nagent = {agent}\nfrom_stage = {k}\n'
                                      f"until_stage = {k + CRASH_STAGES}\n")
                        k += CRASH_STAGES + 1  # back up for a stage before it can crash again
                    else:
                        k += 1
        if self.link_down_rate > 0:
            for k in range(self.stages):
                for a in range(self.n_vehicles - 1):
                    if rng.random() < self.link_down_rate:
                        faults.append(f'[[fault]]\nkind = "link_down"\na = {a}\nb = {a + 1}\nfrom_stage = {k}\n'
                                      f"until_stage = {k + 1}\n")
        return "\n".join(faults) if faults else None


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coopsearch")
    except PackageNotFoundError:
        return "unknown"


def _p95(values: list[float]) -> float | None:
    if not values:
        return None
    return float(np.percentile(np.asarray(values), 95, method="linear"))


def _outcome(report: Any) -> dict[str, Any]:
    """The row's outcome columns from a lattice :class:`~coordinator.mission.report.MissionReport`."""
    totals = report.messages()["totals"]
    latency = [x for x in report.stage_latency_s if x is not None]
    n = int(report.trajectory.shape[1])
    return {
        "team_return": float(report.team_return),
        "centralised_return": float(report.centralised.team_return),
        "return_ratio": report.comparison()["team_return_ratio"],
        "matches_centralised": bool(report.matches_centralised),
        "violations": len(report.violations()),
        "vehicle_stages": n * report.stages,
        "contingency_stages": sum(len(v) for v in report.contingency_stages().values()),
        "messages_sent": totals["sent"],
        "messages_delivered": totals["delivered"],
        "messages_dropped": totals["dropped_range"] + totals["dropped_fault"],
        "bytes": totals["bytes"],
        "messages_per_stage": totals["sent"] / report.stages,
        "latency_median_s": statistics.median(latency) if latency else None,
        "latency_p95_s": _p95(latency),
    }


def _team(runtime: Runtime, algorithm: str) -> Any:
    from coordinator.mission import DockerTeam, MemoryTeam, SpawnedTeam

    if runtime is Runtime.MEMORY:
        return MemoryTeam(algorithm=algorithm)
    if runtime is Runtime.PROCESS:
        return SpawnedTeam()
    return DockerTeam()


def fly_run(spec: RunSpec) -> dict[str, Any]:
    """Fly one run (see the module docstring) and return its row; never raises for the run's own failure."""
    from coordinator.memory import mission_need
    from coordinator.mission import run_mission
    from scenario import load_scenario
    from scenario.memory import check_memory, memory_limit

    row: dict[str, Any] = {**spec.axis_values(), **dict.fromkeys(OUTCOME_COLUMNS)}
    row.update(key=spec.key, index=spec.index, version=_version())
    t0 = time.monotonic()
    try:
        with tempfile.TemporaryDirectory(prefix="coopsearch-run-") as tmp:
            scenario_path = Path(tmp) / "scenario.toml"
            scenario_path.write_text(spec.scenario_toml, encoding="utf-8")
            faults = spec.faults_toml()
            faults_path = None
            if faults is not None:
                faults_path = Path(tmp) / "faults.toml"
                faults_path.write_text(faults, encoding="utf-8")
            scenario = load_scenario(scenario_path)
            need = mission_need(scenario, spec.algorithm, in_process=spec.runtime is Runtime.MEMORY)
            check_memory(need, spec.memory if spec.memory is not None else memory_limit(None))
            report = run_mission(scenario, spec.algorithm, team=_team(spec.runtime, spec.algorithm),
                                 faults=faults_path, seed=spec.seed)
        row.update(_outcome(report))
    except Exception as exc:  # noqa: BLE001 - a failed run is a row with its error, never the sweep's end
        row["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    row["wall_s"] = time.monotonic() - t0
    return row
