"""Benchmark of the plane world (paper Example 2, Sections 3.3 and 5.1).

The paper's setting: three UAVs, k = 50 candidate paths each, sensor width w = 1 km,
separation band (0.2 km, 2 km), over seeded :func:`planners.plane.world.random_world`
scenarios (20 threats, 15 targets, 10 km x 10 km).  Per scenario the candidates are
generated once and every algorithm plans over the same candidate sets.

Measured: mean targets sensed (summed over the UAVs, as the paper counts) by the optimum
(chain DP, Algorithm 3.3), brute force and best leader (Algorithm 5.1); how often best
leader finds the optimum; how many scenarios have no feasible joint plan; and the time of
candidate generation, of the pair build, of brute force over the 50^3 combinations, of
the chain DP and of best leader (paper, 2003 hardware: 522 s, 13.3 s, 1.2 s).  Goals:
whole plan (candidates included) < 0.5 s, chain DP and best leader < 5 ms.

Planner times: *cold* is the first run on a freshly built problem (what one
``simulate_plane`` call pays, lazy pair transposes included), *warm* the best of
:data:`REPEATS` further runs; the tables give the median and maximum over the scenarios,
and the goals are judged on the cold maximum.  Single runs on a shared machine: expect
jitter of a few milliseconds in the candidate generation.  Also writes one figure per algorithm for
:data:`FIGURE_SEED` (paper Figures 3-5 and 9) to ``bench/results/plane_<algorithm>.png``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coordinator.central.plane import plane_problem, simulate_plane
from coordinator.figures.plane import plot_plane
from planners import ALGORITHMS, ChainProblem, InfeasibleError, Plan, plan_candidates
from planners import InfeasibleError as PlannerInfeasible
from planners.plane.candidates import VehicleCandidates, team_candidates
from planners.plane.world import PlaneWorld, random_world

__all__ = ["NAME", "TITLE", "SCENARIOS", "QUICK_SCENARIOS", "FIGURE_SEED", "run", "render"]

NAME = "plane"
TITLE = "plane world (Example 2): 3 UAVs, k = 50, w = 1 km, separation (0.2, 2) km"
#: Seeds 0 .. SCENARIOS-1 (quick: QUICK_SCENARIOS).
SCENARIOS = 100
QUICK_SCENARIOS = 10
#: Runs per planner and scenario; the best is kept.
REPEATS = 3
#: Scenario drawn in the figures (best leader finds a plan, but a longer one than the optimum).
FIGURE_SEED = 32
#: Paper, Section 3 / 5 (Example 2): seconds on the authors' machine.
PAPER_S = {"brute-force": 522.0, "optimal": 13.3, "best-leader": 1.2}
GOAL_WHOLE_S = 0.5
GOAL_PLANNER_S = 0.005
RESULTS_DIR = Path(__file__).resolve().parent / "results"

_TIMED = ("optimal", "optimal-naive", "best-leader", "best-paths", "brute-force")


def _timed(
    world: PlaneWorld, cands: Sequence[VehicleCandidates], problem: ChainProblem, algorithm: str, repeats: int
) -> tuple[Plan | None, float, float]:
    """(plan or None if infeasible, cold time, best warm time).

    Cold: the first run on a freshly built problem (the planners cache pair transposes
    lazily, so this is what one ``simulate_plane`` call pays).  Warm: the best of
    `repeats` further runs on `problem`.
    """
    fresh = plane_problem(world, cands)
    t0 = time.perf_counter()
    try:
        plan: Plan | None = plan_candidates(fresh, algorithm)
    except PlannerInfeasible:
        plan = None
    cold = time.perf_counter() - t0
    warm = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        try:
            plan_candidates(problem, algorithm)
        except PlannerInfeasible:
            pass
        warm = min(warm, time.perf_counter() - t0)
    return plan, cold, warm


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "mean": None, "p95": None, "max": None}
    p95 = statistics.quantiles(values, n=20, method="inclusive")[-1] if len(values) > 1 else values[0]
    return {"median": statistics.median(values), "mean": statistics.fmean(values), "p95": p95, "max": max(values)}


def _mean(values: Sequence[float]) -> float | None:
    return statistics.fmean(values) if values else None


def _figures(out_dir: Path) -> dict[str, Any]:
    """One PNG per algorithm for FIGURE_SEED, plus the candidate set alone (Figure 4)."""
    world = random_world(FIGURE_SEED)
    first = simulate_plane(world, "optimal")
    files = {"candidates": str(plot_plane(world, first.candidates, None, out_dir / "plane_candidates.png",
                                          f"seed {FIGURE_SEED}: {world.k} candidate paths per UAV"))}
    summary = {}
    for algorithm in ALGORITHMS:
        res = simulate_plane(world, algorithm, candidates=first.candidates)
        note = f" (fallback {res.plan.fallback})" if res.plan.fallback else ""
        lead = f", leader UAV {res.plan.leader + 1}" if res.plan.leader is not None else ""
        files[algorithm] = str(plot_plane(world, res.candidates, res.choices, out_dir / f"plane_{algorithm}.png",
                                          f"seed {FIGURE_SEED}, {algorithm}{note}{lead}"))
        summary[algorithm] = {
            "choices": list(res.choices),
            "team_targets": res.team_targets,
            "distinct_targets": res.distinct_targets,
            "total_length_km": res.total_length_km,
            "fallback": res.plan.fallback,
            "leader": res.plan.leader,
        }
    return {"seed": FIGURE_SEED, "files": files, "plans": summary}


def run(quick: bool = False, *, figures: bool = True, out_dir: Path = RESULTS_DIR) -> dict[str, Any]:
    """Measure the plane world over seeded scenarios.

    Parameters
    ----------
    quick : bool
        10 scenarios instead of 100.
    figures : bool
        Also write the PNGs of :data:`FIGURE_SEED` to `out_dir`.
    out_dir : Path
        Where the figures go (default ``bench/results``).

    Returns
    -------
    dict
        JSON-serialisable: ``settings``, ``counts``, ``targets`` (means), ``best_leader``
        (agreement with the optimum), ``timings_s`` (median / mean / max per stage),
        ``goals`` (pass flags), ``paper_s``, ``per_scenario`` and ``figures``.
    """
    n = QUICK_SCENARIOS if quick else SCENARIOS
    rows: list[dict[str, Any]] = []
    keys = ("candidates", "problem", "whole", *_TIMED, *(f"{a} cold" for a in _TIMED))
    times: dict[str, list[float]] = {k: [] for k in keys}
    for seed in range(n):
        world = random_world(seed)
        row: dict[str, Any] = {"seed": seed}
        t0 = time.perf_counter()
        cands = team_candidates(world)
        times["candidates"].append(time.perf_counter() - t0)
        row["k"] = [c.k for c in cands]
        try:
            res = simulate_plane(world, "optimal", candidates=cands)
        except InfeasibleError as exc:
            rows.append({**row, "feasible": False, "reason": str(exc)})
            continue
        problem = res.problem
        times["problem"].append(res.problem_time_s)
        plans: dict[str, Plan | None] = {}
        for algorithm in _TIMED:
            plan, cold, warm = _timed(world, cands, problem, algorithm, 1 if algorithm == "brute-force" else REPEATS)
            plans[algorithm] = plan
            times[algorithm].append(warm)
            times[f"{algorithm} cold"].append(cold)
        times["whole"].append(times["candidates"][-1] + res.problem_time_s + times["optimal cold"][-1])
        opt = plans["optimal"]
        assert opt is not None and opt.team_return == res.plan.team_return
        bf, bl = plans["brute-force"], plans["best-leader"]
        assert bf is not None and bf.team_return == opt.team_return, seed  # brute force = optimum
        bl_res = simulate_plane(world, "best-leader", candidates=res.candidates) if bl is not None else None
        sensed = [set(u.targets) for u in res.uavs]
        row.update(
            feasible=True,
            optimal_targets=res.team_targets,
            optimal_distinct=res.distinct_targets,
            optimal_length_km=res.total_length_km,
            brute_force_targets=simulate_plane(world, "brute-force", candidates=res.candidates).team_targets,
            best_leader_targets=bl_res.team_targets if bl_res else None,
            best_leader_length_km=bl_res.total_length_km if bl_res else None,
            best_leader_leader=bl.leader if bl else None,
            best_leader_optimal=bool(bl is not None and bl.team_return == opt.team_return),
            best_leader_optimal_targets=bool(bl_res is not None and bl_res.team_targets == res.team_targets),
            best_paths_feasible=plans["best-paths"] is not None,
            same_targets_all_uavs=all(s == sensed[0] for s in sensed),
        )
        rows.append(row)

    feas = [r for r in rows if r["feasible"]]
    bl_ok = [r for r in feas if r["best_leader_targets"] is not None]
    no_cands = [r for r in rows if not r["feasible"] and 0 in r.get("k", [])]
    # best leader with the simulation's fallback (infeasible -> the optimum)
    bl_fb = [r["best_leader_targets"] if r["best_leader_targets"] is not None else r["optimal_targets"] for r in feas]
    timings = {k: _stats(v) for k, v in times.items()}
    result: dict[str, Any] = {
        "settings": {"scenarios": n, "seeds": [0, n - 1], "n_vehicles": 3, "n_threats": 20, "n_targets": 15,
                     "k": 50, "sensor_width_km": 1.0, "min_separation_km": 0.2, "max_separation_km": 2.0,
                     "samples": 101, "area_km": [10.0, 10.0], "repeats": REPEATS},
        "counts": {
            "scenarios": n,
            "feasible": len(feas),
            "infeasible": n - len(feas),
            "infeasible_no_candidates": len(no_cands),
            "best_leader_infeasible": len(feas) - len(bl_ok),
            "best_paths_infeasible": sum(not r["best_paths_feasible"] for r in feas),
        },
        "targets": {
            "optimal": _mean([r["optimal_targets"] for r in feas]),
            "brute_force": _mean([r["brute_force_targets"] for r in feas]),
            "best_leader_when_feasible": _mean([r["best_leader_targets"] for r in bl_ok]),
            "optimal_on_same_scenarios": _mean([r["optimal_targets"] for r in bl_ok]),
            "best_leader_with_fallback": _mean(bl_fb),
            "optimal_distinct": _mean([r["optimal_distinct"] for r in feas]),
        },
        "best_leader": {
            "finds_optimum_of_feasible": (sum(r["best_leader_optimal"] for r in feas) / len(feas)) if feas else None,
            "finds_optimum_when_it_finds_a_plan": (
                sum(r["best_leader_optimal"] for r in bl_ok) / len(bl_ok) if bl_ok else None
            ),
            "same_targets_when_it_finds_a_plan": (
                sum(r["best_leader_optimal_targets"] for r in bl_ok) / len(bl_ok) if bl_ok else None
            ),
        },
        "single_file": {
            "all_uavs_sense_the_same_targets": (sum(r["same_targets_all_uavs"] for r in feas) / len(feas))
            if feas else None,
        },
        "timings_s": timings,
        "goals": {
            "whole_plan_max_s": GOAL_WHOLE_S,
            "planner_max_s": GOAL_PLANNER_S,
            "whole_plan_ok": bool(times["whole"]) and max(times["whole"]) < GOAL_WHOLE_S,
            "chain_dp_ok": bool(times["optimal cold"]) and max(times["optimal cold"]) < GOAL_PLANNER_S,
            "best_leader_ok": bool(times["best-leader cold"]) and max(times["best-leader cold"]) < GOAL_PLANNER_S,
        },
        "paper_s": PAPER_S,
        "per_scenario": rows,
    }
    if figures:
        out_dir.mkdir(parents=True, exist_ok=True)
        result["figures"] = _figures(out_dir)
    return result


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _ms(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{x * 1e3:.3f}" if x < 0.01 else f"{x * 1e3:.1f}"


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    cells = [list(headers), *[list(r) for r in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]

    def line(r: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))).rstrip()

    return "\n".join([line(cells[0]), line(["-" * w for w in widths]), *(line(r) for r in cells[1:])])


def render(result: dict[str, Any]) -> str:
    """The readable tables of a :func:`run` result."""
    c, t, b, tm, g = result["counts"], result["targets"], result["best_leader"], result["timings_s"], result["goals"]
    pct = lambda x: "-" if x is None else f"{100 * x:.0f}%"  # noqa: E731
    head = (
        f"{c['scenarios']} scenarios: {c['feasible']} feasible, {c['infeasible']} without a feasible joint plan "
        f"({c['infeasible_no_candidates']} of them a UAV without candidates); best leader finds no plan in "
        f"{c['best_leader_infeasible']} of the {c['feasible']} feasible ones (best paths: {c['best_paths_infeasible']})"
    )
    targets = _table(
        ["mean targets sensed (team, per-UAV counted)", "value"],
        [
            ["optimal (chain DP)", _fmt(t["optimal"])],
            ["brute force", _fmt(t["brute_force"])],
            ["best leader, where it finds a plan", _fmt(t["best_leader_when_feasible"])],
            ["  optimal on those scenarios", _fmt(t["optimal_on_same_scenarios"])],
            ["best leader with fallback to optimal", _fmt(t["best_leader_with_fallback"])],
            ["optimal, distinct targets", _fmt(t["optimal_distinct"])],
        ],
    )
    agree = _table(
        ["best leader vs optimum", "fraction"],
        [
            ["finds the exact optimum, of all feasible", pct(b["finds_optimum_of_feasible"])],
            ["finds the exact optimum, when it finds a plan", pct(b["finds_optimum_when_it_finds_a_plan"])],
            ["senses as many targets, when it finds a plan", pct(b["same_targets_when_it_finds_a_plan"])],
            ["optimal plans where all UAVs sense the same targets",
             pct(result["single_file"]["all_uavs_sense_the_same_targets"])],
        ],
    )
    names = [
        ("candidate generation", "candidates", None),
        ("pair build (explicit_problem)", "problem", None),
        ("brute force (50^3)", "brute-force", "brute-force"),
        ("chain DP (optimal)", "optimal", "optimal"),
        ("chain DP as written (optimal-naive)", "optimal-naive", None),
        ("best leader", "best-leader", "best-leader"),
        ("best paths (= leader-1 wave here)", "best-paths", None),
        ("whole plan (candidates + pairs + DP)", "whole", None),
    ]
    paper = result["paper_s"]
    def cells(key: str) -> list[str]:
        cold = tm.get(f"{key} cold")
        warm = [_ms(tm[key]["median"]), _ms(tm[key]["max"])]
        return [_ms(cold["median"]), _ms(cold["max"]), *warm] if cold else [*warm, "", ""]

    timing = _table(
        ["time", "median ms", "max ms", "warm median", "warm max", "paper s"],
        [[label, *cells(key), f"{paper[p]:g}" if p else ""] for label, key, p in names],
    )
    def goal(label: str, key: str, limit: float, flag: bool) -> str:
        st = tm[key]
        return (f"{label} < {limit * 1e3:g} ms: {'met' if flag else 'MISSED'} "
                f"(max {_ms(st['max'])} ms, p95 {_ms(st['p95'])} ms)")

    goals = "goals, judged on the worst cold time over the scenarios:\n  " + "\n  ".join([
        goal("whole plan", "whole", g["whole_plan_max_s"], g["whole_plan_ok"]),
        goal("chain DP", "optimal cold", g["planner_max_s"], g["chain_dp_ok"]),
        goal("best leader", "best-leader cold", g["planner_max_s"], g["best_leader_ok"]),
    ])
    parts = [head, "", targets, "", agree, "", timing, "", goals]
    fig = result.get("figures")
    if fig:
        parts += ["", f"figures (seed {fig['seed']}): " + ", ".join(Path(p).name for p in fig["files"].values())]
    return "\n".join(parts)


if __name__ == "__main__":
    import sys

    print(render(run(quick="--quick" in sys.argv[1:])))
