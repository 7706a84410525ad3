"""Candidate sets, pair sets, explicit problems (both metrics) and the exact/heuristic planners on them."""

from __future__ import annotations

import numpy as np
import pytest
from _scale import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import (
    CandidateSet,
    ChainProblem,
    InfeasibleError,
    PairSet,
    ProblemError,
    explicit_problem,
    is_feasible,
    team_return,
)
from planners.best_leader import best_leader
from planners.best_paths import optimal_best_path
from planners.candidates import pairs_from_samples, separation_ok
from planners.chain_dp import brute_force, chain_dp, chain_dp_naive

pytestmark = pytest.mark.unit

A = np.array


def _set(samples, returns, endpoints=None) -> CandidateSet:  # noqa: ANN001
    returns = np.asarray(returns, dtype=np.float64)
    if endpoints is None:
        endpoints = np.zeros(returns.shape[0], dtype=np.int64)
    return CandidateSet(np.asarray(samples, dtype=np.float64), returns, np.asarray(endpoints, dtype=np.int64))


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("samples", "returns", "endpoints"),
    [
        (np.zeros((2, 1)), np.zeros(3), np.zeros(3, dtype=np.int64)),  # K disagrees
        (np.zeros(2), np.zeros(2), np.zeros(2, dtype=np.int64)),  # samples 1-D
        (np.zeros((2, 1, 2, 1)), np.zeros(2), np.zeros(2, dtype=np.int64)),  # 4-D
        (np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(2, dtype=np.int64)),  # returns 2-D
        (np.zeros((2, 1)), np.zeros(2), np.zeros(3, dtype=np.int64)),  # endpoints
        (np.zeros((2, 1)), A([0.0, np.nan]), np.zeros(2, dtype=np.int64)),
        (np.zeros((2, 1)), A([0.0, np.inf]), np.zeros(2, dtype=np.int64)),
    ],
)
def test_candidate_set_validation(samples, returns, endpoints) -> None:  # noqa: ANN001
    with pytest.raises(ProblemError, match="candidate set"):
        CandidateSet(samples, returns, endpoints)


def test_candidate_set_allows_minus_inf() -> None:
    assert _set(np.zeros((2, 1)), [0.0, -np.inf]).size == 2


def test_chain_problem_validation() -> None:
    s2, s3 = _set(np.zeros((2, 1)), [0, 0]), _set(np.zeros((3, 1)), [0, 0, 0])
    with pytest.raises(ProblemError, match="at least one vehicle"):
        ChainProblem((), (), 0.0, 1.0)
    with pytest.raises(ProblemError, match="N - 1 links"):
        ChainProblem((s2, s3), (), 0.0, 1.0)
    with pytest.raises(ProblemError, match="does not match"):
        ChainProblem((s2, s3), (PairSet.from_matrix(np.ones((3, 2), dtype=bool)),), 0.0, 1.0)
    with pytest.raises(ProblemError, match="below"):
        explicit_problem([s2, s3], 2.0, 2.0)
    with pytest.raises(ProblemError, match="same shape"):
        explicit_problem([s2, _set(np.zeros((3, 2)), [0, 0, 0])], 0.0, 1.0)


def test_with_returns_keeps_geometry() -> None:
    problem = explicit_problem([_set([[0.0], [1.0]], [1, 2]), _set([[2.0]], [3])], 1.5, 2.5)
    masked = problem.with_returns([A([-np.inf, 2.0]), A([3.0])])
    assert masked.links is problem.links
    assert masked.vehicles[0].samples is problem.vehicles[0].samples
    assert chain_dp(problem).choices == (0, 0)  # 1 + 3 (candidate 1 at 1 is too close to 2)
    with pytest.raises(InfeasibleError):
        chain_dp(masked)


# --------------------------------------------------------------------------- pairs


@pytest.mark.parametrize("seed", range(20))
def test_pair_set_constructors_agree(seed: int) -> None:
    rng = np.random.default_rng(seed)
    ka, kb = int(rng.integers(1, 9)), int(rng.integers(1, 9))
    dense = rng.random((ka, kb)) < rng.random()
    pred, succ = np.nonzero(dense)
    perm = rng.permutation(pred.shape[0])
    a = PairSet.from_matrix(dense)
    b = PairSet.from_pairs(pred[perm], succ[perm], ka, kb)
    for ps in (a, b):
        assert ps.nnz == int(dense.sum()) and (ps.n_pred, ps.n_succ) == (ka, kb)
        np.testing.assert_array_equal(ps.dense(), dense)
        np.testing.assert_array_equal(ps.indptr, a.indptr)
        np.testing.assert_array_equal(ps.pred, a.pred)
        np.testing.assert_array_equal(dense[ps.pred, ps.succ], True)
        for j in range(kb):
            np.testing.assert_array_equal(ps.predecessors(j), np.flatnonzero(dense[:, j]))
        for i in range(ka):
            np.testing.assert_array_equal(ps.successors(i), np.flatnonzero(dense[i]))


def test_separation_ok_lateral_is_signed_and_strict() -> None:
    a = A([[0.0, 0.0, 0.0]])
    assert separation_ok(a, A([[1.0, 2.0, 2.5]]), 0.5, 3.0, "lateral").tolist() == [True]
    assert separation_ok(a, A([[1.0, 3.0, 2.0]]), 0.5, 3.0, "lateral").tolist() == [False]  # == hi
    assert separation_ok(a, A([[1.0, 0.5, 2.0]]), 0.5, 3.0, "lateral").tolist() == [False]  # == lo
    assert separation_ok(A([[1.0, 1.0, 1.0]]), A([[0.0, 0.0, 0.0]]), 0.5, 3.0, "lateral").tolist() == [False]  # order


def test_separation_ok_euclidean() -> None:
    a = A([[[0.0, 0.0], [0.0, 0.0]]])
    assert separation_ok(a, A([[[3.0, 4.0], [0.0, 1.0]]]), 0.5, 5.5, "euclidean").tolist() == [True]
    assert separation_ok(a, A([[[3.0, 4.0], [0.0, 1.0]]]), 0.5, 5.0, "euclidean").tolist() == [False]  # 5 == hi
    assert separation_ok(a, A([[[-3.0, -4.0], [0.0, -1.0]]]), 0.5, 5.5, "euclidean").tolist() == [True]  # unsigned


def test_unknown_metric() -> None:
    with pytest.raises(ProblemError, match="metric"):
        separation_ok(A([0.0]), A([1.0]), 0, 2, "manhattan")  # type: ignore[arg-type]


@pytest.mark.parametrize("metric", ["lateral", "euclidean"])
@pytest.mark.parametrize("seed", range(15))
def test_pairs_from_samples_equal_independent_check(ref, seed: int, metric: str) -> None:
    data, lo, hi = ref.random_explicit_sets(seed, 2, metric)
    (sa, ra, ea), (sb, rb, eb) = data
    got = pairs_from_samples(CandidateSet(sa, ra, ea), CandidateSet(sb, rb, eb), lo, hi, metric)  # type: ignore[arg-type]
    expected = np.array([[ref.explicit_pair_ok(x, y, lo, hi, metric) for y in sb] for x in sa])
    np.testing.assert_array_equal(got.dense(), expected)


def test_team_return_and_is_feasible(ref) -> None:
    for seed in range(30):
        data, lo, hi = ref.random_explicit_sets(seed, 3, "lateral")
        problem = explicit_problem([CandidateSet(*d) for d in data], lo, hi)
        rng = np.random.default_rng(seed)
        choices = [int(rng.integers(d[1].shape[0])) for d in data]
        expected_ok = all(d[1][c] > -np.inf for d, c in zip(data, choices)) and all(
            ref.explicit_pair_ok(data[v][0][choices[v]], data[v + 1][0][choices[v + 1]], lo, hi, "lateral")
            for v in range(2)
        )
        assert is_feasible(problem, choices) == expected_ok
        assert team_return(problem, choices) == (float(data[0][1][choices[0]]) + data[1][1][choices[1]]) + data[2][1][choices[2]]


def test_team_return_chain_order() -> None:
    big = 2.0**53
    problem = explicit_problem([_set([[0.0]], [big]), _set([[1.0]], [1.0]), _set([[2.0]], [1.0])], 0.5, 1.5)
    assert team_return(problem, [0, 0, 0]) == (big + 1.0) + 1.0 == big


# --------------------------------------------------------------------------- explicit problems


def check_explicit(ref, seed: int, n: int, metric: str) -> None:  # noqa: ANN001
    data, lo, hi = ref.random_explicit_sets(seed, n, metric)
    problem = explicit_problem([CandidateSet(*d) for d in data], lo, hi, metric)  # type: ignore[arg-type]
    opt = ref.explicit_optimum(data, lo, hi, metric)
    if opt.choices is None:
        for impl in (chain_dp, chain_dp_naive, brute_force, best_leader, optimal_best_path):
            with pytest.raises(InfeasibleError):
                impl(problem)
        return
    for impl in (chain_dp, chain_dp_naive, brute_force):
        got = impl(problem)
        assert (got.value, got.choices) == (opt.value, opt.choices), f"{impl.__name__}, seed {seed}"
    for impl in (best_leader, optimal_best_path):
        try:
            got = impl(problem)
        except InfeasibleError:
            continue
        assert got.value <= opt.value
        assert is_feasible(problem, got.choices)
        assert all(
            ref.explicit_pair_ok(data[v][0][got.choices[v]], data[v + 1][0][got.choices[v + 1]], lo, hi, metric)
            for v in range(n - 1)
        )
        assert got.value == team_return(problem, got.choices)


@pytest.mark.parametrize("metric", ["lateral", "euclidean"])
@pytest.mark.parametrize("seed", range(40))
def test_explicit_problems(ref, seed: int, metric: str) -> None:
    check_explicit(ref, seed, 1 + seed % 4, metric)


@settings(max_examples=examples(80), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), metric=st.sampled_from(["lateral", "euclidean"]))
def test_explicit_problems_hypothesis(ref, seed: int, n: int, metric: str) -> None:
    check_explicit(ref, seed, n, metric)
