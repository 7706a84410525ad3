"""The lattice world: canonical path order, returns, spacing-pair cache, problem assembly."""

from __future__ import annotations

import numpy as np
import pytest

from planners import FieldWindow, LatticeSpec, ProblemError, lattice_problem, path_offsets
from planners.candidates import pairs_from_samples
from planners.lattice import (
    check_positions,
    lattice_candidates,
    lattice_team_return,
    path_index,
    path_returns,
    spacing_pairs,
)

pytestmark = pytest.mark.unit

SPECS = [
    LatticeSpec((-2, -1, 0, 1, 2), 1, 1, 5),
    LatticeSpec((-2, -1, 0, 1, 2), 3, 1, 5),
    LatticeSpec((-2, -1, 0, 1, 2), 4, 0, 3),
    LatticeSpec((-1, 0, 1), 4, 1, 4),
    LatticeSpec((-1, 0, 1), 5, 0.5, 3.5),
    LatticeSpec((0, 1, 3), 3, 1, 5),
    LatticeSpec((0, 1, 3), 4, 0, 7),
    LatticeSpec((1, -1, 0), 3, -1, 3),
    LatticeSpec((2, -2, 1, -1, 0), 2, 2, 6),
]


@pytest.mark.parametrize("spec", SPECS, ids=repr)
def test_path_offsets_canonical_order(ref, spec: LatticeSpec) -> None:
    offs = path_offsets(spec)
    assert offs.shape == (spec.n_paths, spec.lookahead)
    assert not offs.flags.writeable
    expected = [p for _, p in ref.enumerate_paths(spec, 0)]
    np.testing.assert_array_equal(offs, np.array(expected))
    assert path_offsets(spec) is offs  # computed once per (U, L)


@pytest.mark.parametrize("spec", SPECS, ids=repr)
def test_path_index_round_trip(ref, spec: LatticeSpec) -> None:
    for idx, p in ref.enumerate_paths(spec, 7)[:: max(1, spec.n_paths // 50)]:
        assert path_index(spec, np.array(p), 7) == idx


def test_path_index_rejects_non_controls() -> None:
    spec = LatticeSpec((-1, 0, 1), 2, 0, 3)
    with pytest.raises(ProblemError, match="not a control"):
        path_index(spec, np.array([2, 2]), 0)


@pytest.mark.parametrize("seed", range(20))
def test_path_returns_and_candidates(ref, seed: int) -> None:
    case = ref.random_case(seed, 1, 1 + seed % 4)
    x = case.positions[0]
    got = path_returns(case.spec, case.window, x)
    expected = [ref.path_value(case.x_min, case.rows, p) for _, p in ref.enumerate_paths(case.spec, x)]
    np.testing.assert_array_equal(got, expected)
    cand = lattice_candidates(case.spec, case.window, x)
    assert (cand.samples[:, 0] == x).all()
    np.testing.assert_array_equal(cand.samples[:, 1:], x + path_offsets(case.spec))
    np.testing.assert_array_equal(cand.endpoints, cand.samples[:, -1])
    np.testing.assert_array_equal(cand.returns, got)


def test_values_at_and_field_extent() -> None:
    window = FieldWindow(-2, np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]))
    assert window.width == 3
    np.testing.assert_array_equal(window.values_at(2, np.array([-3, -2, 0, 1])), [-np.inf, 4.0, 6.0, -np.inf])


# --------------------------------------------------------------------------- spacing pairs


def _own_pairs(ref, spec: LatticeSpec, d: int) -> np.ndarray:  # noqa: ANN001
    """The feasible-pair matrix of two vehicles ``d`` apart, by :func:`conftest.pair_ok`."""
    a = ref.enumerate_paths(spec, 0)
    b = ref.enumerate_paths(spec, d)
    out = np.zeros((len(a), len(b)), dtype=bool)
    for i, pa in a:
        for j, pb in b:
            out[i, j] = ref.pair_ok(spec.min_separation, spec.max_separation, 0, pa, d, pb)
    return out


@pytest.mark.parametrize("spec", SPECS, ids=repr)
def test_spacing_pairs_equal_dense_check(ref, spec: LatticeSpec) -> None:
    """The prefix-extension cache equals the sample-by-sample check, for every spacing."""
    window = FieldWindow(-100, np.zeros((spec.lookahead, 300)))
    small = spec.n_paths <= 125
    for d in range(int(np.floor(spec.min_separation)) - 1, int(np.ceil(spec.max_separation)) + 2):
        got = spacing_pairs(spec, d)
        dense = pairs_from_samples(
            lattice_candidates(spec, window, 0),
            lattice_candidates(spec, window, d),
            spec.min_separation,
            spec.max_separation,
            "lateral",
        ).dense()
        np.testing.assert_array_equal(got.dense(), dense, err_msg=f"spacing {d}")
        if not spec.min_separation < d < spec.max_separation:
            assert got.nnz == 0
        if small:
            np.testing.assert_array_equal(got.dense(), _own_pairs(ref, spec, d), err_msg=f"spacing {d}")
        # CSR invariants: predecessors of each successor sorted ascending.
        for j in range(0, got.n_succ, max(1, got.n_succ // 40)):
            preds = got.predecessors(j)
            assert (np.diff(preds) > 0).all()
            np.testing.assert_array_equal(preds, np.flatnonzero(dense[:, j]))
        for i in range(0, got.n_pred, max(1, got.n_pred // 40)):
            np.testing.assert_array_equal(got.successors(i), np.flatnonzero(dense[i]))


def test_spacing_pairs_cached() -> None:
    spec = LatticeSpec()
    assert spacing_pairs(spec, 3) is spacing_pairs(LatticeSpec(), 3)


def test_example1_density() -> None:
    """Example 1 at L = 5: the band keeps only a few percent of the |P|^2 pairs (the hint's ~3%)."""
    spec = LatticeSpec()
    frac = [spacing_pairs(spec, d).nnz / spec.n_paths**2 for d in (2, 3, 4)]
    assert all(0.0 < f < 0.1 for f in frac)


# --------------------------------------------------------------------------- problems


def test_lattice_problem_assembly(ref) -> None:
    case = ref.random_case(4, 3, 3, controls=(-1, 0, 1), band=(0.0, 4.0))
    problem = lattice_problem(case.spec, case.window, np.asarray(case.positions))
    assert problem.n_vehicles == 3 and problem.metric == "lateral"
    assert (problem.min_separation, problem.max_separation) == (0.0, 4.0)
    for n, link in enumerate(problem.links):
        assert link is spacing_pairs(case.spec, case.positions[n + 1] - case.positions[n])
    for v, x in enumerate(case.positions):
        np.testing.assert_array_equal(problem.vehicles[v].returns, path_returns(case.spec, case.window, x))


def test_lattice_problem_needs_exactly_l_rows() -> None:
    spec = LatticeSpec((-1, 0, 1), 2, 0, 3)
    with pytest.raises(ProblemError, match="rows"):
        lattice_problem(spec, FieldWindow(0, np.zeros((3, 5))), np.array([1, 2]))


def test_lattice_team_return(ref) -> None:
    case = ref.random_case(8, 2, 3, controls=(-1, 0, 1))
    paths = ref.index_paths(case, (4, 13))
    assert lattice_team_return(case.window, paths) == ref.plan_value(case, paths)
    assert lattice_team_return(case.window, np.array([[case.x_min - 1] * 3])) == -np.inf


@pytest.mark.parametrize(
    ("positions", "match"),
    [
        (np.array([2, 1]), "strictly increasing"),
        (np.array([1, 4]), "spacing 3 between vehicles 0 and 1"),
        (np.array([0, 1, 2, 5]), "spacing 3 between vehicles 2 and 3"),
        (np.array([3, 5]), r"vehicle 1 at 5 is outside the field \[0, 5\)"),
        (np.array([0.5, 1.5]), "integers"),
        (np.zeros((0,), dtype=int), "non-empty"),
    ],
)
def test_check_positions_messages(positions: np.ndarray, match: str) -> None:
    spec = LatticeSpec((-1, 0, 1), 1, 0, 3)
    with pytest.raises(ProblemError, match=match):
        check_positions(spec, FieldWindow(0, np.zeros((1, 5))), positions)


def test_check_positions_accepts_a_list_and_returns_int64() -> None:
    spec = LatticeSpec((-1, 0, 1), 1, 0, 3)
    got = check_positions(spec, FieldWindow(0, np.zeros((1, 5))), np.array([1, 3], dtype=np.int32))
    assert got.dtype == np.int64 and got.tolist() == [1, 3]


def test_spec_properties() -> None:
    spec = LatticeSpec((0, 1, 3), 4, 0, 7)
    assert spec.n_paths == 81 and spec.reach == 12
    LatticeSpec((-1, 0, 1), 1, 0.5, 2.5)  # spacing 1 and 2 fit: valid
    with pytest.raises(ProblemError):
        LatticeSpec((-1, 0, 1), 1, 0.5, 1.0)
