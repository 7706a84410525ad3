"""Algorithm 5.1 (best leader): the lattice DP version, the generic candidate-set version and
an independent reference on the enumeration must agree (value, leader, every wave, choices).
"""

from __future__ import annotations

import numpy as np
import pytest
from _scale import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import CandidateSet, InfeasibleError, explicit_problem, lattice_problem
from planners.best_leader import best_leader, best_leader_lattice, wave_totals
from planners.chain_dp import chain_dp

pytestmark = pytest.mark.unit


def check_best_leader(ref, case) -> None:  # noqa: ANN001
    pos = np.asarray(case.positions)
    expected = ref.ref_best_leader(case)
    problem = lattice_problem(case.spec, case.window, pos)
    if expected.choices is None:
        with pytest.raises(InfeasibleError):
            best_leader_lattice(case.spec, case.window, pos)
        with pytest.raises(InfeasibleError):
            best_leader(problem)
        return
    lat = best_leader_lattice(case.spec, case.window, pos)
    gen = best_leader(problem)
    for name, got in (("lattice", lat), ("generic", gen)):
        assert got.wave_values == expected.waves, f"{name}: waves {got.wave_values} != {expected.waves} for {case!r}"
        assert (got.leader, got.value, got.choices) == (expected.leader, expected.value, expected.choices), (
            f"{name} for {case!r}"
        )
    paths = ref.index_paths(case, lat.choices)
    assert not ref.plan_problems(case, paths)
    # The wave's value is accumulated from the leader outwards (documented convention),
    # which equals the chain-order team return whenever the sums are exact.
    r = [ref.path_value(case.x_min, case.rows, tuple(int(x) for x in p)) for p in paths]
    m = lat.leader
    right = 0.0
    for v in range(m, len(r)):
        right += r[v]
    left = 0.0
    for v in range(m - 1, -1, -1):
        left += r[v]
    assert left + right == lat.value
    assert ref.plan_value(case, paths) == pytest.approx(lat.value, rel=1e-12, abs=1e-12)
    assert lat.value <= chain_dp(problem).value


@pytest.mark.parametrize("seed", range(120))
def test_best_leader_equals_reference(ref, seed: int) -> None:
    check_best_leader(ref, ref.random_case(2000 + seed, 1 + seed % 4, 1 + (seed // 4) % 3))


@settings(max_examples=examples(80), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), lookahead=st.integers(1, 3))
def test_best_leader_equals_reference_hypothesis(ref, seed: int, n: int, lookahead: int) -> None:
    check_best_leader(ref, ref.random_case(seed, n, lookahead))


@pytest.mark.parametrize("seed", range(40))
def test_unrounded_returns(ref, seed: int) -> None:
    """Unrounded returns: the shared accumulation order keeps every version bit-identical."""
    check_best_leader(ref, ref.random_case(4000 + seed, 1 + seed % 4, 1 + (seed // 4) % 3, quantised=False))


@pytest.mark.parametrize("seed", range(8))
def test_best_leader_lattice_equals_generic_larger(ref, seed: int) -> None:
    """N up to 7, L = 4 (|P| = 625): the DP-based and the candidate-set versions agree."""
    case = ref.random_case(seed, 7 - seed % 3, 4, controls=(-2, -1, 0, 1, 2), band=(1.0, 5.0))
    pos = np.asarray(case.positions)
    try:
        lat = best_leader_lattice(case.spec, case.window, pos)
    except InfeasibleError:
        with pytest.raises(InfeasibleError):
            best_leader(lattice_problem(case.spec, case.window, pos))
        return
    gen = best_leader(lattice_problem(case.spec, case.window, pos))
    assert (lat.leader, lat.value, lat.choices, lat.wave_values) == (gen.leader, gen.value, gen.choices, gen.wave_values)


def test_single_vehicle_leads_itself(ref) -> None:
    case = ref.random_case(4, 1, 3, controls=(-1, 0, 1))
    got = best_leader_lattice(case.spec, case.window, np.asarray(case.positions))
    best = ref.ref_best_to_endpoints(case, 0)
    top = max(v for v, _ in best.values())
    assert got.leader == 0 and got.value == top
    assert got.choices == (min(i for v, i in best.values() if v == top),)


def test_selfish_leaders_miss_the_optimum() -> None:
    """Section 5's remark on Example 2: a leader's selfish choice pushes its follower away.

    Two vehicles one apart (band (0, 2) forces spacing 1), L = 1, U = {-1, 0, 1}, returns
    [0, 3, -4, 5] at x = 0..3. Vehicle 1 leading takes x = 1 (3) and drags vehicle 2 onto
    the hazard at x = 2 (-4); vehicle 2 leading takes x = 3 (5) and drags vehicle 1 onto
    it as well. The best wave is worth 1, the optimum (x = 0, 1) is worth 3.
    """
    from planners import FieldWindow, LatticeSpec

    spec = LatticeSpec((-1, 0, 1), 1, 0, 2)
    window = FieldWindow(0, np.array([[0.0, 3.0, -4.0, 5.0]]))
    got = best_leader_lattice(spec, window, np.array([1, 2]))
    assert got.wave_values == (-1.0, 1.0)
    assert got.leader == 1 and got.value == 1.0
    opt = chain_dp(lattice_problem(spec, window, np.array([1, 2])))
    assert opt.value == 3.0


def test_wave_totals_accumulate_from_the_leader_outwards() -> None:
    """``right = R_m + ... + R_N`` then ``left = R_{m-1} + ... + R_1``, worth ``left + right``.

    With ``big = 2**53`` float addition is not associative, so the order is observable.
    """
    big = 2.0**53
    rets = np.array([[1.0, 1.0, big], [big, 1.0, 1.0], [0.0, 0.0, 0.0]])
    alive = np.array([True, True, False])
    got = wave_totals(rets, alive)
    assert got[0] == (1.0 + 1.0) + big == big + 2.0
    # Leader 1: right = 1 + 1 = 2, left = big: big + 2 (chain order would give big).
    assert got[1] == big + 2.0
    assert (big + 1.0) + 1.0 == big
    assert got[2] == -np.inf


def test_dead_wave_and_tie_to_the_smaller_leader() -> None:
    """Explicit sets: leader 0's follower has no feasible candidate; two live waves tie."""
    s = np.array
    v0 = CandidateSet(s([[0.0], [5.0]]), s([1.0, 2.0]), s([0, 1]))
    v1 = CandidateSet(s([[2.0], [3.0]]), s([2.0, 1.0]), s([0, 1]))
    v2 = CandidateSet(s([[4.0]]), s([0.0]), s([0]))
    problem = explicit_problem([v0, v1, v2], 0.0, 3.0)
    got = best_leader(problem)
    # Leader 0 takes candidate 1 (at 5): no candidate of vehicle 1 lies in (5, 8): dead.
    # Leader 1 takes candidate 0 (at 2): vehicle 2 at 4 ok, vehicle 0 needs (-1, 2): cand 0. 1+2+0 = 3.
    # Leader 2 takes its only candidate (at 4): vehicle 1 needs (1, 4): cand 0 (2 > 1); then 0. 3.
    assert got.wave_values == (-np.inf, 3.0, 3.0)
    assert got.leader == 1 and got.choices == (0, 0, 0)


def test_all_waves_dead() -> None:
    s = np.array
    v0 = CandidateSet(s([[0.0]]), s([1.0]), s([0]))
    v1 = CandidateSet(s([[9.0]]), s([1.0]), s([0]))
    with pytest.raises(InfeasibleError):
        best_leader(explicit_problem([v0, v1], 0.0, 3.0))
