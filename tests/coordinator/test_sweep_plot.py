"""The figure of a sweep from tables built by hand: its statistics exactly, failed runs left out
and counted, bad tables ending in one line, and the PNG read back."""

from __future__ import annotations

import ast
import math
from pathlib import Path
from typing import Any

import pytest

from coordinator.figures.sweep_data import (
    REQUIRED_COLUMNS,
    Algorithm,
    Axis,
    Estimate,
    Outcome,
    Panel,
    sweep_statistics,
    t_interval,
)
from scenario import ScenarioError

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]
#: t(0.975, 3), from tables: the interval is checked against it, not against the code's own call.
T_975_3DOF = 3.182446305284263


def row(**over: Any) -> dict[str, Any]:
    """A successful run of the schema; ``over`` replaces columns."""
    base: dict[str, Any] = dict(
        algorithm="optimal", seed=0, comm_range=5.0, loss=0.0, n_vehicles=3, lookahead=3, stages=10,
        crash_rate=0.0, link_down_rate=0.0, runtime="memory", team_return=10.0, centralised_return=10.0,
        return_ratio=1.0, matches_centralised=True, violations=0, vehicle_stages=30, contingency_stages=0,
        messages_sent=60, messages_delivered=60, messages_dropped=0, bytes=6000, messages_per_stage=6.0,
        latency_median_s=0.002, latency_p95_s=0.004, wall_s=0.5, version="0.1.0", error=None, key="k")
    base.update(over)
    return base


def curve(panel: Panel, algorithm: Algorithm) -> dict[float, Estimate]:
    (c,) = [c for c in panel.curves if c.algorithm is algorithm]
    return {p.x: p.estimate for p in c.points}


def error_of(rows: Any) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        sweep_statistics(rows, source="runs.parquet")
    assert "\n" not in str(info.value) and str(info.value).startswith("runs.parquet")
    return info.value


# -- statistics -----------------------------------------------------------------------------------

def test_t_interval_of_a_known_sample() -> None:
    e = t_interval([1.0, 2.0, 3.0, 4.0])  # sd = sqrt(5/3)
    assert e.mean == 2.5 and e.n == 4
    assert e.half_width == pytest.approx(T_975_3DOF * math.sqrt(5 / 3) / 2, rel=1e-12)
    assert e.low == pytest.approx(2.5 - e.half_width) and e.high == pytest.approx(2.5 + e.half_width)


def test_one_run_has_a_mean_and_no_interval() -> None:
    e = t_interval([0.7])
    assert (e.mean, e.half_width, e.n) == (0.7, None, 1)
    assert e.low == e.high == 0.7
    with pytest.raises(ValueError):
        t_interval([])


def test_identical_runs_have_an_interval_of_zero() -> None:
    assert t_interval([0.5, 0.5, 0.5]).half_width == 0.0


def _grid() -> list[dict[str, Any]]:
    """optimal and best-leader over loss {0, 0.2} x N {3, 5} x seeds {0, 1}: ratio = 1 - loss - N/100 - seed/10."""
    return [row(algorithm=a, loss=loss, n_vehicles=n, seed=s, return_ratio=1 - loss - n / 100 - s / 10 - (a != "optimal") / 2,
                messages_per_stage=float(n * (n - 1)), latency_median_s=n / 1000, violations=s, vehicle_stages=n * 10)
            for a in ("optimal", "best-leader") for loss in (0.0, 0.2) for n in (3, 5) for s in (0, 1)]


def test_the_mean_against_an_axis_pools_the_seeds_and_the_other_axes() -> None:
    stats = sweep_statistics(_grid())
    assert stats.varying == (Axis.LOSS, Axis.N_VEHICLES)
    assert stats.algorithms == (Algorithm.OPTIMAL, Algorithm.BEST_LEADER)
    by_loss, by_n = stats.ratio
    assert (by_loss.axis, by_n.axis) == (Axis.LOSS, Axis.N_VEHICLES)
    assert by_loss.outcome is Outcome.RETURN_RATIO
    assert by_loss.pooled == "mean over seeds and n_vehicles" and by_n.pooled == "mean over seeds and loss"
    at = curve(by_loss, Algorithm.OPTIMAL)
    assert sorted(at) == [0.0, 0.2]
    # loss 0: N in {3, 5} x seed in {0, 1}
    sample = [1 - n / 100 - s / 10 for n in (3, 5) for s in (0, 1)]
    assert at[0.0].n == 4 and at[0.0].mean == pytest.approx(sum(sample) / 4, abs=1e-12)
    assert at[0.0].half_width == pytest.approx(t_interval(sample).half_width, abs=1e-12)
    assert curve(by_loss, Algorithm.BEST_LEADER)[0.2].mean == pytest.approx(at[0.2].mean - 0.5, abs=1e-12)
    assert curve(by_n, Algorithm.OPTIMAL)[5].mean == pytest.approx(1 - 0.1 - 0.05 - 0.05, abs=1e-12)


def test_messages_and_latency_are_against_n() -> None:
    stats = sweep_statistics(_grid())
    assert stats.scale_axis is Axis.N_VEHICLES
    messages = curve(stats.messages, Algorithm.OPTIMAL)
    assert {x: e.mean for x, e in messages.items()} == {3: 6.0, 5: 20.0}
    assert messages[3].half_width == 0.0 and messages[3].n == 4
    assert curve(stats.latency, Algorithm.BEST_LEADER)[5].mean == pytest.approx(0.005)


def test_without_n_varying_the_scale_panels_are_against_the_first_varying_axis() -> None:
    rows = [row(lookahead=h, stages=k) for h in (2, 4) for k in (10, 20)]
    stats = sweep_statistics(rows)
    assert stats.varying == (Axis.LOOKAHEAD, Axis.STAGES)
    assert stats.scale_axis is Axis.LOOKAHEAD and stats.latency.axis is Axis.LOOKAHEAD
    assert stats.messages.pooled == "mean over stages"


def test_beyond_two_other_axes_the_pooling_is_counted() -> None:
    rows = [row(loss=x, lookahead=h, stages=k, runtime=rt) for x in (0.0, 0.1) for h in (2, 3) for k in (5, 6)
            for rt in ("memory", "processes")]
    assert sweep_statistics(rows).ratio[0].pooled == "mean over lookahead, stages and runtime"
    rows = [{**r, "seed": s, "crash_rate": c} for r in rows for s in (0, 1) for c in (0.0, 0.01)]
    assert sweep_statistics(rows).ratio[0].pooled == "mean over seeds, the 3 other axes and runtime"


def test_violations_per_ten_thousand_vehicle_stages() -> None:
    rows = [row(loss=0.0, violations=1, vehicle_stages=1000), row(loss=0.1, violations=2, vehicle_stages=2000),
            row(algorithm="best-paths", loss=0.1, violations=0, vehicle_stages=500)]
    optimal, best_paths = sweep_statistics(rows).violations
    assert (optimal.algorithm, optimal.violations, optimal.vehicle_stages) == (Algorithm.OPTIMAL, 3, 3000)
    assert optimal.per_10k == pytest.approx(10.0, rel=1e-15)
    assert best_paths.algorithm is Algorithm.BEST_PATHS and best_paths.per_10k == 0.0


def test_no_vehicle_stages_has_no_rate() -> None:
    rows = [row(loss=x, violations=0, vehicle_stages=0) for x in (0.0, 0.1)]
    assert sweep_statistics(rows).violations[0].per_10k is None


def test_failed_runs_are_left_out_of_every_statistic_and_counted() -> None:
    clean = _grid()
    failed = [row(algorithm="best-leader", loss=0.2, n_vehicles=5, return_ratio=None, violations=None,
                  vehicle_stages=None, messages_per_stage=None, latency_median_s=None, error="agent 2 did not start"),
              row(loss=0.0, n_vehicles=7, return_ratio=100.0, violations=999, vehicle_stages=1, messages_per_stage=1e6,
                  latency_median_s=9.0, error="timed out")]
    with_failed = sweep_statistics(clean + failed)
    without = sweep_statistics(clean)
    assert (with_failed.ratio, with_failed.violations, with_failed.messages, with_failed.latency) == \
        (without.ratio, without.violations, without.messages, without.latency)
    assert 7 not in curve(with_failed.messages, Algorithm.OPTIMAL)
    assert with_failed.runs == len(clean) + 2 and with_failed.n_failed == 2
    assert with_failed.failed[Algorithm.OPTIMAL] == 1 and with_failed.failed[Algorithm.BEST_LEADER] == 1
    assert with_failed.summary() == "18 runs, 2 seeds; 2 failed, left out (optimal 1, best-leader 1)"
    assert without.summary() == "16 runs, 2 seeds; none failed"


def test_unmeasured_values_leave_their_point_out() -> None:
    rows = [row(loss=0.0, return_ratio=None, latency_median_s=None), row(loss=0.0, return_ratio=0.8, latency_median_s=None),
            row(loss=0.1, return_ratio=float("nan"), latency_median_s=None)]
    stats = sweep_statistics(rows)
    assert {x: e.n for x, e in curve(stats.ratio[0], Algorithm.OPTIMAL).items()} == {0.0: 1}
    assert stats.latency.empty and not stats.messages.empty
    assert stats.without_ratio == 2 and stats.summary().endswith("; 2 without a return ratio")


def test_a_pyarrow_table_gives_the_same_statistics() -> None:
    pa = pytest.importorskip("pyarrow")
    rows = _grid() + [row(error="boom", return_ratio=None)]
    assert sweep_statistics(pa.Table.from_pylist(rows)) == sweep_statistics(rows)


# -- bad tables ----------------------------------------------------------------------------------

def test_no_rows() -> None:
    assert "no runs" in error_of([]).message


def test_every_run_failed() -> None:
    err = error_of([row(loss=x, error=f"crash {x}") for x in (0.0, 0.1)])
    assert err.key == "error" and "every run failed (2 of 2)" in err.message and "crash 0.0" in err.message


@pytest.mark.parametrize("column", REQUIRED_COLUMNS)
def test_a_required_column_missing(column: str) -> None:
    rows = [row(loss=0.0), row(loss=0.1)]
    del rows[1][column]
    err = error_of(rows)
    assert err.key == column and "missing" in err.message and "row 1" in err.message


def test_a_required_column_missing_from_a_pyarrow_table() -> None:
    pa = pytest.importorskip("pyarrow")
    table = pa.Table.from_pylist([row(loss=0.0), row(loss=0.1)]).drop_columns(["vehicle_stages"])
    assert error_of(table).key == "vehicle_stages"


def test_nothing_varies() -> None:
    err = error_of([row(algorithm=a, seed=s) for a in ("optimal", "best-paths") for s in range(3)])
    assert err.key is None and "nothing varies" in err.message and "loss=0" in err.message
    assert "nothing to plot against" in err.message


def test_an_axis_varying_only_among_failed_runs_is_not_varying() -> None:
    assert "nothing varies" in error_of([row(), row(loss=0.3, error="lost")]).message


@pytest.mark.parametrize(("column", "value", "words"), [
    ("algorithm", "simulated-annealing", "unknown algorithm"),
    ("loss", "high", "not a number"),
    ("loss", None, "not a number"),
    ("comm_range", math.inf, "not a finite number"),
    ("violations", 1.5, "not a count"),
    ("vehicle_stages", -3, "not a count"),
    ("return_ratio", "0.9", "not a number"),
])
def test_a_malformed_cell(column: str, value: Any, words: str) -> None:
    bad = row(loss=0.1)
    bad[column] = value
    err = error_of([row(loss=0.0), bad])
    assert err.key == column and err.message.startswith(f"row 1: {words}")


def test_not_a_table() -> None:
    assert "not a table" in error_of({"loss": [0.0, 0.1]}).message
    assert "not a mapping" in error_of([row(), 3]).message


def test_the_statistics_load_no_plotting() -> None:
    tree = ast.parse((ROOT / "coordinator" / "figures" / "sweep_data.py").read_text(encoding="utf-8"))
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert not any(name.split(".")[0] == "matplotlib" for name in imported), imported


# -- the figure ----------------------------------------------------------------------------------

def _pixels(path: Path) -> Any:
    from matplotlib.image import imread

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return imread(path)[..., :3]


def _count(rgb: Any, colour: str, tol: float = 0.02) -> int:
    """Pixels of ``colour`` within ``tol`` per channel."""
    import numpy as np
    from matplotlib.colors import to_rgb

    return int(np.count_nonzero(np.all(np.abs(rgb - np.array(to_rgb(colour))) <= tol, axis=-1)))


def test_the_figure_has_a_panel_per_varying_axis_and_every_algorithm_in_its_colour(tmp_path: Path) -> None:
    import numpy as np

    from coordinator.figures.palette import ALGORITHM_COLOURS
    from coordinator.figures.sweep import plot_sweep

    rows = [row(algorithm=a, loss=loss, n_vehicles=n, seed=s, return_ratio=0.9 - loss + s / 20 - i / 10,
                messages_per_stage=float(n * (n - 1) * (i + 1)), latency_median_s=(n + i) / 1000,
                violations=i + s, vehicle_stages=n * 10)
            for i, a in enumerate(Algorithm) for loss in (0.0, 0.1, 0.3) for n in (3, 5) for s in (0, 1)]
    rows.append(row(loss=0.1, error="timed out", return_ratio=None))
    out = plot_sweep(rows, tmp_path / "sweep.png", title="a sweep")
    assert out == tmp_path / "sweep.png"
    rgb = _pixels(out)
    # 2 ratio panels + 3 in rows of 3: wider than tall, two rows of panels
    assert rgb.shape[1] > 1200 and 700 < rgb.shape[0] < rgb.shape[1], rgb.shape
    channels = (rgb * 255).round().astype(np.uint32)
    distinct = np.unique(channels[..., 0] << 16 | channels[..., 1] << 8 | channels[..., 2])
    assert distinct.size > 200, distinct.size
    for algorithm, colour in ALGORITHM_COLOURS.items():
        assert _count(rgb, colour) > 500, algorithm
    assert _count(rgb, "#ff00ff") == 0  # the check sees a colour that is not drawn


def test_a_figure_of_one_algorithm_shows_only_its_colour(tmp_path: Path) -> None:
    from coordinator.figures.palette import ALGORITHM_COLOURS
    from coordinator.figures.sweep import plot_sweep

    rows = [row(algorithm="best-paths", stages=k, seed=s, return_ratio=0.8 + s / 10) for k in (10, 20) for s in (0, 1)]
    rgb = _pixels(plot_sweep(rows, tmp_path / "one.png"))
    assert _count(rgb, ALGORITHM_COLOURS[Algorithm.BEST_PATHS]) > 500
    assert _count(rgb, ALGORITHM_COLOURS[Algorithm.OPTIMAL]) == 0
    assert _count(rgb, ALGORITHM_COLOURS[Algorithm.BEST_LEADER]) == 0


def test_every_algorithm_has_its_own_colour() -> None:
    from coordinator.figures.palette import ALGORITHM_COLOURS

    assert set(ALGORITHM_COLOURS) == set(Algorithm)
    assert len(set(ALGORITHM_COLOURS.values())) == len(Algorithm)


def test_a_bad_table_draws_nothing(tmp_path: Path) -> None:
    from coordinator.figures.sweep import plot_sweep

    with pytest.raises(ScenarioError, match="nothing varies"):
        plot_sweep([row(), row(seed=1)], tmp_path / "none.png", source="runs.parquet")
    assert not (tmp_path / "none.png").exists()

