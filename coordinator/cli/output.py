"""Output of the CLI: JSON objects and readable tables.

JSON goes to stdout as exactly one object on one line (``json.dumps``, standard JSON:
no ``NaN``/``Infinity``). Readable output is plain text, aligned in columns.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from coordinator.central.lattice import SimulationResult
from planners import Plan
from scenario import LatticeField, Scenario
from scenario.problems import CandidatesProblem, LatticeProblem, Problem
from scenario.wording import counted

if TYPE_CHECKING:
    from coordinator.mission import MissionReport, PlaneMissionReport

__all__ = [
    "dumps",
    "plan_json",
    "table",
    "format_plan",
    "format_simulation",
    "format_comparison",
    "format_demo",
    "render_map",
    "format_mission",
    "format_plane_mission",
    "format_mission_row",
]


def dumps(obj: Any) -> str:
    """One line of standard JSON (refuses NaN and infinities rather than emit invalid JSON)."""
    return json.dumps(obj, allow_nan=False)


def plan_json(plan: Plan, problem: Problem) -> dict[str, Any]:
    """The ``plan --json`` object.

    Lattice: ``{"algorithm", "team_return", "paths", "elapsed_s"}`` with ``paths[n]`` the
    positions of vehicle ``n`` at steps 1..L. Candidates: ``{"algorithm", "team_return",
    "choices", "elapsed_s"}`` with a candidate index per vehicle, and with ``"encoding":
    "plane"`` the decoded ``team_targets`` and ``total_length_km`` too.
    """
    out: dict[str, Any] = {"algorithm": plan.algorithm, "team_return": plan.team_return}
    if isinstance(problem, LatticeProblem):
        assert plan.paths is not None
        out["paths"] = plan.paths.tolist()
    else:
        out["choices"] = [int(c) for c in plan.choices]
        if problem.encoding == "plane":
            from planners.plane.returns import decode_return

            targets, length_km = decode_return(plan.team_return)
            out["team_targets"], out["total_length_km"] = int(targets), float(length_km)
    out["elapsed_s"] = plan.elapsed_s
    return out


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]], right: Sequence[bool] | None = None) -> str:
    """Align ``rows`` under ``headers``; ``right[i]`` right-aligns column ``i`` (numbers)."""
    cells = [[str(h) for h in headers], *[[str(c) for c in r] for r in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    right = right if right is not None else [False] * len(headers)
    lines = []
    for r in cells:
        parts = [c.rjust(w) if ra else c.ljust(w) for c, w, ra in zip(r, widths, right)]
        lines.append("  ".join(parts).rstrip())
    return "\n".join(lines)


def _num(x: float) -> str:
    return f"{x:.10g}"


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.2f}"


def format_plan(plan: Plan, problem: Problem) -> str:
    """A readable table of one stage's plan: per vehicle, its path (or choice) and return."""
    show: Callable[[float], str] = _num
    if isinstance(problem, CandidatesProblem) and problem.encoding == "plane":
        from coordinator.central.plane import format_plane_return

        show = format_plane_return
    head = [
        f"algorithm      {plan.algorithm}",
        f"team return    {show(plan.team_return)}",
        f"planning time  {_ms(plan.elapsed_s)} ms",
    ]
    if plan.leader is not None:
        head.append(f"best leader    vehicle {plan.leader}")
    if isinstance(problem, LatticeProblem):
        assert plan.paths is not None
        w = problem.window
        rows = []
        for n, start in enumerate(problem.positions):
            path = plan.paths[n]
            r = 0.0
            for t in range(path.shape[0]):
                r = r + float(w.values_at(t + 1, path[t : t + 1])[0])
            rows.append([n, int(start), " ".join(str(int(x)) for x in path), _num(r)])
        body = table(["vehicle", "start", f"path (steps 1..{problem.spec.lookahead})", "return"], rows,
                     [True, True, False, True])
    else:
        rows = []
        for n, (v, c) in enumerate(zip(problem.problem.vehicles, plan.choices)):
            last = np.asarray(v.samples[c][-1]).tolist()
            rows.append([n, int(c), v.size, show(float(v.returns[c])), last])
        body = table(["vehicle", "choice", "of", "return", "last sample"], rows, [True, True, True, True, False])
    return "\n".join(head) + "\n\n" + body


def format_simulation(result: SimulationResult, scenario: Scenario, *, max_rows: int = 40) -> str:
    """A readable summary of a mission: totals, then one line per stage (up to ``max_rows``)."""
    times = result.plan_time_s
    team = scenario.team
    lat = scenario.lattice
    assert team is not None and lat is not None
    head = [
        f"scenario       {scenario.source}" + (f" ({scenario.description})" if scenario.description else ""),
        f"team           N = {team.n_vehicles}, L = {lat.lookahead}, |U| = {len(lat.controls)}, "
        f"band ({_num(team.min_separation)}, {_num(team.max_separation)})",
        f"algorithm      {result.algorithm}",
        f"stages         {result.stages}",
        f"team return    {_num(result.team_return)}",
        f"planning time  median {_ms(statistics.median(times))} ms, max {_ms(max(times))} ms per stage",
        f"fallbacks      {result.n_fallbacks}",
    ]
    rows = []
    for k in range(min(result.stages, max_rows)):
        rows.append(
            [
                k,
                " ".join(str(int(x)) for x in result.trajectory[k + 1]),
                _num(result.stage_returns[k]),
                _ms(times[k]),
                result.fallbacks[k] or "",
            ]
        )
    body = table(["stage", "positions after", "return", "plan ms", "fallback"], rows, [True, False, True, True, False])
    more = f"\n... {counted(result.stages - max_rows, 'more stage')} (use --json for all)" if result.stages > max_rows else ""
    return "\n".join(head) + "\n\n" + body + more


def format_comparison(results: Mapping[str, SimulationResult], reference: str = "optimal") -> str:
    """One line per algorithm: team return, ratio to ``reference``, time per stage, fallbacks."""
    ref = results[reference].team_return if reference in results else None
    rows = []
    for name, res in results.items():
        if ref is None:
            ratio = "n/a"
        elif ref == 0:
            ratio = "100.0 %" if res.team_return == 0 else "n/a"
        else:
            ratio = f"{100.0 * res.team_return / ref:.1f} %"
        t = res.plan_time_s
        rows.append([name, _num(res.team_return), ratio, _ms(statistics.median(t)), _ms(max(t)), res.n_fallbacks])
    return table(
        ["algorithm", "team return", f"vs {reference}", "median ms/stage", "max ms/stage", "fallbacks"],
        rows,
        [False, True, True, True, True, True],
    )


def render_map(field: LatticeField, trajectory: np.ndarray, *, rows: int | None = None) -> str:
    """ASCII picture of the field and a flown trajectory, the last row on top.

    ``+`` opportunity, ``-`` hazard, ``.`` nothing; vehicle ``n`` is drawn as the digit
    ``n % 10`` (0-based) at its position on every row it flew through.
    """
    traj = np.asarray(trajectory, dtype=np.int64)
    n_rows = traj.shape[0] if rows is None else min(rows, field.n_rows)
    lines = []
    for y in range(n_rows - 1, -1, -1):
        vals = field.rows[y]
        line = ["+" if v > 0 else "-" if v < 0 else "." for v in vals]
        if y < traj.shape[0]:
            for n, x in enumerate(traj[y]):
                line[int(x) - field.x_min] = str(n % 10)
        lines.append(f"{y:>4} " + "".join(line))
    return "\n".join(lines)


def _uav_digits(n: int) -> str:
    """What the digits of :func:`render_map` stand for."""
    return "UAV 0" if n == 1 else f"UAVs 0..{n - 1}"


_NAMES = {
    "optimal": "Algorithm 3.3, the exact team optimum (chain DP)",
    "optimal-naive": "Algorithm 3.3 as written (full matrix M)",
    "best-leader": "Algorithm 5.1, best leader",
    "best-paths": "Algorithm 6.1, optimal best path",
    "brute-force": "enumeration of the joint space",
}


def format_demo(scenario: Scenario, results: Mapping[str, SimulationResult]) -> str:
    """The ``coopsearch demo`` summary: the setting, the comparison, and the optimal flight."""
    team, lat = scenario.team, scenario.lattice
    assert team is not None and lat is not None
    field = lat.field
    rnd = field.random
    n_paths = len(lat.controls) ** lat.lookahead
    lines = [
        "coopsearch demo: Beard & McLain (CDC 2003), Example 1, planned centrally",
        f"  {counted(team.n_vehicles, 'UAV')}, look-ahead L = {lat.lookahead}, controls U = {list(lat.controls)} "
        f"({n_paths} paths per UAV and stage)",
        f"  spacing band {_num(team.min_separation)} < x[n+1] - x[n] < {_num(team.max_separation)} "
        "(collision avoidance / communication)",
    ]
    if rnd is not None:
        lines.append(
            f"  random field {field.width} wide, seed {rnd.seed}: {rnd.opportunity_density:.0%} opportunities, "
            f"{rnd.hazard_density:.0%} hazards"
        )
    stages = next(iter(results.values())).stages if results else 0
    lines += [f"  {counted(stages, 'stage')}, replanning every stage", "", format_comparison(results), ""]
    lines += [f"  {name:<13} {_NAMES.get(name, '')}" for name in results]
    lines.append("  (time per stage is planning time only; the paper reports about 1.6 s and 4.6 s per stage")
    lines.append("   for best leader and optimal best path in this setting)")
    best = "optimal" if "optimal" in results else next(iter(results), None)
    if best is not None:
        lines += [
            "",
            f"Flight of the {best} team (row 0 at the bottom; + opportunity, - hazard, digits: {_uav_digits(team.n_vehicles)}):",
            render_map(field, results[best].trajectory),
        ]
    return "\n".join(lines)


def format_mission(result: MissionReport) -> str:
    """A readable summary of a mission and its comparison with the centralised run."""
    j = result.to_json()
    msgs = j["messages"]["totals"]
    lat = [x for x in j["stage_latency_s"] if x is not None]
    cen = j["centralised"]
    lines = [
        f"mission {j['mission']}: {j['algorithm']} over {j['transport']}, {counted(j['stages'], 'stage')}, "
        f"{counted(len(j['trajectory'][0]), 'UAV')}",
        "",
        table(
            ["run", "team return", "median stage latency"],
            [
                ["decentralised", _num(j["team_return"]), f"{1e3 * sorted(lat)[len(lat) // 2]:.2f} ms" if lat else "-"],
                ["centralised", _num(cen["team_return"]),
                 f"{1e3 * sorted(cen['plan_time_s'])[len(cen['plan_time_s']) // 2]:.2f} ms (planning)"],
            ],
        ),
        "",
        "matches centralised: " + ("yes, at every stage" if j["matches_centralised"]
                                   else f"NO, first divergence at stage {j['first_divergence']}"),
        f"radio: {msgs['sent']} sent, {msgs['delivered']} delivered, {msgs['dropped_range']} dropped (range), "
        f"{msgs['dropped_fault']} dropped (faults), {msgs['bytes']} bytes",
    ]
    if j["faults"]["applied"] or j["faults"]["coordinator"]:
        lines.append(f"faults: {len(j['faults']['applied'])} radio fault events, "
                     f"{len(j['faults']['coordinator'])} process events")
    lines.append(f"separation violations: {len(j['violations'])}"
                 + ("" if not j["violations"] else
                    " (first: stage {stage}, UAVs {pair}: {cause})".format(**j["violations"][0])))
    cmp = j["comparison"]
    if cmp["team_return_ratio"] is not None:
        lines.append(f"team return vs fault-free centralised: {cmp['team_return_ratio']:.3f}; "
                     f"{counted(len(cmp['plan_differences']), 'stage')} planned differently from the same state")
    if j["contingency_stages"]:
        lines.append("contingency flown: " + ", ".join(f"UAV {a} at stages {s}" for a, s in j["contingency_stages"].items()))
    if j["processes"].get("netsim"):
        lines.append(f"processes: netsim pid {j['processes']['netsim']}, agents {j['processes']['agents']}; "
                     f"startup {j['startup_s']:.2f} s")
    return "\n".join(lines)


def format_mission_row(missions: dict) -> list[str]:
    """One table row per protocol: match, latency, radio traffic."""
    rows = []
    for alg, m in missions.items():
        j = m.to_json()
        lat = sorted(x for x in j["stage_latency_s"] if x is not None)
        msgs = j["messages"]["totals"]
        rows.append([
            alg, "yes" if j["matches_centralised"] else f"no (stage {j['first_divergence']})",
            f"{1e3 * lat[len(lat) // 2]:.1f}" if lat else "-", str(msgs["sent"] // max(1, j["stages"])),
            str(len(j["violations"])), f"{j['startup_s']:.1f}",
        ])
    return table(["protocol", "matches centralised", "median ms/stage", "radio msgs/stage", "violations",
                  "startup s"], rows).splitlines()


def format_plane_mission(report: PlaneMissionReport) -> str:
    """A readable summary of a plane mission."""
    j = report.to_json()
    cen = j["centralised"]
    lines = [
        f"plane mission {j['mission']}: {j['algorithm']} over {j['transport']}, {counted(len(j['choices']), 'UAV')}, "
        "one decision each",
        f"decentralised choices: {j['choices']}",
        f"centralised choices:   {cen['choices'] if cen else _plane_infeasible(report)}",
        "matches centralised: " + ("yes" if j["matches_centralised"] else "NO"),
    ]
    lines.append(_plane_mission_returns(report))
    m = j["messages"]["totals"]
    lines.append(f"radio: {m['sent']} sent, {m['delivered']} delivered, {m['dropped_fault']} dropped (faults), "
                 f"{m['bytes']} bytes")
    if report.faulty:
        f = j["faults"]
        lines.append(f"faults: {len(f['applied'])} radio fault events, {len(f['coordinator'])} process events; "
                     f"{f['note']}")
    if j["stage_latency_s"] is not None:
        lines.append(f"latency {1e3 * j['stage_latency_s']:.1f} ms; startup {j['startup_s']:.2f} s")
    return "\n".join(lines)


def _plane_mission_returns(report: PlaneMissionReport) -> str:
    """The decentralised and centralised team returns, decoded as ``simulate`` prints them."""
    from coordinator.central.plane import format_plane_return

    flown = "-"
    if report.candidates and all(c is not None for c in report.choices):
        total = 0.0
        for cands, c in zip(report.candidates, report.choices):
            total = total + float(cands.returns[int(c)])  # type: ignore[arg-type]
        flown = format_plane_return(total)
    cen = report.centralised
    return (f"team return: decentralised {flown}; centralised "
            f"{format_plane_return(cen.plan.team_return) if cen is not None else '-'}")


def _plane_infeasible(report: PlaneMissionReport) -> str:
    """``no feasible plan``, and why with what to relax when the world is known."""
    if report.plane is None or not report.candidates:
        return "no feasible plan"
    from coordinator.central.plane import plane_problem, why_infeasible
    from planners import InfeasibleError

    try:
        return f"no feasible plan: {why_infeasible(report.plane, plane_problem(report.plane, report.candidates))}"
    except InfeasibleError as exc:  # a UAV without any candidate path
        return f"no feasible plan: {exc}"
