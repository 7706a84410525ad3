"""``coopsearch`` end to end: outputs checked independently, every bad input, exit statuses."""

from __future__ import annotations

import io
import itertools
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _cli import one_line_error, run
from _coordinator_checks import grid_field, lattice_return, lattice_scenario, path_violation, write, write_json

import coordinator.cli.app as cli
from coordinator.cli.app import DEMO_ALGORITHMS, main
from coordinator.cli.progress import Progress

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


# --- plan ------------------------------------------------------------------------------


def _lattice_problem(rng: np.random.Generator) -> dict:
    n = int(rng.integers(1, 4))
    lookahead = int(rng.integers(1, 4))
    width = 3 * n + 6
    x_min = int(rng.integers(-5, 5))
    positions = [x_min + 2 + 3 * i + int(rng.integers(0, 2)) for i in range(n)]
    controls = [[-2, -1, 0, 1, 2], [-1, 0, 1], [1, -1, 0]][int(rng.integers(0, 3))]
    rows = grid_field(rng, lookahead, width).tolist()
    return {"kind": "lattice", "positions": positions, "controls": controls, "lookahead": lookahead,
            "min_separation": 1, "max_separation": 5, "field": {"x_min": x_min, "rows": rows}}


def _best_by_enumeration(prob: dict) -> float:
    rows, x_min = prob["field"]["rows"], prob["field"]["x_min"]
    width = len(rows[0])
    best = -np.inf
    singles = [list(itertools.product(prob["controls"], repeat=prob["lookahead"]))] * len(prob["positions"])
    for combo in itertools.product(*singles):
        paths = [list(np.cumsum(u) + x) for u, x in zip(combo, prob["positions"])]
        if path_violation(prob["positions"], paths, prob["controls"], 1, 5, x_min, width) is None:
            best = max(best, lattice_return(rows, x_min, paths))
    return best


@pytest.mark.unit
@pytest.mark.parametrize("seed", range(12))
def test_plan_json_lattice_is_feasible_and_worth_its_return(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], seed: int
) -> None:
    prob = _lattice_problem(np.random.default_rng(seed))
    p = write_json(tmp_path, "p.json", prob)
    best = _best_by_enumeration(prob)
    values = {}
    for alg in ("optimal", "best-leader", "best-paths", "brute-force", "optimal-naive"):
        code, out, err = run(capsys, "plan", p, "--algorithm", alg, "--json")
        assert code == 0 and err == ""
        d = json.loads(out)
        assert list(d) == ["algorithm", "team_return", "paths", "elapsed_s"]
        assert d["algorithm"] == alg and d["elapsed_s"] >= 0
        rows, x_min = prob["field"]["rows"], prob["field"]["x_min"]
        why = path_violation(prob["positions"], d["paths"], prob["controls"], 1, 5, x_min, len(rows[0]))
        assert why is None, why
        assert all(len(path) == prob["lookahead"] for path in d["paths"])
        assert d["team_return"] == lattice_return(rows, x_min, d["paths"])
        values[alg] = d["team_return"]
    assert values["optimal"] == values["brute-force"] == values["optimal-naive"] == best
    assert values["best-leader"] <= best and values["best-paths"] <= best


@pytest.mark.unit
def test_plan_readable_table(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "plan", EXAMPLES / "problem.json", "--algorithm", "best-leader")
    assert code == 0 and err == ""
    assert "team return" in out and "best leader" in out and "path (steps 1..2)" in out


def _feasible_choice(prob: dict, choices: list[int]) -> bool:
    lo, hi = prob["min_separation"], prob["max_separation"]
    picked = [np.asarray(v["candidates"][c]["samples"], dtype=float) for v, c in zip(prob["vehicles"], choices)]
    for a, b in zip(picked, picked[1:]):
        sep = np.linalg.norm(b - a, axis=-1) if prob["metric"] == "euclidean" else b - a
        if not np.all((sep > lo) & (sep < hi)):
            return False
    return True


@pytest.mark.unit
@pytest.mark.parametrize("metric", ["euclidean", "lateral"])
def test_plan_json_candidates(tmp_path: Path, capsys: pytest.CaptureFixture[str], metric: str) -> None:
    rng = np.random.default_rng(7 if metric == "lateral" else 8)
    vehicles = []
    for n in range(3):
        cands = []
        for _ in range(int(rng.integers(2, 6))):
            if metric == "lateral":
                samples = (n + rng.integers(-2, 3, size=3) * 0.25).tolist()
            else:
                samples = [[n + 0.25 * float(rng.integers(-2, 3)), float(t)] for t in range(3)]
            cands.append({"samples": samples, "return": float(rng.integers(0, 9)) / 4})
        vehicles.append({"candidates": cands})
    prob = {"kind": "candidates", "metric": metric, "min_separation": 0.2, "max_separation": 2.0, "vehicles": vehicles}
    p = write_json(tmp_path, "c.json", prob)
    best = max(
        sum(vehicles[n]["candidates"][c]["return"] for n, c in enumerate(ch))
        for ch in itertools.product(*[range(len(v["candidates"])) for v in vehicles])
        if _feasible_choice(prob, list(ch))
    )
    for alg in ("optimal", "brute-force", "best-leader", "best-paths"):
        code, out, err = run(capsys, "plan", p, "-a", alg, "--json")
        assert code == 0, err
        d = json.loads(out)
        assert list(d) == ["algorithm", "team_return", "choices", "elapsed_s"]
        assert _feasible_choice(prob, d["choices"])
        assert d["team_return"] == sum(vehicles[n]["candidates"][c]["return"] for n, c in enumerate(d["choices"]))
        assert d["team_return"] <= best
        if alg in ("optimal", "brute-force"):
            assert d["team_return"] == best


@pytest.mark.unit
def test_example_candidates_problem(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "plan", EXAMPLES / "candidates.json", "--json")
    assert code == 0 and json.loads(out)["team_return"] == 7.5


# --- simulate ---------------------------------------------------------------------------


@pytest.mark.unit
def test_simulate_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = grid_field(np.random.default_rng(5), 15, 20)
    p = lattice_scenario(tmp_path, rows, positions=[3, 6, 9], lookahead=3, stages=10)
    outs = []
    for _ in range(2):
        code, out, err = run(capsys, "simulate", p, "--algorithm", "best-paths", "--json")
        assert code == 0 and err == ""  # no progress bar when not a terminal / with --json
        outs.append(json.loads(out))
    d = outs[0]
    for key in ("algorithm", "stages", "trajectory", "team_return", "stage_returns", "plan_time_s", "fallbacks"):
        assert key in d
    assert d["stages"] == 10 and len(d["trajectory"]) == 11 and len(d["stage_returns"]) == 10
    traj = d["trajectory"]
    for k in range(10):
        assert path_violation(traj[k], [[x] for x in traj[k + 1]], (-2, -1, 0, 1, 2), 1, 5, 0, 20) is None
    assert d["team_return"] == sum(rows[k][x] for k in range(1, 11) for x in traj[k])
    for o in outs:
        del o["plan_time_s"]
    assert outs[0] == outs[1]
    code, out, _ = run(capsys, "simulate", p, "--stages", "4", "--json")
    assert code == 0 and json.loads(out)["stages"] == 4


@pytest.mark.unit
def test_simulate_readable(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "simulate", EXAMPLES / "scenario.toml", "-a", "best-leader")
    assert code == 0 and err == ""
    assert "team return" in out and "positions after" in out


@pytest.mark.unit
def test_simulate_random_example(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "simulate", EXAMPLES / "random.toml", "--json")
    assert code == 0 and json.loads(out)["stages"] == 20


@pytest.mark.processes
def test_demo_runs(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "demo", "--central-only")
    assert code == 0 and err == ""
    for alg in DEMO_ALGORITHMS:
        assert alg in out
    assert "brute-force" not in out and "optimal-naive" not in out
    assert "7 UAVs" in out and "vs optimal" in out and "100.0 %" in out
    # The distributed part (one process per UAV over Zenoh), on a few stages.
    code, out, _ = run(capsys, "demo", "--stages", "3", "--json")
    d = json.loads(out)
    assert [r["algorithm"] for r in d["runs"]] == list(DEMO_ALGORITHMS)
    opt = d["runs"][0]["team_return"]
    assert all(r["team_return"] <= opt for r in d["runs"]) and all(r["stages"] == 3 for r in d["runs"])
    assert sorted(d["missions"]) == sorted(DEMO_ALGORITHMS)
    assert all(m["matches_centralised"] and m["stages"] == 3 for m in d["missions"].values())


# --- bad input ----------------------------------------------------------------------------

LATTICE = {"kind": "lattice", "positions": [4, 7], "controls": [-1, 0, 1], "lookahead": 2,
           "min_separation": 1, "max_separation": 5, "field": {"x_min": 0, "rows": [[0.0] * 12, [0.0] * 12]}}


def _with(**changes) -> dict:
    d = json.loads(json.dumps(LATTICE))
    for key, value in changes.items():
        if value is None:
            d.pop(key)
        else:
            d[key] = value
    return d


BAD_PROBLEMS = [
    (_with(positions=[7, 4]), "positions"),
    (_with(positions=[4, 5]), "positions"),
    (_with(positions=[4, 10]), "positions"),
    (_with(positions=[10, 13]), "positions"),
    (_with(positions=[4, "7"]), "positions"),
    (_with(positions=None), "positions"),
    (_with(min_separation=None), "min_separation"),
    (_with(min_separation=-1), "min_separation"),
    (_with(max_separation=[5]), "max_separation"),
    (_with(lookahead=3), "field.rows"),
    (_with(lookahead=1.5), "lookahead"),
    (_with(controls=[0, 0]), "controls"),
    (_with(controls=list(range(-70, 70)), lookahead=1, field={"x_min": 0, "rows": [[0.0] * 12]}), "controls"),
    (_with(controls=[-2, -1, 0, 1, 2], lookahead=9), "lookahead"),
    (_with(field={"x_min": 0, "rows": [[0.0] * 12, [0.0] * 11]}), "field.rows[1]"),
    (_with(field={"x_min": 0, "rows": [[0.0] * 12, [0.0, "a"]]}), "field.rows[1]"),
    (_with(field={"x_min": "0", "rows": [[0.0] * 12, [0.0] * 12]}), "field.x_min"),
    (_with(field=None), "field"),
    (_with(speed=3), "speed"),
    (_with(kind="plane"), "kind"),
    (_with(kind=None), "kind"),
    ({"kind": "candidates", "metric": "manhattan", "min_separation": 0, "max_separation": 1, "vehicles": []},
     "metric"),
    ({"kind": "candidates", "metric": "lateral", "min_separation": -0.5, "max_separation": 1,
      "vehicles": [{"candidates": [{"samples": [0, 1], "return": 1}]}]}, "min_separation"),
    ({"kind": "candidates", "metric": "lateral", "min_separation": 0, "max_separation": 1,
      "vehicles": [{"candidates": [{"samples": [0, 1]}]}]}, "vehicles[0].candidates[0].return"),
    ({"kind": "candidates", "metric": "lateral", "min_separation": 0, "max_separation": 1,
      "vehicles": [{"candidates": [{"samples": [0, 1], "return": 1}, {"samples": [0], "return": 1}]}]},
     "vehicles[0].candidates[1].samples"),
]


@pytest.mark.unit
@pytest.mark.parametrize("problem, key", BAD_PROBLEMS)
def test_bad_problem_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], problem: dict, key: str
) -> None:
    p = write_json(tmp_path, "bad.json", problem)
    code, out, err = run(capsys, "plan", p, "--json")
    assert code == 2 and out == ""
    line = one_line_error(err)
    assert f"{p}: {key}: " in line, line


@pytest.mark.parametrize(
    "text, fragment",
    [
        ('{"kind": "lattice",\n "positions": [4, 7,]}', "line 2"),
        ('{"kind": "lattice", "positions": [4, 7], "x": NaN}', "NaN"),
        ("[1, 2]", "JSON object"),
        ("", "line 1"),
    ],
)
@pytest.mark.unit
def test_malformed_json_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, fragment: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(text)
    code, _, err = run(capsys, "plan", p)
    assert code == 2 and fragment in one_line_error(err)


def _scenario_dir(tmp_path: Path) -> Path:
    lattice_scenario(tmp_path, np.zeros((10, 16)), positions=[3, 6, 9], lookahead=2, stages=5)
    return tmp_path / "scenario.toml"


@pytest.mark.parametrize(
    "old, new, fragment",
    [
        ("positions = [3, 6, 9]", "positions = [3, 9, 6]", "team.positions: must be strictly increasing"),
        ("positions = [3, 6, 9]", "positions = [3, 4, 7]", "team.positions: spacing 1"),
        ("positions = [3, 6, 9]", "positions = [3, 6, 11]", "team.positions: spacing 5"),
        ("positions = [3, 6, 9]", "positions = [13, 16, 19]", "team.positions: vehicle 1 at 16 is outside"),
        ("positions = [3, 6, 9]", "positions = [3, 6, 9", "line 3: invalid TOML"),
        ("stages = 5", "stages = 9", "lattice.field"),
        ("stages = 5", "stages = 5\n[fualts]\nx = 1", "fualts: unknown top-level table"),
        ('field = "field.csv"', 'field = "nope.csv"', "lattice.field: no such file"),
        ("lookahead = 2", 'lookahead = "2"', "lattice.lookahead"),
        ("max_separation = 5", "", "team.max_separation: missing"),
    ],
)
@pytest.mark.unit
def test_bad_scenario_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, fragment: str
) -> None:
    p = _scenario_dir(tmp_path)
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, 1))
    code, out, err = run(capsys, "simulate", p, "--json")
    assert code == 2 and out == ""
    assert fragment in one_line_error(err)


@pytest.mark.unit
def test_bad_csv_exits_2_naming_the_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = _scenario_dir(tmp_path)
    csv = tmp_path / "field.csv"
    lines = csv.read_text().splitlines()
    lines[6] = lines[6].replace("0.0", "0.0.1", 1)
    csv.write_text("\n".join(lines) + "\n")
    code, _, err = run(capsys, "simulate", p)
    assert code == 2 and "field.csv line 7: column 1 '0.0.1' is not a number" in one_line_error(err)
    lines[6] = "0.0,0.0"
    csv.write_text("\n".join(lines) + "\n")
    code, _, err = run(capsys, "simulate", p)
    assert code == 2 and "field.csv line 7: 2 values, expected 16" in one_line_error(err)


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["plan", "X", "--algorithm", "greedy"], "invalid choice: 'greedy'"),
        (["simulate", "X", "--algorithm", "optimal", "--stages", "0"], "--stages"),
        (["simulate", "X", "--stages", "many"], "--stages"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
        ([], "required"),
        (["plan"], "required"),
        (["plan", "missing.json"], "missing.json: cannot read"),
        (["simulate", "missing.toml"], "missing.toml: cannot read"),
    ],
)
@pytest.mark.unit
def test_bad_command_lines_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str], fragment: str) -> None:
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert fragment in one_line_error(err)


def _segments_repeat(line: str) -> bool:
    parts = line.split(": ")
    return any(a == b for a, b in zip(parts, parts[1:]))


@pytest.mark.unit
@pytest.mark.parametrize("argv, expect", [
    (["mission", EXAMPLES / "scenario.toml", "--in-memory", "--faults", "{bad}"], "{bad}: fault[0].p: must be a probability"),
    (["mission", EXAMPLES / "scenario.toml", "--in-memory", "--faults", "{missing}"], "{missing}: No such file"),
    (["mission", EXAMPLES / "scenario.toml", "--in-memory", "--mission", "a b"], "command line: --mission: invalid"),
    (["fault", "m", "link-down", "2", "2"], "command line: link-down: "),
    (["fault", "m", "link-down", "2"], "command line: link-down: "),
])
def test_errors_name_their_place_once(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list, expect: str) -> None:
    files = {"bad": write(tmp_path, "f.toml", "[[fault]]\nkind = 'loss'\np = 1.5\n"), "missing": tmp_path / "none.toml"}
    argv = [str(a).format(**files) for a in argv]
    code, out, err = run(capsys, *argv)
    line = one_line_error(err)
    assert code == 2 and out == "" and not _segments_repeat(line), line
    assert line.startswith("coopsearch: error: " + expect.format(**files)), line


@pytest.mark.unit
def test_plane_scenarios_dispatch_to_the_plane_world(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exported = tmp_path / "exported.json"
    code, out, err = run(capsys, "simulate", EXAMPLES / "plane.toml", "--json", "--export-problem", exported)
    assert code == 0 and err == ""
    planned = json.loads(out)
    code, out, _ = run(capsys, "plan", exported, "--json")
    assert code == 0
    again = json.loads(out)
    assert again["team_return"] == planned["team_return"] and again["choices"] == planned["choices"]
    bad = write(tmp_path, "plane.toml", "[plane]\nk = 5\n")
    code, _, err = run(capsys, "simulate", bad)
    assert code == 2 and "plane." in one_line_error(err)
    code, _, err = run(capsys, "simulate", EXAMPLES / "plane.toml", "--stages", "2")
    assert code == 2 and "--stages" in one_line_error(err)
    code, _, err = run(capsys, "simulate", EXAMPLES / "scenario.toml", "--export-problem", exported)
    assert code == 2 and "--export-problem" in one_line_error(err)


@pytest.mark.unit
def test_help_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "plan" in out and "simulate" in out and "demo" in out


# --- infeasible, interrupted ----------------------------------------------------------------


@pytest.mark.unit
def test_infeasible_plan_exits_3(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = write_json(tmp_path, "inf.json", _with(controls=[1], positions=[7, 10]))
    code, out, err = run(capsys, "plan", p, "--json")
    assert code == 3 and out == ""
    assert one_line_error(err).startswith("coopsearch: no feasible plan: optimal: ")


@pytest.mark.unit
def test_infeasible_mission_exits_3(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # U = {1}: the team drifts right. Stage 1 has no 2-step plan but the fallback's
    # 1-step plan still moves it to (2, 5); at stage 2 even one step leaves the field.
    p = lattice_scenario(tmp_path, np.zeros((6, 6)), positions=[0, 3], lookahead=2, stages=3, controls=(1,))
    code, _, err = run(capsys, "simulate", p)
    assert code == 3 and "stage 2:" in one_line_error(err)


@pytest.mark.unit
def test_ctrl_c_exits_130_without_traceback(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "simulate", interrupted)
    code, out, err = run(capsys, "simulate", EXAMPLES / "scenario.toml")
    assert code == 130 and out == ""
    assert "Traceback" not in err and "interrupted" in err


# --- progress bar ------------------------------------------------------------------------------


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.unit
def test_progress_draws_only_on_a_tty() -> None:
    tty, pipe = _Tty(), io.StringIO()
    for stream in (tty, pipe):
        with Progress(4, "sim", stream=stream, min_interval_s=0) as bar:
            for _ in range(4):
                bar.advance()
    assert "4/4" in tty.getvalue() and "[" in tty.getvalue()
    assert pipe.getvalue() == ""
    off = _Tty()
    with Progress(4, "sim", stream=off, enabled=False) as bar:
        bar.advance()
    assert off.getvalue() == ""


@pytest.mark.unit
def test_simulate_shows_progress_on_a_terminal_but_not_with_json(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    tty = _Tty()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["simulate", str(EXAMPLES / "scenario.toml")]) == 0
    assert "20/20" in tty.getvalue()
    tty.truncate(0)
    tty.seek(0)
    assert main(["simulate", str(EXAMPLES / "scenario.toml"), "--json"]) == 0
    assert tty.getvalue() == ""
    json.loads(capsys.readouterr().out.strip().splitlines()[-1])


# --- the installed console script ----------------------------------------------------------------


def _console_script() -> str:
    here = Path(sys.executable).parent / "coopsearch"
    found = str(here) if here.exists() else shutil.which("coopsearch")
    if found is None:
        pytest.skip("the coopsearch console script is not installed")
    return found


@pytest.mark.processes
def test_console_script_subprocess(tmp_path: Path) -> None:
    exe = _console_script()
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    ok = subprocess.run([exe, "plan", str(EXAMPLES / "problem.json"), "--json"],
                        capture_output=True, text=True, timeout=60, env=env)
    assert ok.returncode == 0 and ok.stderr == ""
    assert list(json.loads(ok.stdout)) == ["algorithm", "team_return", "paths", "elapsed_s"]
    p = write_json(tmp_path, "bad.json", _with(positions=[7, 4]))
    bad = subprocess.run([exe, "plan", str(p), "--algorithm", "optimal"],
                         capture_output=True, text=True, timeout=60, env=env)
    assert bad.returncode == 2 and bad.stdout == ""
    assert one_line_error(bad.stderr).endswith("positions: must be strictly increasing")
    unknown = subprocess.run([exe, "simulate", str(EXAMPLES / "scenario.toml"), "--algorithm", "nope"],
                             capture_output=True, text=True, timeout=60, env=env)
    assert unknown.returncode == 2 and "invalid choice" in one_line_error(unknown.stderr)
