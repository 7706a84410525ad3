"""Planner benchmark (issue 2): speed of every algorithm, scaling of the optimum, heuristic quality.

Three sections, all seeded:

``mission``
    The paper's Example 1 setting (N = 7, L = 5, U = {-2..2}, band (1, 5)) on a random
    field 60 wide: a receding-horizon mission driven by the exact optimum. At stage k the
    team is on row k and every algorithm plans rows k+1..k+L from the same positions;
    the team then executes the first step of the optimal plan. Per stage each algorithm's
    time is the best of a few calls of :func:`planners.plan_lattice` (whole call: building
    the problem included); reported is the median over stages. The naive M-matrix
    reference runs on a few of the same stages, and its ratio to the fast DP is taken on
    those stages only.
``scaling``
    The exact optimum for N = 7, 50, 200, 1000 at L = 5 and for L = 3..6 at N = 7, each on
    a short mission of its own: the whole ``plan_lattice`` call and the chain DP alone
    (:func:`planners.chain_dp.chain_dp` on a prebuilt problem), with the growth exponent
    in N fitted by least squares on log-log medians. The one-off build of the spacing-pair
    cache for each L is timed separately.
``quality``
    Independent random stages (N = 7, L = 5, random field window and spacings): how often
    best leader (5.1) and optimal best path (6.1) reach the optimum, how close they come,
    and how often J_best-leader > J_best-paths (Lemma 6.2 claims never).

Closeness is reported shift-invariantly. Every joint plan visits exactly N·L cells, so
adding a constant to the field adds N·L times it to every plan and changes no decision;
``J/J_opt (shifted)`` is the ratio after shifting the window so its smallest cell is 0
(all returns then >= 0, so the ratio is in [0, 1] whenever J_opt > 0). ``score`` is
``(J - J_worst) / (J_opt - J_worst)`` with J_worst the worst feasible joint plan (the
chain DP on negated returns): 1 at the optimum, 0 at the worst plan, invariant to shifts
and scales of the field. A heuristic that finds no plan is counted as a failure and left
out of the means.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bench import table
from planners import FieldWindow, InfeasibleError, LatticeSpec, lattice_problem, plan_lattice
from planners.chain_dp import chain_dp
from planners.lattice import spacing_pairs

TITLE = "centralised planners on the lattice world (Example 1 of Beard & McLain 2003)"

#: Goals of issue 2.
GOALS = {
    "optimal_ms": 10.0,
    "speedup": 300.0,
    "best_leader_ms": 2.0,
    "best_paths_ms": 5.0,
    "n1000_s": 2.0,
}

HEURISTICS = ("best-leader", "best-paths")
ALGS = ("optimal",) + HEURISTICS
SPACINGS = (2, 3, 4)  # inside the default band (1, 5)


# --------------------------------------------------------------------------- helpers


def random_field(
    rng: np.random.Generator,
    n_rows: int,
    width: int,
    opportunity: float = 0.15,
    hazard: float = 0.10,
    max_gain: float = 5.0,
    max_loss: float = 8.0,
) -> np.ndarray:
    """A field of opportunities (> 0) and hazards (< 0) on a zero background, quantised to 1/64."""
    u = rng.random((n_rows, width))
    field = np.zeros((n_rows, width))
    opp = u < opportunity
    haz = (u >= opportunity) & (u < opportunity + hazard)
    field[opp] = rng.uniform(0.5, max_gain, size=int(opp.sum()))
    field[haz] = -rng.uniform(0.5, max_loss, size=int(haz.sum()))
    return np.round(field * 64.0) / 64.0


def team(rng: np.random.Generator, n: int, x0: int) -> np.ndarray:
    """``n`` positions from ``x0`` with random spacings in :data:`SPACINGS`."""
    gaps = rng.choice(SPACINGS, size=n - 1) if n > 1 else np.zeros(0, dtype=np.int64)
    return (x0 + np.concatenate([[0], np.cumsum(gaps)])).astype(np.int64)


def best_of(fn: Callable[[], Any], repeats: int) -> tuple[float, Any, BaseException | None]:
    """Shortest wall time of ``repeats`` calls, the last result, and the exception if it raised."""
    best, out, err = math.inf, None, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        try:
            out = fn()
        except InfeasibleError as exc:  # a heuristic may find nothing: time it anyway
            err = exc
        best = min(best, time.perf_counter() - t0)
    return best, out, err


def summary(xs: list[float]) -> dict[str, float]:
    """Median, 90th percentile, min and max of timings."""
    arr = np.asarray(xs, dtype=np.float64)
    return {
        "median": float(np.median(arr)),
        "p90": float(np.percentile(arr, 90)),
        "min": float(arr.min()),
        "max": float(arr.max()),
        "n": int(arr.shape[0]),
    }


def loglog_slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def window(field: np.ndarray, k: int, lookahead: int) -> FieldWindow:
    """Rows k+1 .. k+L of the field, as the team on row k sees them."""
    return FieldWindow(0, field[k + 1 : k + 1 + lookahead])


# --------------------------------------------------------------------------- mission


def mission_section(quick: bool) -> dict[str, Any]:
    """Example 1: N = 7, L = 5, |U| = 5; every algorithm on the stages of one mission."""
    spec = LatticeSpec()
    n, width = 7, 60
    stages = 5 if quick else 24
    repeats = 1 if quick else 5
    naive_stages = 1 if quick else 4
    rng = np.random.default_rng(20030609)
    field = random_field(rng, stages + spec.lookahead + 1, width)
    pos = np.arange(n, dtype=np.int64) * 3 + (width // 2 - 9)

    # The spacing-pair cache is built once per (U, L, band): warm it for every spacing the
    # band allows, so that no stage pays for it (its cost is reported by the cache section).
    for d in SPACINGS:
        spacing_pairs(spec, d)
    for alg in ALGS:
        plan_lattice(spec, window(field, 0, spec.lookahead), pos, alg)

    times: dict[str, list[float]] = {a: [] for a in ALGS}
    times["optimal: build problem"] = []
    times["optimal: chain DP only"] = []
    returns: dict[str, list[float | None]] = {a: [] for a in ALGS}
    failures = dict.fromkeys(HEURISTICS, 0)
    stage_positions: list[list[int]] = []
    collected = 0.0
    naive_at = sorted({int(round(i * (stages - 1) / max(1, naive_stages - 1))) for i in range(naive_stages)})
    naive: list[dict[str, Any]] = []
    for k in range(stages):
        win = window(field, k, spec.lookahead)
        stage_positions.append(pos.tolist())
        plans = {}
        for alg in ALGS:
            t, plan, err = best_of(lambda a=alg: plan_lattice(spec, win, pos, a), repeats)
            times[alg].append(t)
            returns[alg].append(None if err else plan.team_return)
            if err:
                failures[alg] += 1
            plans[alg] = plan
        t_build, problem, _ = best_of(lambda: lattice_problem(spec, win, pos), repeats)
        t_dp, _, _ = best_of(lambda: chain_dp(problem), repeats)
        times["optimal: build problem"].append(t_build)
        times["optimal: chain DP only"].append(t_dp)
        if k in naive_at:
            t_naive, plan_naive, _ = best_of(lambda: plan_lattice(spec, win, pos, "optimal-naive"), 1)
            naive.append(
                {
                    "stage": k,
                    "naive_s": t_naive,
                    "fast_s": times["optimal"][-1],
                    "ratio": t_naive / times["optimal"][-1],
                    "same_plan": plan_naive.choices == plans["optimal"].choices
                    and plan_naive.team_return == plans["optimal"].team_return,
                }
            )
        # Execute the first step of the optimal plan and collect the next row's returns.
        pos = plans["optimal"].paths[:, 0].copy()
        collected += float(field[k + 1, pos].sum())
    fast_on_naive = statistics.median(s["fast_s"] for s in naive)
    naive_median = statistics.median(s["naive_s"] for s in naive)
    return {
        "n_vehicles": n,
        "lookahead": spec.lookahead,
        "controls": list(spec.controls),
        "band": [spec.min_separation, spec.max_separation],
        "field_width": width,
        "stages": stages,
        "repeats_per_stage": repeats,
        "times_s": {k: summary(v) for k, v in times.items()},
        "per_stage_s": times,
        "team_returns": returns,
        "heuristic_failures": failures,
        "mission_return_optimal": collected,
        "positions": stage_positions,
        "naive": {
            "stages": naive,
            "median_naive_s": naive_median,
            "median_fast_s_same_stages": fast_on_naive,
            "speedup": naive_median / fast_on_naive,
            "all_same_plan": all(s["same_plan"] for s in naive),
        },
    }


# --------------------------------------------------------------------------- cache

LOOKAHEADS = (3, 4, 5, 6)


def cache_section() -> dict[str, Any]:
    """One-off cost of the spacing-pair cache per look-ahead (all spacings of the band).

    Run first, in a fresh process, so the cache is cold; the planners reuse it at every
    stage and for every link of the same spacing.
    """
    rows = []
    for lookahead in LOOKAHEADS:
        spec = LatticeSpec(lookahead=lookahead)
        t0 = time.perf_counter()
        nnz = [spacing_pairs(spec, d).nnz for d in SPACINGS]
        rows.append(
            {
                "lookahead": lookahead,
                "n_paths": spec.n_paths,
                "build_s": time.perf_counter() - t0,
                "nnz_per_spacing": dict(zip(map(str, SPACINGS), nnz)),
                "pair_fraction": float(np.mean(nnz) / spec.n_paths**2),
            }
        )
    return {"spacings": list(SPACINGS), "by_lookahead": rows}


# --------------------------------------------------------------------------- scaling


def _scaling_run(spec: LatticeSpec, n: int, stages: int, repeats: int, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    reach = spec.reach
    pos = team(rng, n, 2 * reach + 5)
    width = int(pos[-1]) + 2 * reach + 6
    field = random_field(rng, stages + spec.lookahead + 1, width)
    for d in SPACINGS:  # warm the spacing-pair cache (one-off, reported separately)
        spacing_pairs(spec, d)
    whole, dp_only = [], []
    for k in range(stages):
        win = window(field, k, spec.lookahead)
        t, plan, _ = best_of(lambda: plan_lattice(spec, win, pos, "optimal"), repeats)
        problem = lattice_problem(spec, win, pos)
        t_dp, _, _ = best_of(lambda: chain_dp(problem), repeats)
        whole.append(t)
        dp_only.append(t_dp)
        pos = plan.paths[:, 0].copy()
    return {"n_vehicles": n, "lookahead": spec.lookahead, "whole_s": summary(whole), "chain_dp_s": summary(dp_only)}


def scaling_section(quick: bool) -> dict[str, Any]:
    """Time per stage of the exact optimum against N (L = 5) and against L (N = 7)."""
    by_n = []
    for i, n in enumerate((7, 50, 200, 1000)):
        stages = (2 if quick else 4) if n >= 1000 else (2 if quick else 10)
        repeats = 1 if quick or n >= 1000 else 3
        by_n.append(_scaling_run(LatticeSpec(), n, stages, repeats, seed=100 + i))
    ns = [r["n_vehicles"] for r in by_n]
    by_l = []
    for lookahead in LOOKAHEADS:
        spec = LatticeSpec(lookahead=lookahead)
        r = _scaling_run(spec, 7, 2 if quick else 10, 1 if quick else 3, seed=200 + lookahead)
        r["n_paths"] = spec.n_paths
        by_l.append(r)
    return {
        "by_n": by_n,
        "exponent_whole": loglog_slope(ns, [r["whole_s"]["median"] for r in by_n]),
        "exponent_chain_dp": loglog_slope(ns, [r["chain_dp_s"]["median"] for r in by_n]),
        "by_lookahead": by_l,
    }


# --------------------------------------------------------------------------- quality


def quality_section(quick: bool) -> dict[str, Any]:
    """Heuristic quality on independent random stages (N = 7, L = 5)."""
    spec = LatticeSpec()
    n, width = 7, 60
    n_stages = 30 if quick else 240
    rng = np.random.default_rng(6_2)
    rows = []
    for _ in range(n_stages):
        rows_field = random_field(rng, spec.lookahead, width)
        span = 4 * (n - 1)
        pos = team(rng, n, int(rng.integers(0, width - span)))
        win = FieldWindow(0, rows_field)
        opt = plan_lattice(spec, win, pos, "optimal").team_return
        problem = lattice_problem(spec, win, pos)
        neg = [np.where(np.isfinite(v.returns), -v.returns, -np.inf) for v in problem.vehicles]
        worst = -chain_dp(problem.with_returns(neg)).value
        shift = max(0.0, -float(rows_field.min())) * n * spec.lookahead
        row: dict[str, Any] = {"optimal": opt, "worst": worst, "shift": shift}
        for alg in HEURISTICS:
            try:
                row[alg] = plan_lattice(spec, win, pos, alg).team_return
            except InfeasibleError:
                row[alg] = None
        rows.append(row)

    out: dict[str, Any] = {"stages": n_stages, "n_vehicles": n, "lookahead": spec.lookahead, "field_width": width}
    for alg in HEURISTICS:
        ok = [r for r in rows if r[alg] is not None]
        shifted = [(r[alg] + r["shift"]) / (r["optimal"] + r["shift"]) for r in ok if r["optimal"] + r["shift"] > 0]
        score = [(r[alg] - r["worst"]) / (r["optimal"] - r["worst"]) for r in ok if r["optimal"] > r["worst"]]
        gap = [(r["optimal"] - r[alg]) / abs(r["optimal"]) for r in ok if r["optimal"] != 0]
        out[alg] = {
            "reached_optimum": sum(r[alg] == r["optimal"] for r in ok),
            "failed": n_stages - len(ok),
            "mean_ratio_shifted": float(np.mean(shifted)),
            "mean_score": float(np.mean(score)),
            "min_score": float(np.min(score)),
            "mean_gap_rel_abs_opt": float(np.mean(gap)),
            "mean_ratio_where_opt_positive": float(np.mean([r[alg] / r["optimal"] for r in ok if r["optimal"] > 0])),
            "stages_opt_positive": sum(r["optimal"] > 0 for r in ok),
        }
    both = [r for r in rows if r["best-leader"] is not None and r["best-paths"] is not None]
    out["lemma_6_2"] = {
        "compared": len(both),
        "leader_above_paths": sum(r["best-leader"] > r["best-paths"] for r in both),
        "leader_below_paths": sum(r["best-leader"] < r["best-paths"] for r in both),
        "equal": sum(r["best-leader"] == r["best-paths"] for r in both),
    }
    out["stages_detail"] = rows
    return out


# --------------------------------------------------------------------------- entry points


def run(quick: bool = False) -> dict[str, Any]:
    """All three sections."""
    cache = cache_section()  # first: the cache is cold only now
    return {
        "goals": GOALS,
        "cache": cache,
        "mission": mission_section(quick),
        "scaling": scaling_section(quick),
        "quality": quality_section(quick),
    }


def _ms(s: float) -> str:
    return f"{s * 1e3:.2f}"


def _goal(ok: bool) -> str:
    return "ok" if ok else "MISSED"


def render(result: dict[str, Any]) -> str:
    """Readable tables of :func:`run`'s result."""
    g, m, sc, q = result["goals"], result["mission"], result["scaling"], result["quality"]
    out = []
    t = m["times_s"]
    out.append(
        f"Mission: N = {m['n_vehicles']}, L = {m['lookahead']}, U = {m['controls']}, band {tuple(m['band'])}, "
        f"width {m['field_width']}, {m['stages']} stages (best of {m['repeats_per_stage']} calls per stage)"
    )
    goal_of = {"optimal": g["optimal_ms"], "best-leader": g["best_leader_ms"], "best-paths": g["best_paths_ms"]}
    rows = []
    for alg in ("optimal", "optimal: build problem", "optimal: chain DP only", "best-leader", "best-paths"):
        s = t[alg]
        goal = goal_of.get(alg)
        rows.append(
            [
                alg,
                _ms(s["median"]),
                _ms(s["p90"]),
                _ms(s["max"]),
                f"<= {goal:g}" if goal else "",
                _goal(s["median"] * 1e3 <= goal) if goal else "",
            ]
        )
    out.append(table(["algorithm", "median ms", "p90 ms", "max ms", "goal ms", ""], rows))
    nv = m["naive"]
    out.append(
        f"naive reference (M matrix) on stages {[s['stage'] for s in nv['stages']]}: median {nv['median_naive_s']:.2f} s "
        f"vs fast {_ms(nv['median_fast_s_same_stages'])} ms on the same stages -> {nv['speedup']:.0f}x "
        f"(goal >= {g['speedup']:g}x: {_goal(nv['speedup'] >= g['speedup'])}); same plans: {nv['all_same_plan']}"
    )
    fails = m["heuristic_failures"]
    out.append(f"heuristic failures: {fails}; mission return (optimal): {m['mission_return_optimal']:g}")
    out.append("")
    out.append("Scaling of the exact optimum, L = 5 (time per stage; whole = plan_lattice incl. building the problem)")
    rows = [
        [str(r["n_vehicles"]), _ms(r["whole_s"]["median"]), _ms(r["chain_dp_s"]["median"]), str(r["whole_s"]["n"])]
        for r in sc["by_n"]
    ]
    out.append(table(["N", "whole ms", "chain DP ms", "stages"], rows))
    n1000 = sc["by_n"][-1]["whole_s"]["median"]
    out.append(
        f"fitted exponent in N: whole {sc['exponent_whole']:.2f}, chain DP {sc['exponent_chain_dp']:.2f}; "
        f"N = 1000: {n1000:.2f} s per stage (goal < {g['n1000_s']:g} s: {_goal(n1000 < g['n1000_s'])})"
    )
    out.append("")
    out.append("Scaling in the look-ahead, N = 7 (cache: one-off build of the feasible pairs of spacings 2, 3, 4)")
    rows = [
        [
            str(r["lookahead"]),
            str(r["n_paths"]),
            f"{100 * c['pair_fraction']:.1f}",
            f"{c['build_s']:.3f}",
            _ms(r["whole_s"]["median"]),
            _ms(r["chain_dp_s"]["median"]),
        ]
        for r, c in zip(sc["by_lookahead"], result["cache"]["by_lookahead"], strict=True)
    ]
    out.append(table(["L", "|P|", "pairs %", "cache s", "whole ms", "chain DP ms"], rows))
    out.append("")
    out.append(f"Quality over {q['stages']} random stages (N = {q['n_vehicles']}, L = {q['lookahead']})")
    rows = []
    for alg in HEURISTICS:
        a = q[alg]
        rows.append(
            [
                alg,
                f"{a['reached_optimum']} ({100 * a['reached_optimum'] / q['stages']:.0f}%)",
                str(a["failed"]),
                f"{a['mean_ratio_shifted']:.4f}",
                f"{a['mean_score']:.4f}",
                f"{a['min_score']:.3f}",
                f"{a['mean_ratio_where_opt_positive']:.4f} ({a['stages_opt_positive']})",
            ]
        )
    out.append(
        table(
            ["algorithm", "= optimum", "failed", "J/J_opt shifted", "mean score", "min score", "J/J_opt if J_opt>0 (n)"],
            rows,
        )
    )
    lm = q["lemma_6_2"]
    out.append(
        f"Lemma 6.2 (J_best-leader <= J_best-paths): violated on {lm['leader_above_paths']} of {lm['compared']} stages "
        f"({100 * lm['leader_above_paths'] / max(1, lm['compared']):.1f}%); best-leader below on "
        f"{lm['leader_below_paths']}, equal on {lm['equal']}"
    )
    out.append(
        "  shifted: window shifted so its minimum cell is 0 (shifts change no decision); "
        "score = (J - J_worst)/(J_opt - J_worst)"
    )
    return "\n".join(out)
