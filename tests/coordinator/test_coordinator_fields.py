"""The random field generator and the field CSV parser."""

from __future__ import annotations

import numpy as np
import pytest

from scenario.errors import ScenarioError
from scenario.fields import QUANTUM, RandomField, parse_field_csv, random_field

pytestmark = pytest.mark.unit


def test_random_field_is_deterministic_per_seed() -> None:
    a = random_field(3, 30, 40)
    b = random_field(3, 30, 40)
    c = random_field(4, 30, 40)
    assert a.shape == (40, 30) and a.dtype == np.float64
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_random_field_is_prefix_stable_in_rows() -> None:
    # A longer mission on the same seed flies over the same field, extended.
    long = random_field(9, 25, 100, opportunity_density=0.3, hazard_density=0.2)
    short = random_field(9, 25, 7, opportunity_density=0.3, hazard_density=0.2)
    assert np.array_equal(long[:7], short)


def test_random_field_respects_densities_roughly() -> None:
    f = random_field(11, 200, 200, opportunity_density=0.15, hazard_density=0.10)
    cells = f.size
    assert abs((f > 0).sum() / cells - 0.15) < 0.01
    assert abs((f < 0).sum() / cells - 0.10) < 0.01


@pytest.mark.parametrize("m_opp, m_haz", [(1.0, 1.0), (2.5, 0.25), (1 / 64, 3.0)])
def test_random_field_is_quantised_and_within_magnitudes(m_opp: float, m_haz: float) -> None:
    f = random_field(5, 60, 60, opportunity_density=0.4, hazard_density=0.4,
                     opportunity_magnitude=m_opp, hazard_magnitude=m_haz)
    steps = f / QUANTUM
    assert np.array_equal(steps, np.round(steps)), "returns must be multiples of 1/64"
    assert f.max() <= m_opp and f[f > 0].min() >= QUANTUM
    assert f.min() >= -m_haz and f[f < 0].max() <= -QUANTUM
    # Sums are exact: any summation order gives the same bits.
    flat = f.ravel()
    assert float(np.sum(flat)) == float(sum(reversed(flat.tolist())))


def test_random_field_extreme_densities() -> None:
    assert not random_field(1, 10, 10, opportunity_density=0, hazard_density=0).any()
    full = random_field(1, 10, 10, opportunity_density=0.5, hazard_density=0.5)
    assert (full != 0).all()
    with pytest.raises(ValueError):
        random_field(1, 10, 10, opportunity_density=0.7, hazard_density=0.5)


def test_random_field_dataclass_generates_the_same_field() -> None:
    cfg = RandomField(seed=8, width=12, hazard_density=0.3, opportunity_magnitude=2.0)
    assert np.array_equal(
        cfg.generate(9),
        random_field(8, 12, 9, opportunity_density=0.15, hazard_density=0.3, opportunity_magnitude=2.0),
    )


def test_parse_field_csv_reads_rows() -> None:
    f = parse_field_csv("0, 1.5,-2\n0.25,0,1e-3\n\n\n", "f.csv")
    assert f.tolist() == [[0.0, 1.5, -2.0], [0.25, 0.0, 0.001]]


@pytest.mark.parametrize(
    "text, line, fragment",
    [
        ("0,1,2\n0,abc,2\n", 2, "'abc' is not a number"),
        ("0,1,2\n0,1,2\n3,4\n", 3, "2 values, expected 3"),
        ("0,1,2\n0,,2\n", 2, "column 2 is empty"),
        ("0,1,2\n\n0,1,2\n", 2, "blank line"),
        ("0,nan,2\n", 1, "not finite"),
        ("0,1\ninf,1\n", 2, "not finite"),
        ("x0,x1,x2\n0,1,2\n", 1, "no header allowed: 'x0', 'x1', 'x2' looks like column names"),
        ("a,1\n0,1\n", 1, "column 1 'a' is not a number"),  # a number in it: a bad row, not a header
    ],
)
def test_parse_field_csv_names_the_bad_line(text: str, line: int, fragment: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_field_csv(text, "f.csv")
    assert info.value.line == line
    assert str(info.value).startswith(f"f.csv line {line}: ")
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_parse_field_csv_rejects_empty() -> None:
    with pytest.raises(ScenarioError, match="empty"):
        parse_field_csv("\n\n", "f.csv")
