"""The exact optimum (Algorithms 3.1/3.3): fast chain DP, naive M-matrix reference, brute force.

References: the joint-space enumeration of ``conftest.ref_optimum`` (independent of the
planners), and, for sizes beyond it, the naive reference against the fast DP.
"""

from __future__ import annotations

import numpy as np
import pytest
from _scale import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import InfeasibleError, LatticeSpec, PairSet, PlannerError, lattice_problem
from planners.chain_dp import backtrack, brute_force, chain_dp, chain_dp_naive, first_argmax, forward_step

pytestmark = pytest.mark.unit

IMPLS = {"fast": chain_dp, "naive": chain_dp_naive, "brute": brute_force}


def check_exact(ref, case) -> None:  # noqa: ANN001
    problem = lattice_problem(case.spec, case.window, np.asarray(case.positions))
    expected = ref.ref_optimum(case)
    for name, impl in IMPLS.items():
        if expected.choices is None:
            with pytest.raises(InfeasibleError):
                impl(problem)
            continue
        got = impl(problem)
        assert got.value == expected.value, f"{name}: value {got.value} != {expected.value} for {case!r}"
        assert got.choices == expected.choices, f"{name}: choices {got.choices} != {expected.choices} for {case!r}"
        paths = ref.index_paths(case, got.choices)
        assert not ref.plan_problems(case, paths)
        assert ref.plan_value(case, paths) == got.value


@pytest.mark.parametrize("seed", range(100))
def test_exact_equals_enumeration(ref, seed: int) -> None:
    check_exact(ref, ref.random_case(1000 + seed, 1 + seed % 3, 1 + (seed // 3) % 3))


@settings(max_examples=examples(80), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3), lookahead=st.integers(1, 3))
def test_exact_equals_enumeration_hypothesis(ref, seed: int, n: int, lookahead: int) -> None:
    check_exact(ref, ref.random_case(seed, n, lookahead))


def _fast_vs_naive(ref, case) -> None:  # noqa: ANN001
    problem = lattice_problem(case.spec, case.window, np.asarray(case.positions))
    try:
        fast = chain_dp(problem)
    except InfeasibleError:
        with pytest.raises(InfeasibleError):
            chain_dp_naive(problem)
        return
    naive = chain_dp_naive(problem)
    assert (fast.value, fast.choices) == (naive.value, naive.choices), repr(case)
    paths = ref.index_paths(case, fast.choices)
    assert not ref.plan_problems(case, paths)
    assert ref.plan_value(case, paths) == fast.value


@pytest.mark.parametrize("seed", range(3))
def test_fast_equals_naive_example1(ref, seed: int) -> None:
    """The paper's Example 1 size: N = 7, L = 5, |U| = 5 (|P| = 3125; ~2 s for the naive)."""
    case = ref.random_case(
        seed, 7, 5, controls=(-2, -1, 0, 1, 2), band=(1.0, 5.0), margin=4 + 2 * seed
    )
    _fast_vs_naive(ref, case)


@pytest.mark.parametrize("seed", range(40))
def test_fast_equals_naive_random(ref, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, lookahead = int(rng.integers(1, 7)), int(rng.integers(1, 5))
    controls = ((-2, -1, 0, 1, 2), (-1, 0, 1), (0, 1, 3), (1, -1, 0))[seed % 4]
    _fast_vs_naive(ref, ref.random_case(500 + seed, n, lookahead, controls=controls))


@pytest.mark.parametrize("seed", range(40))
def test_unrounded_returns_follow_the_arithmetic_convention(ref, seed: int) -> None:
    """Unrounded returns (float sums round): every implementation still agrees bit for bit.

    ``fl(x + R)`` is monotone in ``x``, so the DP's value is exactly the best chain-order
    sum; the choices agree too unless a rounding tie occurs (which these draws avoid).
    """
    case = ref.random_case(7000 + seed, 1 + seed % 3, 1 + (seed // 3) % 3, quantised=False)
    problem = lattice_problem(case.spec, case.window, np.asarray(case.positions))
    expected = ref.ref_optimum(case)
    if expected.choices is None:
        return
    got = [impl(problem) for impl in IMPLS.values()]
    assert all((g.value, g.choices) == (expected.value, expected.choices) for g in got), repr(case)


# --------------------------------------------------------------------------- forward step


def _dense_step(mu_prev: np.ndarray, returns: np.ndarray, feasible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steps 2a-2b by loops; ties: larger mu_i, then smaller i."""
    ka, kb = feasible.shape
    mu = np.full(kb, -np.inf)
    arg = np.full(kb, -1)
    for j in range(kb):
        best_i = -1
        for i in range(ka):
            if not feasible[i, j] or mu_prev[i] + returns[j] == -np.inf:
                continue
            m_ij = mu_prev[i] + returns[j]
            if best_i < 0 or m_ij > mu[j] or (m_ij == mu[j] and mu_prev[i] > mu_prev[best_i]):
                best_i, mu[j] = i, m_ij
        arg[j] = best_i
    return mu, arg


@pytest.mark.parametrize("seed", range(40))
def test_forward_step_equals_dense_loops(ref, seed: int) -> None:
    rng = np.random.default_rng(seed)
    ka, kb = int(rng.integers(1, 12)), int(rng.integers(1, 12))
    mu_prev = ref.q64(rng, (ka,), magnitude=2, zero_frac=0.4)
    mu_prev[rng.random(ka) < 0.2] = -np.inf
    returns = ref.q64(rng, (kb,), magnitude=2, zero_frac=0.4)
    returns[rng.random(kb) < 0.2] = -np.inf
    feasible = rng.random((ka, kb)) < float(rng.choice([0.0, 0.3, 0.8]))
    mu, arg = forward_step(mu_prev, returns, PairSet.from_matrix(feasible))
    emu, earg = _dense_step(mu_prev, returns, feasible)
    np.testing.assert_array_equal(mu, emu)
    np.testing.assert_array_equal(arg, earg)


def test_forward_step_tie_when_the_sum_rounds() -> None:
    """``fl(mu_i + R)`` ties although the ``mu_i`` differ: the larger ``mu_i`` wins (both DPs)."""
    from planners import CandidateSet, ChainProblem

    mu_prev = np.array([0.25, 0.5])
    big = 2.0**53
    assert mu_prev[0] + big == mu_prev[1] + big
    mu, arg = forward_step(mu_prev, np.array([big]), PairSet.from_matrix(np.ones((2, 1), dtype=bool)))
    assert arg.tolist() == [1] and mu.tolist() == [mu_prev[1] + big]
    # The naive DP follows the same rule.
    a = CandidateSet(np.array([[0.0], [0.0]]), mu_prev.copy(), np.zeros(2, dtype=np.int64))
    b = CandidateSet(np.array([[2.0]]), np.array([big]), np.zeros(1, dtype=np.int64))
    problem = ChainProblem((a, b), (PairSet.from_matrix(np.ones((2, 1), dtype=bool)),), 1.0, 3.0)
    assert chain_dp_naive(problem).choices == chain_dp(problem).choices == (1, 0)


def test_first_argmax_and_backtrack() -> None:
    assert first_argmax(np.array([0.0, 2.0, 2.0])) == 1
    with pytest.raises(InfeasibleError):
        first_argmax(np.array([-np.inf, -np.inf]))
    value, choices = backtrack(np.array([1.0, 3.0]), [np.array([2, 0]), np.array([1, 0])])
    # Last vehicle takes 1; I^(3)[1] = 0 for vehicle 2; I^(2)[0] = 2 for vehicle 1.
    assert (value, choices) == (3.0, (2, 0, 1))




def _with_empty_set(empty_at: int):  # noqa: ANN202
    from planners import CandidateSet, explicit_problem

    full = CandidateSet(np.zeros((2, 1)), np.zeros(2), np.zeros(2, dtype=np.int64))
    empty = CandidateSet(np.zeros((0, 1)), np.zeros(0), np.zeros(0, dtype=np.int64))
    sets = [full, full]
    sets[empty_at] = empty
    return explicit_problem(sets, 0.0, 3.0)


def test_empty_candidate_set_is_infeasible() -> None:
    with pytest.raises(InfeasibleError):
        brute_force(_with_empty_set(0))
    with pytest.raises(InfeasibleError):
        brute_force(_with_empty_set(1))
    with pytest.raises(InfeasibleError):
        chain_dp(_with_empty_set(0))


@pytest.mark.parametrize(("impl", "empty_at"), [(chain_dp, 1), (chain_dp_naive, 0), (chain_dp_naive, 1)])
def test_empty_candidate_set_is_infeasible_bug(impl, empty_at: int) -> None:  # noqa: ANN001
    with pytest.raises(InfeasibleError):
        impl(_with_empty_set(empty_at))


def test_first_argmax_of_nothing_is_infeasible() -> None:
    with pytest.raises(InfeasibleError):
        first_argmax(np.array([]))


def test_brute_force_limit(ref) -> None:
    case = ref.random_case(0, 3, 3, controls=(-2, -1, 0, 1, 2), band=(0.0, 6.0), margin=6)
    problem = lattice_problem(case.spec, case.window, np.asarray(case.positions))
    with pytest.raises(PlannerError, match="limit"):
        brute_force(problem, limit=10)


def test_single_vehicle_is_its_best_path(ref) -> None:
    case = ref.random_case(7, 1, 3, controls=(-1, 0, 1))
    problem = lattice_problem(case.spec, case.window, np.asarray(case.positions))
    values = problem.vehicles[0].returns
    res = chain_dp(problem)
    assert res.value == values.max() and res.choices == (int(np.argmax(values)),)


def test_chain_dp_is_linear_in_links(ref) -> None:
    """A long chain (N = 40) of a fixed spacing reuses one cached link and matches the naive DP."""
    case = ref.random_case(11, 40, 2, controls=(-1, 0, 1), band=(1.0, 4.0), margin=3)
    problem = lattice_problem(case.spec, case.window, np.asarray(case.positions))
    spacings = np.diff(case.positions)
    for n, d in enumerate(spacings):
        for m in np.flatnonzero(spacings == d):
            assert problem.links[n] is problem.links[m]
    assert chain_dp(problem) == chain_dp_naive(problem)


def test_example1_spec_defaults() -> None:
    spec = LatticeSpec()
    assert spec.controls == (-2, -1, 0, 1, 2) and spec.lookahead == 5 and spec.n_paths == 3125
