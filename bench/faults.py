"""Fault campaign (issue 5): what faults cost the team, over real processes and in memory.

Two sections, all seeded:

``processes``
    Missions of N = 7 UAVs (the paper's Example 1 setting: L = 5, U = {-2..2}, band (1, 5))
    flown by :func:`coordinator.mission.run_mission` over Zenoh, one OS process per UAV plus
    the netsim, each under a random fault schedule. Even missions draw only faults of the
    *safe class* (stage-aligned link down, one way or both, partitions, crashes with or
    without a restart, sometimes a radio range below the band's top); odd missions draw at
    least one fault outside it (random loss, bursty loss, delay with jitter, duplication,
    reordering, link faults starting and ending at arbitrary times), possibly mixed with
    safe ones. Every kind appears. Per mission: the fault events applied, messages dropped /
    delayed / duplicated, separation violations (recomputed from the flown trajectory),
    contingency stages, and the team return relative to the fault-free centralised run.
``memory``
    The same protocol code on the in-memory network (virtual time), N = 7, under 30 % random
    loss on every link for the whole mission: enough stages per protocol for a violation
    rate per 10,000 vehicle-stages with a one-sided 95 % Clopper-Pearson upper bound.
    Missions run in parallel worker processes.

Goals: zero violations in the safe class; under 1 per 10,000 vehicle-stages at 30 % loss.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

TITLE = "fault campaign: random faults over real processes, 30% loss in memory (issue 5)"

GOALS = {"safe_violations": 0, "loss30_per_10k": 1.0}

N = 7
LOOKAHEAD = 5
CONTROLS = (-2, -1, 0, 1, 2)
BAND = (1, 5)
BUDGET_S = 1.0
PROTOCOLS = ("optimal", "best-leader", "best-paths")
SAFE_KINDS = ("link_down", "partition", "crash")
LOSSY_KINDS = ("loss", "burst_loss", "delay", "duplicate", "reorder", "link_down_timed", "partition_timed")


# --------------------------------------------------------------------------- scenarios and schedules


def _field(rng: np.random.Generator, rows: int, width: int) -> np.ndarray:
    """Returns N(0, 1) quantised to 1/64 (exact sums: ties go by the tie rule, not rounding)."""
    return np.round(rng.normal(size=(rows, width)) * 64) / 64


def _positions(rng: np.random.Generator, width: int) -> list[int]:
    gaps = rng.integers(BAND[0] + 1, BAND[1], size=N - 1)
    x0 = (width - int(gaps.sum())) // 2
    return [x0, *(x0 + np.cumsum(gaps)).tolist()]


def _write_scenario(directory: Path, name: str, positions: list[int], field: np.ndarray, stages: int,
                    comm_range: float) -> Path:
    csv = directory / f"{name}.csv"
    csv.write_text("\n".join(",".join(repr(float(v)) for v in row) for row in field) + "\n", encoding="utf-8")
    toml = directory / f"{name}.toml"
    toml.write_text(
        f"[team]\npositions = {positions}\nmin_separation = {BAND[0]}\nmax_separation = {BAND[1]}\n"
        f"comm_range = {comm_range!r}\n\n[lattice]\ncontrols = {list(CONTROLS)}\nlookahead = {LOOKAHEAD}\n"
        f'field = "{csv.name}"\n\n[mission]\nstages = {stages}\n', encoding="utf-8")
    return toml


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return str(v)


def _write_faults(path: Path, faults: list[dict[str, Any]]) -> Path:
    path.write_text("".join("[[fault]]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in f.items()) + "\n"
                            for f in faults), encoding="utf-8")
    return path


def _stage_window(rng: np.random.Generator, stages: int, max_len: int = 6) -> dict[str, int]:
    start = int(rng.integers(1, stages - 2))
    return {"from_stage": start, "until_stage": min(stages, start + int(rng.integers(1, max_len + 1)))}


def _safe_fault(rng: np.random.Generator, kind: str, stages: int) -> dict[str, Any]:
    w = _stage_window(rng, stages)
    if kind == "link_down":
        a = int(rng.integers(0, N - 1))
        a, b = (a, a + 1) if rng.random() < 0.5 else (a + 1, a)
        return {"kind": kind, "a": a, "b": b, "bidirectional": bool(rng.random() < 0.5), **w}
    if kind == "partition":
        cuts = sorted(rng.choice(np.arange(1, N), size=int(rng.integers(1, 3)), replace=False).tolist())
        bounds = [0, *cuts, N]
        return {"kind": kind, "groups": [list(range(lo, hi)) for lo, hi in zip(bounds, bounds[1:])], **w}
    crash: dict[str, Any] = {"kind": "crash", "agent": int(rng.integers(0, N)), "from_stage": w["from_stage"]}
    if rng.random() < 0.6:  # restart after 1..4 stages
        crash["until_stage"] = min(stages, w["from_stage"] + int(rng.integers(1, 5)))
    return crash


def _lossy_fault(rng: np.random.Generator, kind: str, stages: int) -> dict[str, Any]:
    if kind.endswith("_timed"):
        start = float(rng.uniform(0.0, 6.0))
        w: dict[str, Any] = {"from_time": round(start, 4), "until_time": round(start + float(rng.uniform(0.05, 2.0)), 4)}
        if kind == "link_down_timed":
            a = int(rng.integers(0, N - 1))
            return {"kind": "link_down", "a": a, "b": a + 1, **w}
        cut = int(rng.integers(1, N))
        return {"kind": "partition", "groups": [list(range(cut)), list(range(cut, N))], **w}
    w = _stage_window(rng, stages, max_len=stages) if rng.random() < 0.7 else {}
    if kind == "loss":
        return {"kind": kind, "p": round(float(rng.uniform(0.1, 0.4)), 3), **w}
    if kind == "burst_loss":
        return {"kind": kind, "p_enter": round(float(rng.uniform(0.02, 0.2)), 3),
                "p_exit": round(float(rng.uniform(0.2, 0.8)), 3), **w}
    if kind == "delay":
        return {"kind": kind, "delay_s": round(float(rng.uniform(0.005, 0.08)), 4),
                "jitter_s": round(float(rng.uniform(0.0, 0.05)), 4), **w}
    if kind == "duplicate":
        return {"kind": kind, "p": round(float(rng.uniform(0.1, 0.5)), 3), "gap_s": 0.002, **w}
    return {"kind": "reorder", "p": round(float(rng.uniform(0.1, 0.5)), 3),
            "max_delay_s": round(float(rng.uniform(0.005, 0.05)), 4), **w}


def campaign_schedule(rng: np.random.Generator, index: int, stages: int) -> tuple[str, list[dict[str, Any]], float]:
    """Mission ``index``'s class ("safe" for even, "lossy" for odd), faults and radio range.

    Kinds are drawn round-robin from a shuffled cycle so that every kind appears early.
    """
    if index % 2 == 0:
        kinds = [SAFE_KINDS[(index // 2 + j) % len(SAFE_KINDS)] for j in range(int(rng.integers(2, 4)))]
        faults = [_safe_fault(rng, k, stages) for k in kinds]
        comm_range = 4.0 if rng.random() < 0.25 else float(BAND[1])
        return "safe", faults, comm_range
    lossy = [LOSSY_KINDS[(index // 2 + j) % len(LOSSY_KINDS)] for j in range(int(rng.integers(1, 3)))]
    faults = [_lossy_fault(rng, k, stages) for k in lossy]
    if rng.random() < 0.5:
        faults.append(_safe_fault(rng, SAFE_KINDS[int(rng.integers(0, len(SAFE_KINDS)))], stages))
    return "lossy", faults, float(BAND[1])


def _gap_violations(trajectory: np.ndarray) -> int:
    """(stage, pair) where the spacing left the open band, recomputed from the trajectory."""
    gaps = np.diff(np.asarray(trajectory, dtype=np.int64)[1:], axis=1)
    return int(((gaps <= BAND[0]) | (gaps >= BAND[1])).sum())


# --------------------------------------------------------------------------- (a) real processes


def run_processes(missions: int, stages: int, seed: int = 2003) -> dict[str, Any]:
    """Fly ``missions`` real-process missions under random schedules; per-mission figures."""
    from coordinator.mission.run import run_mission
    from scenario import load_scenario

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-faults-") as tmp:
        d = Path(tmp)
        for i in range(missions):
            rng = np.random.default_rng([seed, i])
            cls, faults, comm_range = campaign_schedule(rng, i, stages)
            width = 60
            field = _field(rng, stages + LOOKAHEAD + 1, width)
            positions = _positions(rng, width)
            toml = _write_scenario(d, f"m{i}", positions, field, stages, comm_range)
            fpath = _write_faults(d / f"m{i}.faults.toml", faults)
            algorithm = PROTOCOLS[i % len(PROTOCOLS)]
            t0 = time.monotonic()
            rep = run_mission(load_scenario(toml), algorithm, stages=stages, faults=fpath, seed=int(seed + i),
                              budget_s=BUDGET_S)
            wall = time.monotonic() - t0
            j = rep.to_json()
            totals = rep.netsim.get("totals", {})
            effects = j["faults"]["effects"]
            rows.append({
                "mission": i, "class": cls, "algorithm": algorithm, "comm_range": comm_range,
                "faults": faults,
                "kinds": sorted({f["kind"] + ("@time" if "from_time" in f else "") for f in faults}),
                "fault_events": sum(e["event"] == "start" for e in j["faults"]["applied"]),
                "process_events": len(j["faults"]["coordinator"]),
                "sent": int(totals.get("sent", 0)),
                "dropped_fault": int(totals.get("dropped_fault", 0)),
                "dropped_loss": int(totals.get("dropped_loss", 0)),
                "dropped_range": int(totals.get("dropped_range", 0)),
                "delayed": int(sum(e["delayed"] for e in effects)),
                "duplicated": int(sum(e["duplicated"] for e in effects)),
                "violations": _gap_violations(rep.trajectory),
                "violations_reported": len(j["violations"]),
                "violation_detail": j["violations"][:5],
                "contingency_stages": sum(len(v) for v in j["contingency_stages"].values()),
                "missing_commits": sum(len(v) for v in j["missing_commits"].values()),
                "disagreeing_links": sum(len(s["disagreeing_links"]) for s in j["segments"]),
                "return_ratio": j["comparison"]["team_return_ratio"],
                "plan_differences": len(j["comparison"]["plan_differences"]),
                "vehicle_stages": N * rep.stages,
                "wall_s": wall,
            })
    summary = {}
    for cls in ("safe", "lossy"):
        rs = [r for r in rows if r["class"] == cls]
        if not rs:
            continue
        ratios = [r["return_ratio"] for r in rs if r["return_ratio"] is not None]
        summary[cls] = {
            "missions": len(rs),
            "vehicle_stages": sum(r["vehicle_stages"] for r in rs),
            "violations": sum(r["violations"] for r in rs),
            "fault_events": sum(r["fault_events"] + r["process_events"] for r in rs),
            "dropped": sum(r["dropped_fault"] + r["dropped_range"] for r in rs),
            "contingency_stages": sum(r["contingency_stages"] for r in rs),
            "mean_return_ratio": float(np.mean(ratios)) if ratios else None,
            "min_return_ratio": float(np.min(ratios)) if ratios else None,
        }
    kinds = sorted({k for r in rows for k in r["kinds"]})
    return {"missions": rows, "summary": summary, "kinds_covered": kinds, "stages": stages, "n": N,
            "budget_s": BUDGET_S}


# --------------------------------------------------------------------------- (b) memory, 30 % loss


def _memory_mission(args: tuple[str, int, int, float]) -> dict[str, Any]:
    """One in-memory mission under global loss ``p`` (a worker-process entry point)."""
    from coordinator.mission.analysis import segments
    from coordinator.mission.memory_team import run_lattice_memory_mission
    from netsim.faults import FaultSchedule, fault_from_dict
    from planners import LatticeSpec

    algorithm, seed, stages, p = args
    rng = np.random.default_rng([seed, 30])
    width = 60
    field = _field(rng, stages + LOOKAHEAD + 1, width)
    pos = np.asarray(_positions(rng, width), dtype=np.int64)
    spec = LatticeSpec(controls=CONTROLS, lookahead=LOOKAHEAD, min_separation=BAND[0], max_separation=BAND[1])
    t0 = time.perf_counter()
    r = run_lattice_memory_mission(spec=spec, field=field, x_min=0, positions=pos, algorithm=algorithm, stages=stages,
                                   comm_range=float(BAND[1]), faults=FaultSchedule((fault_from_dict({"kind": "loss", "p": p}),)),
                                   seed=seed, budget_s=BUDGET_S)
    gaps = np.diff(r.trajectory[1:], axis=1)
    bad = np.argwhere((gaps <= BAND[0]) | (gaps >= BAND[1]))
    late = sum(1 for rec in r.records if (rec.finished_at - rec.started_at) > 1.5 * BUDGET_S + 1e-3)
    return {
        "algorithm": algorithm, "seed": seed, "stages": stages,
        "violations": int(bad.shape[0]),
        "first_violations": [[int(k), int(a)] for k, a in bad[:3]],
        "contingency": int(sum(sum(rec.contingency.values()) for rec in r.records)),
        "disagreeing_links": int(sum(len(s["disagreeing_links"]) for s in segments(r.records, N))),
        "sent": int(r.netsim["totals"]["sent"]), "dropped_loss": int(r.netsim["totals"]["dropped_loss"]),
        "late_stages": late, "cpu_s": time.perf_counter() - t0,
    }


def clopper_pearson_upper(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided upper confidence bound of a binomial proportion (k successes in n trials)."""
    if n <= 0:
        return 1.0
    if k >= n:
        return 1.0
    from scipy.stats import beta

    return float(beta.ppf(confidence, k + 1, n - k))


def run_memory(missions_per_protocol: int, stages: int, p: float = 0.3, seed: int = 5000,
               workers: int | None = None) -> dict[str, Any]:
    """30 % loss, per protocol: violations per 10,000 vehicle-stages with a 95 % upper bound."""
    jobs = [(alg, seed + 1000 * a + i, stages, p) for a, alg in enumerate(PROTOCOLS) for i in range(missions_per_protocol)]
    workers = workers or max(1, min(len(jobs), os.cpu_count() or 1))
    t0 = time.perf_counter()
    if workers == 1:
        results = [_memory_mission(j) for j in jobs]
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as ex:
            results = list(ex.map(_memory_mission, jobs, chunksize=1))
    wall = time.perf_counter() - t0
    per: dict[str, Any] = {}
    for alg in PROTOCOLS:
        rs = [r for r in results if r["algorithm"] == alg]
        vs = N * sum(r["stages"] for r in rs)
        v = sum(r["violations"] for r in rs)
        per[alg] = {
            "missions": len(rs), "stages": sum(r["stages"] for r in rs), "vehicle_stages": vs,
            "violations": v, "per_10k": 1e4 * v / vs if vs else math.nan,
            "upper95_per_10k": 1e4 * clopper_pearson_upper(v, vs),
            "contingency": sum(r["contingency"] for r in rs),
            "disagreeing_links": sum(r["disagreeing_links"] for r in rs),
            "sent": sum(r["sent"] for r in rs), "dropped_loss": sum(r["dropped_loss"] for r in rs),
            "late_stages": sum(r["late_stages"] for r in rs),
            "violating_missions": [[r["seed"], r["first_violations"]] for r in rs if r["violations"]][:10],
        }
    return {"p": p, "stages_per_mission": stages, "per_protocol": per, "workers": workers, "wall_s": wall}


# --------------------------------------------------------------------------- entry points


def run(quick: bool) -> dict[str, Any]:
    """Both sections; ``quick``: a few short missions (a smoke test)."""
    # (b) first: its worker pool is spawned before this process opens any Zenoh session.
    if quick:
        memory = run_memory(4, 25)
        return {"processes": run_processes(3, 10), "memory": memory, "goals": GOALS}
    memory = run_memory(50, 300)  # 15,000 stages = 105,000 vehicle-stages per protocol
    return {"processes": run_processes(24, 30), "memory": memory, "goals": GOALS}


def _table(headers: list[str], rows: list[list[Any]]) -> str:
    from coordinator.cli.output import table

    return table(headers, rows, right=[False] + [True] * (len(headers) - 1))


def _goal(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def render(result: dict[str, Any]) -> str:
    """The campaign tables."""
    out = []
    pr = result["processes"]
    out.append(f"(a) real processes: {len(pr['missions'])} missions x {pr['stages']} stages, N = {pr['n']}, "
               f"deadline {pr['budget_s']:g} s; kinds covered: {', '.join(pr['kinds_covered'])}")
    rows = []
    for r in pr["missions"]:
        ratio = "-" if r["return_ratio"] is None else f"{r['return_ratio']:.3f}"
        rows.append([r["mission"], r["class"], r["algorithm"], ",".join(r["kinds"]),
                     r["fault_events"] + r["process_events"], r["dropped_fault"] + r["dropped_range"], r["delayed"],
                     r["duplicated"], r["violations"], r["contingency_stages"], ratio, f"{r['wall_s']:.1f}"])
    out.append(_table(["#", "class", "protocol", "faults", "applied", "dropped", "delayed", "dup", "violations",
                       "contingency", "return", "wall s"], rows))
    out.append("")
    rows = []
    for cls, s in pr["summary"].items():
        mean = "-" if s["mean_return_ratio"] is None else f"{s['mean_return_ratio']:.3f}"
        low = "-" if s["min_return_ratio"] is None else f"{s['min_return_ratio']:.3f}"
        rows.append([cls, s["missions"], s["vehicle_stages"], s["fault_events"], s["dropped"], s["violations"],
                     s["contingency_stages"], mean, low])
    out.append(_table(["class", "missions", "vehicle-stages", "fault events", "dropped", "violations",
                       "contingency", "mean return", "min return"], rows))
    safe = pr["summary"].get("safe", {}).get("violations", 0)
    out.append(f"safe class: {safe} violations (goal {GOALS['safe_violations']}: "
               f"{_goal(safe <= GOALS['safe_violations'])}); return = team return / fault-free centralised")
    out.append("")
    mem = result["memory"]
    out.append(f"(b) in memory, {100 * mem['p']:.0f}% loss on every link, N = {N}, L = {LOOKAHEAD}, "
               f"{mem['stages_per_mission']} stages per mission ({mem['workers']} workers, {mem['wall_s']:.0f} s)")
    rows = []
    for alg, s in mem["per_protocol"].items():
        rows.append([alg, s["missions"], s["stages"], s["vehicle_stages"], s["sent"], s["dropped_loss"],
                     s["violations"], f"{s['per_10k']:.3f}", f"{s['upper95_per_10k']:.3f}", s["contingency"],
                     s["disagreeing_links"], s["late_stages"],
                     _goal(s["upper95_per_10k"] < GOALS["loss30_per_10k"])])
    out.append(_table(["protocol", "missions", "stages", "vehicle-stages", "sent", "lost", "violations",
                       "per 10k", "95% upper", "contingency", "disagree", "late", "goal < 1"], rows))
    out.append("  per 10k: violating (stage, pair) per 10,000 vehicle-stages; 95% upper: one-sided "
               "Clopper-Pearson bound (the goal is judged on the bound)")
    return "\n".join(out)
