"""Algorithms 4.1 (best myopic paths) and 4.3 (best constrained paths) against enumeration.

For every endpoint the DP must return the best of all ``|U|^L`` paths ending there
(inside the field, and for 4.3 feasible with the neighbour's path at every step
including step 0), the smallest canonical index among ties, and that path's positions.
"""

from __future__ import annotations

import numpy as np
import pytest
from _scale import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from planners.myopic import BestPaths, best_choice, best_constrained_paths, best_myopic_paths

pytestmark = pytest.mark.unit


def _path_of(ref, case, v: int, idx: int) -> tuple[int, ...]:  # noqa: ANN001
    return dict(ref.enumerate_paths(case.spec, case.positions[v]))[idx]


def check_myopic(ref, case) -> None:  # noqa: ANN001
    for v in range(len(case.positions)):
        got = best_myopic_paths(case.spec, case.window, case.positions[v])
        assert got.values.shape[0] == 1
        expected = ref.ref_best_to_endpoints(case, v)
        _check_row(ref, case, v, got, 0, expected)
        # best_choice: the best path overall, smallest index among ties.
        col = int(best_choice(got)[0])
        if not expected:
            assert col == -1
        else:
            top = max(val for val, _ in expected.values())
            assert got.values[0, col] == top
            assert got.index[0, col] == min(idx for val, idx in expected.values() if val == top)


def _check_row(ref, case, v: int, got: BestPaths, row: int, expected: dict[int, tuple[float, int]]) -> None:  # noqa: ANN001
    endpoints = [int(e) for e in got.endpoints]
    assert endpoints == sorted(endpoints)
    assert set(expected) <= set(endpoints), "an enumerated endpoint is missing from the DP grid"
    for col, e in enumerate(endpoints):
        if e not in expected:
            assert got.values[row, col] == -np.inf, f"endpoint {e} should have no path for {case!r}"
            assert got.index[row, col] == -1
            continue
        val, idx = expected[e]
        assert got.values[row, col] == val, f"endpoint {e}: {got.values[row, col]} != {val} for {case!r}"
        assert got.index[row, col] == idx, f"endpoint {e}: index {got.index[row, col]} != {idx} for {case!r}"
        assert tuple(int(x) for x in got.paths[row, col]) == _path_of(ref, case, v, idx)


@pytest.mark.parametrize("seed", range(60))
def test_best_myopic_paths_equal_enumeration(ref, seed: int) -> None:
    check_myopic(ref, ref.random_case(seed, 1, 1 + seed % 5))


@settings(max_examples=examples(60), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lookahead=st.integers(1, 5))
def test_best_myopic_paths_equal_enumeration_hypothesis(ref, seed: int, lookahead: int) -> None:
    check_myopic(ref, ref.random_case(seed, 1, lookahead))


@pytest.mark.parametrize("seed", range(20))
def test_best_myopic_paths_unrounded_returns(ref, seed: int) -> None:
    check_myopic(ref, ref.random_case(seed, 1, 1 + seed % 5, quantised=False))


def check_constrained(ref, case, rng: np.random.Generator) -> None:  # noqa: ANN001
    """Vehicle 1 constrained by paths of vehicle 0 (side "left") and vice versa ("right")."""
    spec = case.spec
    for v, nb, side in ((1, 0, "left"), (0, 1, "right")):
        nb_paths = ref.enumerate_paths(spec, case.positions[nb])
        picks = rng.choice(len(nb_paths), size=min(6, len(nb_paths)), replace=False)
        batch = np.array([nb_paths[int(k)][1] for k in picks], dtype=np.int64)
        got = best_constrained_paths(spec, case.window, case.positions[v], case.positions[nb], batch, side)
        assert got.values.shape[0] == batch.shape[0]
        for row in range(batch.shape[0]):
            expected = ref.ref_best_to_endpoints(case, v, (case.positions[nb], tuple(int(x) for x in batch[row]), side))
            _check_row(ref, case, v, got, row, expected)
        cols = best_choice(got)
        for row in range(batch.shape[0]):
            if cols[row] < 0:
                assert (got.values[row] == -np.inf).all()
            else:
                assert got.values[row, cols[row]] == got.values[row].max()


@pytest.mark.parametrize("seed", range(60))
def test_best_constrained_paths_equal_enumeration(ref, seed: int) -> None:
    case = ref.random_case(seed, 2, 1 + seed % 4)
    check_constrained(ref, case, np.random.default_rng(seed))


@settings(max_examples=examples(50), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lookahead=st.integers(1, 4))
def test_best_constrained_paths_equal_enumeration_hypothesis(ref, seed: int, lookahead: int) -> None:
    check_constrained(ref, ref.random_case(seed, 2, lookahead), np.random.default_rng(seed))


@pytest.mark.parametrize("seed", range(20))
def test_best_constrained_paths_unrounded_returns(ref, seed: int) -> None:
    case = ref.random_case(seed, 2, 1 + seed % 4, quantised=False)
    check_constrained(ref, case, np.random.default_rng(seed))


def test_constrained_by_a_neighbour_out_of_band(ref) -> None:
    """The current spacing (step 0) counts: a neighbour already too far leaves no path."""
    case = ref.random_case(1, 2, 3, controls=(-1, 0, 1), band=(0.0, 3.0), margin=4)
    spec = case.spec
    x = case.positions[1]
    nb_start = x - 3  # spacing 3 is outside (0, 3) ...
    nb_path = np.array([[x - 1, x - 1, x - 1]])  # ... although the path itself would be fine
    got = best_constrained_paths(spec, case.window, x, nb_start, nb_path, "left")
    assert (got.values == -np.inf).all() and (got.index == -1).all()
    assert best_choice(got).tolist() == [-1]
    got = best_constrained_paths(spec, case.window, x, x - 1, nb_path, "left")
    assert (got.values > -np.inf).any()


def test_one_dimensional_neighbour_path_is_a_batch_of_one(ref) -> None:
    case = ref.random_case(2, 2, 3, controls=(-1, 0, 1), band=(0.0, 3.0), margin=3)
    x0, x1 = case.positions
    path = np.array([x0, x0, x0])
    a = best_constrained_paths(case.spec, case.window, x1, x0, path, "left")
    b = best_constrained_paths(case.spec, case.window, x1, x0, path[None, :], "left")
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.index, b.index)


def test_dp_grid_is_the_reachable_window(ref) -> None:
    """Under A1 the grid spans ``[x + L min U, x + L max U]`` (and the start): O(L |U|) cells."""
    for controls in ((-2, -1, 0, 1, 2), (0, 1, 3), (1, 2)):
        case = ref.random_case(3, 1, 4, controls=controls)
        got = best_myopic_paths(case.spec, case.window, case.positions[0])
        x, L = case.positions[0], case.spec.lookahead
        lo, hi = x + min(0, L * min(controls)), x + max(0, L * max(controls))
        assert got.endpoints.tolist() == list(range(lo, hi + 1))


def test_many_controls_back_pointers() -> None:
    from planners import FieldWindow, LatticeSpec, ProblemError, plan_lattice

    controls = tuple(range(-70, 70))
    try:
        spec = LatticeSpec(controls, 1, 0, 3)
    except ProblemError:
        return  # rejecting such a control set is a fix too
    rows = np.zeros((1, 200))
    rows[0, 165] = 5.0  # from x = 100 the best move is +65, control index 135
    window = FieldWindow(0, rows)
    best = best_myopic_paths(spec, window, 100)
    col = int(best_choice(best)[0])
    assert best.index[0, col] == 135 and best.paths[0, col].tolist() == [165]
    for alg in ("best-leader", "best-paths"):
        assert plan_lattice(spec, window, np.array([100]), alg).team_return == 5.0
