"""Algorithm 6.1 (optimal best path), and the first inequality of Lemma 6.2, which is false.

The lattice DP version, the generic candidate-set version on the full enumeration and
an independent reference (steps 2b-2c read literally) must agree: value, choices and the
size of every reduced set ``C^(n)``.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from _scale import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import CandidateSet, FieldWindow, InfeasibleError, LatticeSpec, explicit_problem, lattice_problem
from planners.best_leader import best_leader, best_leader_lattice
from planners.best_paths import optimal_best_path, optimal_best_path_lattice, reduced_step
from planners.chain_dp import chain_dp

pytestmark = pytest.mark.unit


def check_best_paths(ref, case) -> None:  # noqa: ANN001
    pos = np.asarray(case.positions)
    expected = ref.ref_best_paths(case)
    problem = lattice_problem(case.spec, case.window, pos)
    if expected.choices is None:
        with pytest.raises(InfeasibleError):
            optimal_best_path_lattice(case.spec, case.window, pos)
        with pytest.raises(InfeasibleError):
            optimal_best_path(problem)
        return
    lat = optimal_best_path_lattice(case.spec, case.window, pos)
    gen = optimal_best_path(problem)
    for name, got in (("lattice", lat), ("generic", gen)):
        assert (got.value, got.choices) == (expected.value, expected.choices), f"{name} for {case!r}"
        assert got.set_sizes == expected.sizes, f"{name}: |C^(n)| {got.set_sizes} != {expected.sizes}"
    paths = ref.index_paths(case, lat.choices)
    assert not ref.plan_problems(case, paths)
    assert ref.plan_value(case, paths) == lat.value
    assert lat.value <= chain_dp(problem).value
    # One kept path per endpoint: never more than the reachable endpoints.
    n_end = len({sum(p) for p in itertools.product(case.spec.controls, repeat=case.spec.lookahead)})
    assert all(s <= n_end for s in lat.set_sizes)


@pytest.mark.parametrize("seed", range(120))
def test_best_paths_equal_reference(ref, seed: int) -> None:
    check_best_paths(ref, ref.random_case(3000 + seed, 1 + seed % 4, 1 + (seed // 4) % 3))


@settings(max_examples=examples(80), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), lookahead=st.integers(1, 3))
def test_best_paths_equal_reference_hypothesis(ref, seed: int, n: int, lookahead: int) -> None:
    check_best_paths(ref, ref.random_case(seed, n, lookahead))


@pytest.mark.parametrize("seed", range(40))
def test_unrounded_returns(ref, seed: int) -> None:
    """Unrounded returns: the shared accumulation order keeps every version bit-identical."""
    check_best_paths(ref, ref.random_case(4000 + seed, 1 + seed % 4, 1 + (seed // 4) % 3, quantised=False))


@pytest.mark.parametrize("seed", range(8))
def test_best_paths_lattice_equals_generic_larger(ref, seed: int) -> None:
    """N up to 7, L = 4 (|P| = 625): the DP-based and the candidate-set versions agree."""
    case = ref.random_case(seed, 7 - seed % 3, 4, controls=(-2, -1, 0, 1, 2), band=(1.0, 5.0))
    pos = np.asarray(case.positions)
    problem = lattice_problem(case.spec, case.window, pos)
    try:
        lat = optimal_best_path_lattice(case.spec, case.window, pos)
    except InfeasibleError:
        with pytest.raises(InfeasibleError):
            optimal_best_path(problem)
        return
    gen = optimal_best_path(problem)
    assert (lat.value, lat.choices, lat.set_sizes) == (gen.value, gen.choices, gen.set_sizes)


# --------------------------------------------------------------------------- Lemma 6.2

# Lemma 6.2 claims J_best-leader <= J_best-paths <= J_optimal. The second inequality holds
# (6.1 returns a feasible plan, tested above); the first does not. Smallest counterexample
# found by random search (no ties between any two path values, so it does not depend on
# the tie rule):
#
#   U = {-1, 0, 1}, L = 2, band (0, 3) (spacing 1 or 2), field x = 0..2, team at (0, 2),
#   row 1 = [1, 3, -1], row 2 = [1, 7, -5].
#
# Vehicle A (at 0): paths (0,0)=2, (0,1)=8, (1,0)=4, (1,1)=10, (1,2)=-2. 6.1's C^(1) keeps
# A's best path to each endpoint: (1,0), (1,1), (1,2) -- all pass through x = 1 at step 1,
# so vehicle B (at 2) must stay at x = 2 at step 1 (worth -1). Best: A (1,0) + B (2,1) =
# 4 + 6 = 10.
# Best leader with B leading: B takes its best path (1,1) = 10 and A, constrained by it,
# takes (0,0) = 2: 12, the optimum. A's (0,0) is a *constrained* best path that is not A's
# best path to its endpoint, and 6.1's per-endpoint reduction of C^(1) discards it.
L62_SPEC = LatticeSpec((-1, 0, 1), 2, 0, 3)
L62_ROWS = np.array([[1.0, 3.0, -1.0], [1.0, 7.0, -5.0]])
L62_POS = np.array([0, 2])


def test_lemma_6_2_counterexample(ref) -> None:
    window = FieldWindow(0, L62_ROWS)
    bl = best_leader_lattice(L62_SPEC, window, L62_POS)
    bp = optimal_best_path_lattice(L62_SPEC, window, L62_POS)
    opt = chain_dp(lattice_problem(L62_SPEC, window, L62_POS))
    assert bl.value > bp.value  # the violation of J_best-leader <= J_best-paths
    assert (bl.value, bp.value, opt.value) == (12.0, 10.0, 12.0)
    assert bl.leader == 1 and bl.wave_values == (4.0, 12.0)
    case = ref.Case(L62_SPEC, 0, L62_ROWS, (0, 2))
    np.testing.assert_array_equal(ref.index_paths(case, bl.choices), [[0, 0], [1, 1]])
    np.testing.assert_array_equal(ref.index_paths(case, bp.choices), [[1, 0], [2, 1]])
    assert bp.set_sizes == (3, 2)
    # The generic versions and the independent references agree.
    problem = lattice_problem(L62_SPEC, window, L62_POS)
    assert best_leader(problem).value == ref.ref_best_leader(case).value == 12.0
    assert optimal_best_path(problem).value == ref.ref_best_paths(case).value == 10.0
    # No two paths of a vehicle tie: the counterexample does not rest on the tie rule.
    for vehicle in problem.vehicles:
        values = vehicle.returns
        finite = values[values > -np.inf]
        assert len(set(finite.tolist())) == finite.shape[0]


def test_lemma_6_2_is_violated_often(ref) -> None:
    """Not a one-off: on seeded random stages (N = 2..4, L = 2..3) several violate it."""
    violations = 0
    for seed in range(120):
        case = ref.random_case(9000 + seed, 2 + seed % 3, 2 + seed % 2, controls=(-2, -1, 0, 1, 2))
        pos = np.asarray(case.positions)
        try:
            bl = best_leader_lattice(case.spec, case.window, pos).value
            bp = optimal_best_path_lattice(case.spec, case.window, pos).value
        except InfeasibleError:
            continue
        violations += bl > bp
    assert violations >= 3


# --------------------------------------------------------------------------- units


def test_reduced_step_keeps_the_first_best_predecessor() -> None:
    mu_prev = np.array([1.0, 2.0, 2.0])
    constrained = np.array(
        [
            [5.0, -np.inf, 0.0, -np.inf],
            [4.0, -np.inf, -1.0, -np.inf],
            [4.0, 1.0, -2.0, -np.inf],
        ]
    )
    keep, mu, arg = reduced_step(mu_prev, constrained)
    assert keep.tolist() == [0, 1, 2]  # endpoint 3 has no feasible path: dropped
    assert mu.tolist() == [6.0, 3.0, 1.0]
    assert arg.tolist() == [0, 2, 0]  # ties at endpoint 0 (6 = 1 + 5 = 2 + 4): the first row


def test_reduced_step_without_predecessors() -> None:
    keep, mu, arg = reduced_step(np.zeros(0), np.zeros((0, 3)))
    assert keep.shape == mu.shape == arg.shape == (0,)


def test_single_endpoint_label_degenerates_to_leader_one(ref) -> None:
    """Every candidate ends at the same label (Example 2's goal): 6.1 is the leader-1 wave of 5.1."""
    for seed in range(30):
        data, lo, hi = ref.random_explicit_sets(seed, 3, "lateral")
        sets = [CandidateSet(s, r, np.zeros_like(e)) for s, r, e in data]
        problem = explicit_problem(sets, lo, hi)
        try:
            wave0 = best_leader(problem).wave_values[0]
        except InfeasibleError:
            wave0 = -np.inf
        try:
            bp = optimal_best_path(problem).value
        except InfeasibleError:
            bp = -np.inf
        assert bp == wave0


@pytest.mark.parametrize("metric", ["lateral", "euclidean"])
@pytest.mark.parametrize("seed", range(25))
def test_explicit_best_paths_feasible_and_bounded(ref, seed: int, metric: str) -> None:
    data, lo, hi = ref.random_explicit_sets(100 + seed, 2 + seed % 2, metric)
    problem = explicit_problem([CandidateSet(*d) for d in data], lo, hi, metric)  # type: ignore[arg-type]
    opt = ref.explicit_optimum(data, lo, hi, metric)
    try:
        got = optimal_best_path(problem)
    except InfeasibleError:
        return
    assert opt.choices is not None and got.value <= opt.value
    total = 0.0
    for d, c in zip(data, got.choices, strict=True):
        total += float(d[1][c])
    assert total == got.value
    for v in range(len(data) - 1):
        assert ref.explicit_pair_ok(data[v][0][got.choices[v]], data[v + 1][0][got.choices[v + 1]], lo, hi, metric)
