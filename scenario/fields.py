"""Fields of returns for the lattice world: read from CSV, or generated from a seed.

A field is a float64 array ``F`` of shape ``(rows, width)``: ``F[y, c]`` is the return of
lateral position ``x_min + c`` on longitudinal row ``y``; the team starts on row 0.

Random fields
-------------
:func:`random_field` draws every cell independently with ``numpy.random.default_rng(seed)``:
an opportunity with probability ``opportunity_density`` (a return in ``(0, opportunity_magnitude]``),
a hazard with probability ``hazard_density`` (a return in ``[-hazard_magnitude, 0)``), empty
(return 0) otherwise.

Returns are quantised to multiples of :data:`QUANTUM` = 1/64. Why: sums of multiples of
1/64 (far below 2**47 in size) are exact in float64, so a team return does not depend on
the order of summation (planner, simulator, a decentralised protocol and a test's own
evaluation all get the same bits), and two plans of equal value compare equal, so the
documented tie rule decides between them rather than rounding noise.

The cells are drawn in row-major order from one stream (two uniforms per cell), so the
first ``r`` rows are the same whatever the total number of rows: a longer mission on the
same seed flies over the same field, extended.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ScenarioError

__all__ = ["QUANTUM", "MAX_CELLS", "RandomField", "random_field", "read_field_csv", "parse_field_csv"]

#: Returns of a random field are integer multiples of this.
QUANTUM: float = 1.0 / 64.0

#: Largest field (rows x width) the generator builds; guards against a typo eating memory.
MAX_CELLS: int = 50_000_000


@dataclass(frozen=True)
class RandomField:
    """The ``[lattice.random]`` table: parameters of a seeded random field.

    Attributes
    ----------
    seed : int
        Seed of ``numpy.random.default_rng``.
    width : int
        Number of lateral positions ``W``.
    rows : int or None
        Number of rows; ``None`` means ``stages + lookahead`` of the mission.
    x_min : int
        Lateral position of column 0.
    opportunity_density, hazard_density : float
        Probability of a cell being an opportunity / a hazard (their sum is at most 1).
    opportunity_magnitude, hazard_magnitude : float
        Largest absolute return of an opportunity / a hazard.
    """

    seed: int
    width: int
    rows: int | None = None
    x_min: int = 0
    opportunity_density: float = 0.15
    hazard_density: float = 0.10
    opportunity_magnitude: float = 1.0
    hazard_magnitude: float = 1.0

    def generate(self, rows: int) -> np.ndarray:
        """The field with ``rows`` rows (see :func:`random_field`)."""
        return random_field(
            self.seed,
            self.width,
            rows,
            opportunity_density=self.opportunity_density,
            hazard_density=self.hazard_density,
            opportunity_magnitude=self.opportunity_magnitude,
            hazard_magnitude=self.hazard_magnitude,
        )


def _levels(magnitude: float) -> int:
    # Number of quantum steps in (0, magnitude]: the magnitude rounded to 1/64.
    return int(round(magnitude / QUANTUM))


def random_field(
    seed: int,
    width: int,
    rows: int,
    *,
    opportunity_density: float = 0.15,
    hazard_density: float = 0.10,
    opportunity_magnitude: float = 1.0,
    hazard_magnitude: float = 1.0,
) -> np.ndarray:
    """Draw a seeded field of returns, quantised to multiples of :data:`QUANTUM`.

    Parameters
    ----------
    seed : int
        Seed of ``numpy.random.default_rng``; equal arguments give equal fields.
    width, rows : int
        Shape of the field, ``(rows, width)``.
    opportunity_density, hazard_density : float
        Probabilities in ``[0, 1]`` with sum at most 1.
    opportunity_magnitude, hazard_magnitude : float
        Non-negative; rounded to the nearest multiple of 1/64. An opportunity's return is
        uniform over ``{1, ..., n}/64`` with ``n = round(64 * opportunity_magnitude)``,
        a hazard's the negative of the same over ``hazard_magnitude`` (0 if ``n`` is 0).

    Returns
    -------
    ndarray of float64, shape (rows, width)

    Raises
    ------
    ValueError
        For parameters outside the ranges above (the scenario loader checks them first
        and names the key).

    Notes
    -----
    ``O(rows * width)``. Row-major draws make the field prefix-stable in ``rows``.
    """
    if rows < 0 or width < 1 or rows * width > MAX_CELLS:
        raise ValueError(f"field shape ({rows}, {width}) is empty or above {MAX_CELLS} cells")
    if not (0 <= opportunity_density <= 1 and 0 <= hazard_density <= 1):
        raise ValueError("densities must lie in [0, 1]")
    if opportunity_density + hazard_density > 1:
        raise ValueError("opportunity_density + hazard_density must be at most 1")
    if opportunity_magnitude < 0 or hazard_magnitude < 0:
        raise ValueError("magnitudes must be non-negative")
    u = np.random.default_rng(seed).random((rows, width, 2))
    kind, level = u[..., 0], u[..., 1]
    n_opp, n_haz = _levels(opportunity_magnitude), _levels(hazard_magnitude)
    field = np.zeros((rows, width), dtype=np.float64)
    opp = kind < opportunity_density
    haz = (kind >= opportunity_density) & (kind < opportunity_density + hazard_density)
    if n_opp:
        field[opp] = (np.floor(level[opp] * n_opp) + 1) * QUANTUM
    if n_haz:
        field[haz] = -(np.floor(level[haz] * n_haz) + 1) * QUANTUM
    return field


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _is_header(cells: list[str]) -> bool:
    """Whether a first line is column names rather than numbers: no cell of it is a number."""
    return not any(_is_number(c) for c in cells if c.strip())


def parse_field_csv(text: str, source: str) -> np.ndarray:
    """Parse a field from CSV text: comma-separated numbers, no header, one row per line.

    Parameters
    ----------
    text : str
        The file contents. Blank lines are allowed only at the end.
    source : str
        File name for error messages.

    Returns
    -------
    ndarray of float64, shape (rows, width)

    Raises
    ------
    ScenarioError
        Naming the line (and column) of an empty or non-numeric cell, a non-finite value,
        a blank line inside the field, a row whose width differs from line 1's, or a header
        line (a first line without any number).
    """
    rows: list[list[float]] = []
    blank_at: int | None = None
    reader = csv.reader(io.StringIO(text))
    for cells in reader:
        line = reader.line_num
        if not cells or all(not c.strip() for c in cells):
            blank_at = blank_at or line
            continue
        if blank_at is not None:
            raise ScenarioError("blank line inside the field (each line is one row)", source=source, line=blank_at)
        if not rows and _is_header(cells):
            shown = ", ".join(repr(c.strip()) for c in cells[:3]) + (", ..." if len(cells) > 3 else "")
            raise ScenarioError(f"no header allowed: {shown} looks like column names (the first line is row 0, "
                                "numbers only)", source=source, line=line)
        values = []
        for col, cell in enumerate(cells, start=1):
            try:
                v = float(cell)
            except ValueError:
                what = "is empty" if not cell.strip() else f"{cell.strip()!r} is not a number"
                raise ScenarioError(f"column {col} {what}", source=source, line=line) from None
            if not math.isfinite(v):
                raise ScenarioError(f"column {col}: {cell.strip()!r} is not finite", source=source, line=line)
            values.append(v)
        if rows and len(values) != len(rows[0]):
            raise ScenarioError(
                f"{len(values)} values, expected {len(rows[0])} as on the first row (rows must have equal widths)",
                source=source,
                line=line,
            )
        rows.append(values)
    if not rows:
        raise ScenarioError("the field is empty", source=source)
    return np.asarray(rows, dtype=np.float64)


def read_field_csv(path: Path, source: str | None = None) -> np.ndarray:
    """Read a field CSV file (see :func:`parse_field_csv`).

    Parameters
    ----------
    path : Path
    source : str, optional
        How to name the file in messages (default: ``path`` as given).

    Raises
    ------
    ScenarioError
        If the file cannot be read or is malformed.
    """
    name = source or str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ScenarioError(f"cannot read the field file: {reason}", source=name) from exc
    return parse_field_csv(text, name)
