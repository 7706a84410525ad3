"""Figures from reports: every kind drawn from real reports, checked by reading the PNG back;
bad input ends in one line and exit status 2."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _cli import one_line_error, run
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from coordinator.central.lattice import simulate
from coordinator.central.plane import simulate_plane
from coordinator.figures import FigureKind, default_kind, render
from coordinator.figures.links import LINK_COLOURS
from coordinator.figures.palette import MARK_COLOUR, uav_colour
from coordinator.figures.plane import PLANE_COLOURS
from coordinator.figures.style import MARK_ALPHA
from coordinator.mission import MemoryTeam, run_mission
from coordinator.mission.analysis import LinkState
from scenario import load_builtin_scenario, load_scenario
from scenario.world import load_plane_world

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "examples" / "scenario.toml"
FAULTS = ROOT / "examples" / "faults.toml"  # UAVs 1-2 cut in stages 3..5: the flight parts at stage 5
PLANE = ROOT / "examples" / "plane.toml"
STAGES = 8


def _json(report: dict[str, Any]) -> dict[str, Any]:
    """As a file would give it back."""
    return json.loads(json.dumps(report))


@pytest.fixture(scope="module")
def simulate_report() -> dict[str, Any]:
    return _json(simulate(load_builtin_scenario("example1", stages=6), "optimal").to_json())


def _mission(faults: Path | None) -> dict[str, Any]:
    scenario = load_scenario(SCENARIO, stages=STAGES)
    return _json(run_mission(scenario, "optimal", team=MemoryTeam(algorithm="optimal"), faults=faults).to_json())


@pytest.fixture(scope="module")
def faulty_mission() -> dict[str, Any]:
    report = _mission(FAULTS)
    assert report["first_divergence"] is not None and report["comparison"]["plan_differences"]
    return report


@pytest.fixture(scope="module")
def clean_mission() -> dict[str, Any]:
    report = _mission(None)
    assert report["matches_centralised"] and not report["comparison"]["plan_differences"]
    return report


@pytest.fixture(scope="module")
def plane_report() -> dict[str, Any]:
    return _json(simulate_plane(load_plane_world(load_scenario(PLANE)), "optimal").to_json())


def _pixels(path: Path) -> np.ndarray:
    """The PNG's RGB pixels, after checking it is a PNG of a sensible size."""
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 400, img.shape
    return img[..., :3]


def _count(rgb: np.ndarray, colour: str | tuple[float, ...], tol: float = 0.02) -> int:
    """Pixels of exactly ``colour`` (within ``tol`` per channel)."""
    return int(np.count_nonzero(np.all(np.abs(rgb - np.array(to_rgb(colour))) <= tol, axis=-1)))


def _on_white(colour: str, alpha: float) -> tuple[float, ...]:
    return tuple(alpha * c + (1.0 - alpha) for c in to_rgb(colour))


def _distinct(rgb: np.ndarray) -> int:
    """Distinct colours (8 bits a channel)."""
    q = np.rint(rgb * 255).astype(np.int32).reshape(-1, 3)
    return len(np.unique((q[:, 0] << 16) | (q[:, 1] << 8) | q[:, 2]))


def _drawn(report: dict[str, Any], tmp_path: Path, kind: FigureKind | None = None) -> np.ndarray:
    tmp_path.mkdir(exist_ok=True)
    out = render(report, tmp_path / f"{kind or 'default'}.png", kind)
    return _pixels(out)


@pytest.mark.unit
def test_the_default_kind_follows_the_report(simulate_report: dict, faulty_mission: dict, plane_report: dict) -> None:
    assert default_kind(simulate_report) is FigureKind.PATHS
    assert default_kind(faulty_mission) is FigureKind.COMPARE
    assert default_kind(plane_report) is FigureKind.PLANE


@pytest.mark.unit
def test_paths_show_the_field_and_every_uav(simulate_report: dict, tmp_path: Path) -> None:
    rgb = _drawn(simulate_report, tmp_path, FigureKind.PATHS)
    assert _distinct(rgb) > 200
    n = len(simulate_report["trajectory"][0])
    for uav in range(n):
        assert _count(rgb, uav_colour(uav)) > 50, f"UAV {uav}'s path is not drawn"
    reds = np.count_nonzero((rgb[..., 0] > 0.6) & (rgb[..., 2] < 0.45))
    blues = np.count_nonzero((rgb[..., 2] > 0.6) & (rgb[..., 0] < 0.45))
    assert reds > 500 and blues > 500, "hazards and opportunities should both show"


@pytest.mark.unit
def test_compare_marks_the_divergence_only_when_there_is_one(
        faulty_mission: dict, clean_mission: dict, tmp_path: Path) -> None:
    parted = _drawn(faulty_mission, tmp_path / "faulty", FigureKind.COMPARE)
    same = _drawn(clean_mission, tmp_path / "clean", FigureKind.COMPARE)
    for rgb in (parted, same):
        assert _distinct(rgb) > 200
        for uav in range(len(faulty_mission["trajectory"][0])):
            assert _count(rgb, uav_colour(uav)) > 50
    assert _count(parted, MARK_COLOUR) > 30
    assert _count(same, MARK_COLOUR) == 0
    # Two panels side by side.
    assert parted.shape[1] > 1.3 * parted.shape[0]


@pytest.mark.unit
def test_links_show_the_cut_link_as_a_fault(faulty_mission: dict, clean_mission: dict, tmp_path: Path) -> None:
    assert any(LinkState.FAULT in row for row in faulty_mission["link_states"])
    faulty = _drawn(faulty_mission, tmp_path / "faulty", FigureKind.LINKS)
    clean = _drawn(clean_mission, tmp_path / "clean", FigureKind.LINKS)
    cells = sum(row.count(LinkState.FAULT) for row in faulty_mission["link_states"])
    legend_swatch = _count(clean, LINK_COLOURS[LinkState.FAULT])  # the legend alone
    assert _count(faulty, LINK_COLOURS[LinkState.FAULT]) > legend_swatch + 100 * cells
    assert _count(clean, LINK_COLOURS[LinkState.UP]) > _count(faulty, LINK_COLOURS[LinkState.UP])


@pytest.mark.unit
def test_returns_draw_both_flights(faulty_mission: dict, tmp_path: Path) -> None:
    rgb = _drawn(faulty_mission, tmp_path, FigureKind.RETURNS)
    assert _distinct(rgb) > 50
    for colour in ("#1f77b4", "#7f7f7f"):
        assert _count(rgb, colour, tol=0.03) > 100, colour
    assert _count(rgb, _on_white(MARK_COLOUR, MARK_ALPHA)) > 1000, "the diverging stages are not marked"


@pytest.mark.unit
def test_plane_draws_every_chosen_path(plane_report: dict, tmp_path: Path) -> None:
    rgb = _drawn(plane_report, tmp_path)
    assert _distinct(rgb) > 200
    for uav in range(len(plane_report["choices"])):
        assert _count(rgb, PLANE_COLOURS[uav]) > 100, f"UAV {uav + 1}'s chosen path is not drawn"


@pytest.mark.memory
def test_a_plane_mission_report_draws_as_plane(tmp_path: Path) -> None:
    report = _json(run_mission(load_scenario(PLANE), "optimal", team=MemoryTeam(algorithm="optimal")).to_json())
    assert default_kind(report) is FigureKind.PLANE
    rgb = _drawn(report, tmp_path)
    assert _count(rgb, PLANE_COLOURS[0]) > 100


@pytest.mark.memory
def test_figure_flags_draw_the_default_kind(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "mission", SCENARIO, "--runtime", "memory", "--stages", 4, "--json",
                       "--report", tmp_path / "r.json", "--figure", tmp_path / "flag.png")
    assert code == 0, err
    code, _, err = run(capsys, "figure", tmp_path / "r.json", "-o", tmp_path / "cmd.png", "--kind", "compare")
    assert code == 0, err
    assert (tmp_path / "flag.png").read_bytes() == (tmp_path / "cmd.png").read_bytes()
    code, _, err = run(capsys, "simulate", SCENARIO, "--stages", 4, "--figure", tmp_path / "sim.png")
    assert code == 0, err
    assert _count(_pixels(tmp_path / "sim.png"), uav_colour(0)) > 50


def _write(tmp_path: Path, name: str, content: object) -> Path:
    path = tmp_path / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


BAD: dict[str, Callable[[Path, dict, dict], tuple[list[object], str]]] = {
    "missing report": lambda t, s, p: ([t / "nope.json"], "cannot read the report"),
    "not JSON": lambda t, s, p: ([_write(t, "bad.json", "{not json")], "not a JSON report"),
    "not an object": lambda t, s, p: ([_write(t, "list.json", [1, 2])], "not a report"),
    "no world": lambda t, s, p: ([_write(t, "old.json", {k: v for k, v in s.items() if k != "world"})],
                                 "world: missing"),
    "links from simulate": lambda t, s, p: ([_write(t, "s.json", s), "--kind", "links"], "centralised: missing"),
    "returns from simulate": lambda t, s, p: ([_write(t, "s.json", s), "--kind", "returns"], "centralised"),
    "plane from lattice": lambda t, s, p: ([_write(t, "s.json", s), "--kind", "plane"], "world.kind"),
    "paths from plane": lambda t, s, p: ([_write(t, "p.json", p), "--kind", "paths"], "world.kind"),
    "unknown kind": lambda t, s, p: ([_write(t, "s.json", s), "--kind", "map"], "unknown kind 'map'"),
    "bad trajectory": lambda t, s, p: ([_write(t, "t.json", {**s, "trajectory": "x"})], "trajectory"),
    "bad comparison": lambda t, s, p: ([_write(t, "c.json", {**s, "centralised": s, "first_divergence": None,
                                                             "comparison": None})], "comparison"),
}


@pytest.mark.unit
@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_and_status_2(case: str, capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                            simulate_report: dict, plane_report: dict) -> None:
    argv, expected = BAD[case](tmp_path, simulate_report, plane_report)
    code, out, err = run(capsys, "figure", argv[0], "-o", tmp_path / "fig.png", *argv[1:])
    line = one_line_error(err)
    assert code == 2 and line.startswith("coopsearch: error: ") and expected in line, line
    assert not (tmp_path / "fig.png").exists()


@pytest.mark.unit
def test_an_unwritable_output_is_one_line_and_status_2(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                       simulate_report: dict) -> None:
    report = _write(tmp_path, "s.json", simulate_report)
    blocker = _write(tmp_path, "file", "")  # a file where a directory should be
    code, _, err = run(capsys, "figure", report, "-o", blocker / "fig.png")
    line = one_line_error(err)
    assert code == 2 and line.startswith("coopsearch: error: ") and "no directory" in line, line
    code, out, err = run(capsys, "simulate", SCENARIO, "--stages", 2, "--figure", blocker / "fig.png")
    assert code == 2 and "no directory" in one_line_error(err)
    assert not out, "refused before the run"
    code, out, err = run(capsys, "mission", SCENARIO, "--runtime", "memory", "--report", tmp_path / "nowhere" / "r.json")
    assert code == 2 and "no directory" in one_line_error(err) and not out
