"""Independent checks for the coordinator tests.

Written from the formats (docs/formats.md) and the paper, not from coordinator's code:
feasibility and returns are recomputed with plain loops from the raw field and positions.
"""

from __future__ import annotations

import json
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def path_violation(
    starts: Sequence[int],
    paths: Sequence[Sequence[int]],
    controls: Sequence[int],
    lo: float,
    hi: float,
    x_min: int,
    width: int,
) -> str | None:
    """Why a joint lattice plan is infeasible, or ``None`` if it is feasible.

    ``paths[n]`` are positions at steps 1..L of vehicle ``n`` starting at ``starts[n]``.
    """
    n_veh = len(starts)
    if len(paths) != n_veh:
        return f"{len(paths)} paths for {n_veh} vehicles"
    steps = len(paths[0])
    for n in range(n_veh):
        if len(paths[n]) != steps:
            return f"vehicle {n} has {len(paths[n])} steps"
        prev = starts[n]
        for t, x in enumerate(paths[n]):
            if x - prev not in controls:
                return f"vehicle {n} step {t + 1}: move {x - prev} is not a control"
            if not x_min <= x < x_min + width:
                return f"vehicle {n} step {t + 1}: {x} outside the field"
            prev = x
    for t in range(steps):
        for n in range(n_veh - 1):
            gap = paths[n + 1][t] - paths[n][t]
            if not lo < gap < hi:
                return f"step {t + 1}: spacing {gap} between {n} and {n + 1}"
    return None


def lattice_return(rows: Sequence[Sequence[float]], x_min: int, paths: Sequence[Sequence[int]]) -> float:
    """Sum over vehicles and steps j of ``rows[j-1][x - x_min]`` (exact on 1/64 grids)."""
    return float(sum(rows[t][x - x_min] for path in paths for t, x in enumerate(path)))


def write(tmp: Path, name: str, text: str) -> Path:
    """Write dedented ``text`` to ``tmp/name`` and return the path."""
    p = tmp / name
    p.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
    return p


def write_csv(tmp: Path, name: str, rows: np.ndarray) -> Path:
    """Write a field as exact CSV (repr of each float)."""
    p = tmp / name
    p.write_text("".join(",".join(repr(float(v)) for v in row) + "\n" for row in rows), encoding="utf-8")
    return p


def write_json(tmp: Path, name: str, obj: object) -> Path:
    """Write ``obj`` as JSON to ``tmp/name``."""
    p = tmp / name
    p.write_text(json.dumps(obj), encoding="utf-8")
    return p


def grid_field(rng: np.random.Generator, rows: int, width: int) -> np.ndarray:
    """A random field on the 1/64 grid with many zeros and ties."""
    return rng.integers(-3, 4, size=(rows, width)).astype(np.float64) * (rng.integers(0, 3, size=(rows, width)) / 64.0)


SCENARIO_TEMPLATE = """
[team]
positions = {positions}
min_separation = {lo}
max_separation = {hi}

[lattice]
controls = {controls}
lookahead = {lookahead}
field = "field.csv"

[mission]
stages = {stages}
"""


def lattice_scenario(
    tmp: Path,
    field: np.ndarray,
    *,
    positions: Sequence[int],
    lo: float = 1,
    hi: float = 5,
    controls: Sequence[int] = (-2, -1, 0, 1, 2),
    lookahead: int = 3,
    stages: int = 5,
    name: str = "scenario.toml",
) -> Path:
    """A scenario file with a CSV field next to it."""
    write_csv(tmp, "field.csv", field)
    return write(
        tmp,
        name,
        SCENARIO_TEMPLATE.format(
            positions=list(positions), lo=lo, hi=hi, controls=list(controls), lookahead=lookahead, stages=stages
        ),
    )
