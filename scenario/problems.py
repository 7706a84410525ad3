"""Single-stage planning problems: JSON files for ``coopsearch plan``.

Two kinds (``docs/formats.md`` has the exact formats):

``"lattice"``
    A team on the lattice and the ``L`` rows it senses; solved by
    :func:`planners.plan_lattice`. Output: ``paths`` (positions at steps 1..L).
``"candidates"``
    Explicit candidate sets per vehicle (the plane world, or anything else); solved by
    :func:`planners.plan_candidates`. Output: ``choices`` (candidate index per vehicle).

Endpoint labels of the candidates kind (used by ``best-paths``, which keeps the best
candidate per endpoint): two candidates of a vehicle share a label exactly when their
last samples are equal.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from planners import (
    CandidateSet,
    ChainProblem,
    FieldWindow,
    InfeasibleError,
    LatticeSpec,
    Plan,
    PlannerError,
    ProblemError,
    explicit_problem,
    plan_candidates,
    plan_lattice,
)
from planners.lattice import check_positions

from .errors import ScenarioError
from .loader import check_lattice_size, planner_error, read_input
from .validate import Table, is_number

__all__ = [
    "PROBLEM_KINDS",
    "ENCODINGS",
    "MAX_PAIRS",
    "LatticeProblem",
    "CandidatesProblem",
    "Problem",
    "read_json",
    "parse_problem",
    "load_problem",
    "solve",
]

PROBLEM_KINDS: tuple[str, ...] = ("lattice", "candidates")
#: What the returns of a candidates problem are: plain numbers, or the plane world's encoding.
ENCODINGS: tuple[str, ...] = ("number", "plane")
#: Largest ``K_n * K_{n+1}`` of the candidates kind (the feasible-pair check is dense).
MAX_PAIRS: int = 25_000_000


@dataclass(frozen=True, eq=False)
class LatticeProblem:
    """A ``"kind": "lattice"`` problem.

    Attributes
    ----------
    spec : LatticeSpec
    window : FieldWindow
        Exactly ``spec.lookahead`` rows.
    positions : ndarray of int64, shape (N,)
    source : str
    """

    spec: LatticeSpec
    window: FieldWindow
    positions: np.ndarray
    source: str
    kind: ClassVar[str] = "lattice"


@dataclass(frozen=True, eq=False)
class CandidatesProblem:
    """A ``"kind": "candidates"`` problem.

    Attributes
    ----------
    problem : ChainProblem
        Built by :func:`planners.explicit_problem` from the samples.
    source : str
    encoding : {"number", "plane"}
        ``"plane"``: every return is the plane world's exact ``targets · 2**34 − length_mm``
        (``docs/plane.md``), so outputs decode returns into targets and length.
    """

    problem: ChainProblem
    source: str
    encoding: str = "number"
    kind: ClassVar[str] = "candidates"


Problem = LatticeProblem | CandidatesProblem


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a valid JSON number (returns must be finite)")


def read_json(text: str, source: str) -> Any:
    """Parse JSON text; a syntax error becomes a ScenarioError naming the line.

    ``NaN`` and ``Infinity``, which Python's parser accepts by default, are refused.
    """
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"invalid JSON: {exc.msg} (column {exc.colno})", source=source, line=exc.lineno) from exc
    except ValueError as exc:
        raise ScenarioError(f"invalid JSON: {exc}", source=source) from exc


def _number_rows(t: Table, name: str) -> np.ndarray:
    rows = t.list(name)
    if not rows:
        raise t.error(name, "must contain at least one row")
    width = None
    for r, row in enumerate(rows):
        key = f"{name}[{r}]"
        if not isinstance(row, list) or not row or not all(is_number(v) for v in row):
            raise t.error(key, "expected a non-empty list of finite numbers")
        if width is None:
            width = len(row)
        elif len(row) != width:
            raise t.error(key, f"has {len(row)} values, expected {width} as in {t.key(name)}[0] (rows must have equal widths)")
    return np.asarray(rows, dtype=np.float64)


def _lattice(top: Table) -> LatticeProblem:
    top.reject_unknown(("kind", "positions", "controls", "lookahead", "min_separation", "max_separation", "field"))
    positions = top.integers("positions")
    controls = top.integers("controls", (-2, -1, 0, 1, 2))
    lookahead = top.integer("lookahead", 5, minimum=1)
    check_lattice_size(top, controls, lookahead)
    lo, hi = top.number("min_separation", minimum=0), top.number("max_separation")
    field = top.table("field")
    field.reject_unknown(("x_min", "rows"))
    x_min = field.integer("x_min", 0)
    rows = _number_rows(field, "rows")
    if rows.shape[0] != lookahead:
        raise field.error("rows", f"expected exactly lookahead = {lookahead} rows, got {rows.shape[0]}")
    names = ("controls", "lookahead", "min_separation", "max_separation", "positions")
    try:
        spec = LatticeSpec(controls, lookahead, lo, hi)
        window = FieldWindow(x_min, rows)
        pos = check_positions(spec, window, np.asarray(positions, dtype=np.int64))
    except ProblemError as exc:
        raise planner_error(exc, top.source, {n: n for n in names}) from exc
    return LatticeProblem(spec, window, pos, top.source)


def _samples(c: Table, metric: str) -> np.ndarray:
    raw = c.list("samples")
    if not raw:
        raise c.error("samples", "must contain at least one sample")
    if metric == "lateral":
        if not all(is_number(s) for s in raw):
            raise c.error("samples", 'with "metric": "lateral", samples must be a list of numbers')
        return np.asarray(raw, dtype=np.float64)
    if not all(isinstance(s, list) and s and all(is_number(v) for v in s) for s in raw):
        raise c.error("samples", 'with "metric": "euclidean", samples must be a list of [x, y] points')
    if len({len(s) for s in raw}) != 1:
        raise c.error("samples", "every point must have the same number of coordinates")
    return np.asarray(raw, dtype=np.float64)


def _endpoint_labels(samples: np.ndarray) -> np.ndarray:
    last = samples[:, -1]
    _, labels = np.unique(last.reshape(last.shape[0], -1), axis=0, return_inverse=True)
    return labels.reshape(-1).astype(np.int64)


def _plane_return(value: float) -> bool:
    """Whether ``value`` decodes to a target count >= 0 and a length >= 0 (an integer above -2**34)."""
    return value == int(value) and -(2**34) < value < 2**53


def _candidates(top: Table) -> CandidatesProblem:
    top.reject_unknown(("kind", "encoding", "metric", "min_separation", "max_separation", "vehicles"))
    encoding = top.string("encoding", "number")
    if encoding not in ENCODINGS:
        raise top.error("encoding", f"expected one of {', '.join(map(repr, ENCODINGS))}, got {encoding!r}")
    metric = top.string("metric")
    if metric not in ("euclidean", "lateral"):
        raise top.error("metric", f"expected \"euclidean\" or \"lateral\", got {metric!r}")
    lo = top.number("min_separation", minimum=0)
    hi = top.number("max_separation")
    if not lo < hi:
        raise top.error("max_separation", f"must exceed min_separation ({lo}), got {hi}")
    vehicles = top.list("vehicles")
    if not vehicles:
        raise top.error("vehicles", "must list at least one vehicle")
    sets: list[CandidateSet] = []
    shape: tuple[int, ...] | None = None
    for n in range(len(vehicles)):
        v = top.item("vehicles", n)
        v.reject_unknown(("candidates",))
        cands = v.list("candidates")
        if not cands:
            raise v.error("candidates", "must list at least one candidate")
        samples, returns = [], []
        for k in range(len(cands)):
            c = v.item("candidates", k)
            c.reject_unknown(("samples", "return"))
            s = _samples(c, metric)
            if shape is None:
                shape = s.shape
            elif s.shape != shape:
                raise c.error(
                    "samples", f"has shape {list(s.shape)}, expected {list(shape)} like the first candidate"
                    " (every candidate has the same number of samples)"
                )
            samples.append(s)
            returns.append(float(c.number("return")))
            if encoding == "plane" and not _plane_return(returns[-1]):
                raise c.error("return", f"{returns[-1]!r} is not a plane return: with \"encoding\": \"plane\" it is "
                                        "the integer targets * 2**34 - length_mm (docs/plane.md)")
        arr = np.stack(samples)
        sets.append(CandidateSet(arr, np.asarray(returns, dtype=np.float64), _endpoint_labels(arr)))
    for n in range(len(sets) - 1):
        if sets[n].size * sets[n + 1].size > MAX_PAIRS:
            raise top.error(f"vehicles[{n + 1}]", f"too many candidate pairs with vehicle {n} (limit {MAX_PAIRS})")
    try:
        problem = explicit_problem(sets, lo, hi, metric)  # type: ignore[arg-type]
    except ProblemError as exc:
        raise ScenarioError(str(exc), source=top.source) from exc
    return CandidatesProblem(problem, top.source, encoding)


def parse_problem(data: Any, source: str) -> Problem:
    """Validate parsed JSON into a :class:`LatticeProblem` or :class:`CandidatesProblem`.

    Raises
    ------
    ScenarioError
        Naming the offending key (``positions``, ``field.rows[1]``,
        ``vehicles[0].candidates[2].return``, ...).
    """
    if not isinstance(data, Mapping):
        raise ScenarioError("a problem must be a JSON object", source=source)
    top = Table(data, source)
    kind = top.string("kind")
    if kind == "lattice":
        return _lattice(top)
    if kind == "candidates":
        return _candidates(top)
    raise top.error("kind", f"unknown kind {kind!r} (expected one of: {', '.join(PROBLEM_KINDS)})")


def load_problem(path: str | Path) -> Problem:
    """Load and validate a problem JSON file (see :func:`parse_problem`)."""
    path = Path(path)
    return parse_problem(read_json(read_input(path, "problem"), str(path)), str(path))


def solve(problem: Problem, algorithm: str) -> Plan:
    """Plan one stage with a named algorithm.

    Raises
    ------
    InfeasibleError
        No feasible joint plan for this algorithm (exit status 3).
    ScenarioError
        The planners refused the input (e.g. too large for ``brute-force``).
    """
    try:
        if isinstance(problem, LatticeProblem):
            return plan_lattice(problem.spec, problem.window, problem.positions, algorithm)
        return plan_candidates(problem.problem, algorithm)
    except InfeasibleError as exc:
        raise InfeasibleError(f"{algorithm}: {exc}") from exc
    except PlannerError as exc:
        raise ScenarioError(str(exc), source=problem.source) from exc
