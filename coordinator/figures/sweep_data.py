"""What the figure of a sweep shows, computed from its table of runs (no I/O, no plotting).

A table is a sequence of row mappings, one per run with the columns of ``runs.parquet``, or
any table with ``column_names`` and ``to_pylist()`` (a pyarrow Table). A run whose ``error``
is set failed: it is left out of every statistic and counted. Means are pooled over every
run sharing a value of the axis plotted against (the seeds and the other axes' values), with a
95 % Student-t interval over those runs. Bad input raises :class:`~scenario.ScenarioError`
naming the table and the column.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from numbers import Real
from typing import Any

from scenario import ScenarioError

__all__ = [
    "Algorithm",
    "Axis",
    "Outcome",
    "REQUIRED_COLUMNS",
    "Estimate",
    "Point",
    "Curve",
    "Panel",
    "ViolationRate",
    "SweepStatistics",
    "t_interval",
    "sweep_statistics",
]

#: Confidence of every interval drawn.
CONFIDENCE = 0.95
#: Violations are counted per this many vehicle-stages.
PER_VEHICLE_STAGES = 10_000


class Algorithm(StrEnum):
    """The planners a sweep compares, in the order they are drawn."""

    OPTIMAL = "optimal"
    BEST_LEADER = "best-leader"
    BEST_PATHS = "best-paths"


class Axis(StrEnum):
    """The numeric axes of a sweep, in the order their panels are drawn."""

    LOSS = "loss"
    COMM_RANGE = "comm_range"
    CRASH_RATE = "crash_rate"
    LINK_DOWN_RATE = "link_down_rate"
    N_VEHICLES = "n_vehicles"
    LOOKAHEAD = "lookahead"
    STAGES = "stages"

    @property
    def label(self) -> str:
        return _AXIS_LABELS[self]

    @property
    def integer(self) -> bool:
        return self in (Axis.N_VEHICLES, Axis.LOOKAHEAD, Axis.STAGES)


_AXIS_LABELS = {
    Axis.LOSS: "message loss probability",
    Axis.COMM_RANGE: "radio range",
    Axis.CRASH_RATE: "crash rate",
    Axis.LINK_DOWN_RATE: "link-down rate",
    Axis.N_VEHICLES: "team size N",
    Axis.LOOKAHEAD: "lookahead (stages)",
    Axis.STAGES: "mission stages",
}


class Outcome(StrEnum):
    """The per-run outcomes drawn against an axis; ``None`` in a row means not measured."""

    RETURN_RATIO = "return_ratio"
    MESSAGES_PER_STAGE = "messages_per_stage"
    LATENCY_MEDIAN = "latency_median_s"

    @property
    def label(self) -> str:
        return _OUTCOME_LABELS[self]


_OUTCOME_LABELS = {
    Outcome.RETURN_RATIO: "return ratio (team / centralised)",
    Outcome.MESSAGES_PER_STAGE: "messages per stage",
    Outcome.LATENCY_MEDIAN: "stage latency, median (s)",
}

#: The columns the figure reads; the axes of a sweep are always present.
REQUIRED_COLUMNS: tuple[str, ...] = ("algorithm", "seed", "runtime", *Axis, "error", *Outcome, "violations",
                                     "vehicle_stages")


@dataclass(frozen=True)
class Estimate:
    """The mean of ``n`` runs and the half-width of its 95 % t-interval (``None`` for one run)."""

    mean: float
    half_width: float | None
    n: int

    @property
    def low(self) -> float:
        return self.mean - (self.half_width or 0.0)

    @property
    def high(self) -> float:
        return self.mean + (self.half_width or 0.0)


@dataclass(frozen=True)
class Point:
    """One value of the axis and the estimate over the runs that share it."""

    x: float
    estimate: Estimate


@dataclass(frozen=True)
class Curve:
    """One algorithm's points, by increasing x; values not measured leave their x out."""

    algorithm: Algorithm
    points: tuple[Point, ...]


@dataclass(frozen=True)
class Panel:
    """An outcome against an axis, one curve per algorithm; ``pooled`` says what each mean is over."""

    outcome: Outcome
    axis: Axis
    pooled: str
    curves: tuple[Curve, ...]

    @property
    def empty(self) -> bool:
        return not any(c.points for c in self.curves)


@dataclass(frozen=True)
class ViolationRate:
    """An algorithm's violations over all its successful runs, and the vehicle-stages flown."""

    algorithm: Algorithm
    violations: int
    vehicle_stages: int

    @property
    def per_10k(self) -> float | None:
        """Violations per 10,000 vehicle-stages; ``None`` when no stage was flown."""
        if self.vehicle_stages == 0:
            return None
        return self.violations / self.vehicle_stages * PER_VEHICLE_STAGES


@dataclass(frozen=True)
class SweepStatistics:
    """Everything the sweep figure draws.

    ``scale`` panels (messages, latency) are against N, or against the first varying axis
    when N does not vary.
    """

    runs: int
    failed: Mapping[Algorithm, int]
    seeds: int
    algorithms: tuple[Algorithm, ...]
    varying: tuple[Axis, ...]
    ratio: tuple[Panel, ...]
    violations: tuple[ViolationRate, ...]
    messages: Panel
    latency: Panel
    without_ratio: int  # successful runs whose return ratio is undefined

    @property
    def n_failed(self) -> int:
        return sum(self.failed.values())

    @property
    def scale_axis(self) -> Axis:
        return self.messages.axis

    def summary(self) -> str:
        """One line: runs, seeds, and how many failed (left out) of which algorithm."""
        text = f"{self.runs} runs, {self.seeds} seed{'s' if self.seeds != 1 else ''}"
        if self.n_failed:
            by = ", ".join(f"{a} {n}" for a, n in self.failed.items() if n)
            text += f"; {self.n_failed} failed, left out ({by})"
        else:
            text += "; none failed"
        if self.without_ratio:
            text += f"; {self.without_ratio} without a return ratio"
        return text


def t_interval(values: Sequence[float]) -> Estimate:
    """The mean of ``values`` and the 95 % Student-t half-width ``t(0.975, n-1) * sd / sqrt(n)``.

    Raises
    ------
    ValueError
        ``values`` is empty.
    """
    n = len(values)
    if n == 0:
        raise ValueError("no values")
    mean = math.fsum(values) / n
    if n == 1:
        return Estimate(mean, None, 1)
    # stdtrit is the quantile scipy.stats.t.ppf returns, at a third of its import time; imported
    # only now, as the colour palette imports this module into processes that never draw.
    from scipy.special import stdtrit

    sd = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
    return Estimate(mean, float(stdtrit(n - 1, 0.5 + CONFIDENCE / 2)) * sd / math.sqrt(n), n)


@dataclass(frozen=True)
class _Run:
    """One successful run, as the statistics read it."""

    algorithm: Algorithm
    seed: int
    runtime: str
    axes: Mapping[Axis, float]
    outcomes: Mapping[Outcome, float | None]
    violations: int
    vehicle_stages: int


class _Table:
    """Checked access to the table's cells; every failure names the table, the column and the row."""

    def __init__(self, table: Any, source: str) -> None:
        self.source = source
        if hasattr(table, "column_names") and hasattr(table, "to_pylist"):
            for column in REQUIRED_COLUMNS:
                if column not in table.column_names:
                    raise ScenarioError("missing column", source=source, key=column)
            table = table.to_pylist()
        if isinstance(table, Mapping) or not isinstance(table, Iterable):
            raise ScenarioError("not a table of runs (expected a list of rows)", source=source)
        self.rows: list[Mapping[str, Any]] = list(table)
        if not self.rows:
            raise ScenarioError("no runs: the table is empty", source=source)
        for i, row in enumerate(self.rows):
            if not isinstance(row, Mapping):
                raise ScenarioError(f"row {i} is not a mapping of columns", source=source)
            for column in REQUIRED_COLUMNS:
                if column not in row:
                    raise ScenarioError(f"missing column (row {i} has none)", source=source, key=column)

    def fail(self, i: int, column: str, reason: str) -> ScenarioError:
        return ScenarioError(f"row {i}: {reason}", source=self.source, key=column)

    def number(self, i: int, column: str, *, optional: bool = False) -> float | None:
        value = self.rows[i][column]
        if value is None and optional:
            return None
        if isinstance(value, bool) or not isinstance(value, Real):
            raise self.fail(i, column, f"not a number: {value!r}")
        x = float(value)
        if math.isnan(x) and optional:
            return None
        if not math.isfinite(x):
            raise self.fail(i, column, f"not a finite number: {value!r}")
        return x

    def _axis(self, i: int, axis: Axis) -> float:
        x = self.number(i, axis)
        assert x is not None  # not optional
        return x

    def count(self, i: int, column: str) -> int:
        x = self.number(i, column)
        assert x is not None  # not optional
        if x != int(x) or x < 0:
            raise self.fail(i, column, f"not a count: {self.rows[i][column]!r}")
        return int(x)

    def algorithm(self, i: int) -> Algorithm:
        value = self.rows[i]["algorithm"]
        try:
            return Algorithm(value)
        except ValueError:
            known = ", ".join(a.value for a in Algorithm)
            raise self.fail(i, "algorithm", f"unknown algorithm {value!r} (expected one of {known})") from None

    def error(self, i: int) -> str | None:
        value = self.rows[i]["error"]
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return None
        return str(value) or None

    def run(self, i: int) -> _Run:
        return _Run(
            algorithm=self.algorithm(i),
            seed=self.count(i, "seed"),
            runtime=str(self.rows[i]["runtime"]),
            axes={a: self._axis(i, a) for a in Axis},
            outcomes={o: self.number(i, o, optional=True) for o in Outcome},
            violations=self.count(i, "violations"),
            vehicle_stages=self.count(i, "vehicle_stages"),
        )


def _join(words: Sequence[str]) -> str:
    return words[0] if len(words) == 1 else ", ".join(words[:-1]) + " and " + words[-1]


def _pooled(axis: Axis, varying: Sequence[Axis], runs: Sequence[_Run]) -> str:
    """What each mean against ``axis`` is taken over, e.g. ``"mean over seeds and loss"``."""
    over = ["seeds"] if len({r.seed for r in runs}) > 1 else []
    others = [a.value for a in varying if a is not axis]
    # Named while they fit a panel's title, counted beyond.
    over += others if len(others) <= 2 else [f"the {len(others)} other axes"]
    if len({r.runtime for r in runs}) > 1:
        over.append("runtime")
    return "mean over " + (_join(over) if over else "repeated runs")


def _panel(outcome: Outcome, axis: Axis, runs: Sequence[_Run], algorithms: Sequence[Algorithm],
           varying: Sequence[Axis]) -> Panel:
    curves = []
    for alg in algorithms:
        by_x: dict[float, list[float]] = {}
        for r in runs:
            value = r.outcomes[outcome]
            if r.algorithm is alg and value is not None:
                by_x.setdefault(r.axes[axis], []).append(value)
        curves.append(Curve(alg, tuple(Point(x, t_interval(by_x[x])) for x in sorted(by_x))))
    return Panel(outcome, axis, _pooled(axis, varying, runs), tuple(curves))


def sweep_statistics(rows: Any, *, source: str = "runs") -> SweepStatistics:
    """The statistics of a sweep's table of runs (see the module).

    Parameters
    ----------
    rows : sequence of mappings, or a table with ``column_names`` and ``to_pylist()``
        One row per run; every column of :data:`REQUIRED_COLUMNS`.
    source : str
        What errors call the table, e.g. the path of ``runs.parquet``.

    Raises
    ------
    ScenarioError
        No rows, a required column missing or malformed, every run failed, or no axis takes
        two or more values among the successful runs (nothing to plot against).
    """
    table = _Table(rows, source)
    failed = {a: 0 for a in Algorithm}
    runs: list[_Run] = []
    first_error = ""
    for i in range(len(table.rows)):
        error = table.error(i)
        if error is None:
            runs.append(table.run(i))
        else:
            failed[table.algorithm(i)] += 1
            first_error = first_error or error
    if not runs:
        raise ScenarioError(f"every run failed ({len(table.rows)} of {len(table.rows)}); the first: {first_error}",
                            source=source, key="error")
    varying = tuple(a for a in Axis if len({r.axes[a] for r in runs}) > 1)
    if not varying:
        same = ", ".join(f"{a}={runs[0].axes[a]:g}" for a in Axis)
        raise ScenarioError(f"nothing varies: every successful run has {same}; nothing to plot against",
                            source=source)
    algorithms = tuple(a for a in Algorithm if any(r.algorithm is a for r in runs))
    scale = Axis.N_VEHICLES if Axis.N_VEHICLES in varying else varying[0]
    return SweepStatistics(
        runs=len(table.rows),
        failed=failed,
        seeds=len({r.seed for r in runs}),
        algorithms=algorithms,
        varying=varying,
        ratio=tuple(_panel(Outcome.RETURN_RATIO, a, runs, algorithms, varying) for a in varying),
        violations=tuple(ViolationRate(alg, sum(r.violations for r in runs if r.algorithm is alg),
                                       sum(r.vehicle_stages for r in runs if r.algorithm is alg))
                         for alg in algorithms),
        messages=_panel(Outcome.MESSAGES_PER_STAGE, scale, runs, algorithms, varying),
        latency=_panel(Outcome.LATENCY_MEDIAN, scale, runs, algorithms, varying),
        without_ratio=sum(1 for r in runs if r.outcomes[Outcome.RETURN_RATIO] is None),
    )
