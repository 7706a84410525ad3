"""The memory estimates against what the planners really allocate.

Peaks are measured with :mod:`tracemalloc` (numpy reports its buffers to it) from cold caches;
an estimate must be at least the measured peak and at most a little above it, so a wrong
shape in either the planner or the estimate shows. Small cases only: each takes well under a
second.
"""

from __future__ import annotations

import gc
import itertools
import tracemalloc
from collections import OrderedDict
from collections.abc import Callable

import numpy as np
import pytest

from planners import FieldWindow, LatticeSpec, explicit_problem, myopic, plan_candidates, plan_lattice, plan_lattice_with_fallback
from planners import lattice as lattice_module
from planners.candidates import CandidateSet
from planners.counts import joint_plan_count, pair_counts
from planners.memory import (
    PLAN_OVERHEAD,
    lattice_plan_bytes,
    lattice_run_bytes,
    pair_build_bytes,
    pair_set_bytes,
    problem_plan_bytes,
)

pytestmark = pytest.mark.unit

#: How far above the measured peak an estimate may be (beyond the fixed overhead).
SLACK = 1.5


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    """Run every planner once on a tiny problem: first calls set up things of the interpreter's own."""
    spec = LatticeSpec(lookahead=2)
    for algorithm in ("optimal", "optimal-naive", "brute-force", "best-leader", "best-paths"):
        plan_lattice(spec, _window(spec, 20), np.array([0, 3, 6]), algorithm)
        plan_candidates(explicit_problem(_random_sets(3, 4, seed=1), 0.2, 2.0, "euclidean"), algorithm)


def _cold(monkeypatch: pytest.MonkeyPatch) -> None:
    """No enumeration, pair set or shift index cached, none loaded from files."""
    lattice_module._spacing_pairs_cached.cache_clear()
    lattice_module._offsets_cached.cache_clear()
    myopic._shift_index.cache_clear()
    monkeypatch.setattr(lattice_module, "_PRELOADED", OrderedDict())
    monkeypatch.setattr(lattice_module, "_PAIR_DIRS", {})


def _peak(run: Callable[[], object]) -> int:
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        run()
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def _assert_bound(estimate: int, measured: int) -> None:
    assert measured <= estimate <= SLACK * measured + PLAN_OVERHEAD, (estimate, measured)


def _window(spec: LatticeSpec, width: int, seed: int = 0) -> FieldWindow:
    rng = np.random.default_rng(seed)
    return FieldWindow(-8, np.round(rng.random((spec.lookahead, width)) * 64) / 64)


@pytest.mark.parametrize(("controls", "lookahead", "lo", "hi"), [
    ((-2, -1, 0, 1, 2), 4, 1, 5), ((-1, 0, 1), 5, 1.5, 6.5), ((0, 1, 3), 4, 1, 4), ((-2, 0, 1), 3, 0, 9),
])
def test_pair_counts_are_the_pair_sets_sizes(controls: tuple[int, ...], lookahead: int, lo: float, hi: float) -> None:
    spec = LatticeSpec(controls, lookahead, lo, hi)
    for d in lattice_module.band_spacings(spec):
        assert pair_counts(spec, d)[-1] == lattice_module.spacing_pairs(spec, d).nnz
    assert pair_counts(spec, int(hi) + 3)[-1] == 0


@pytest.mark.parametrize(("controls", "lookahead", "lo", "hi", "gaps"), [
    ((-2, -1, 0, 1, 2), 3, 1, 5, [3, 3]), ((-2, -1, 0, 1, 2), 2, 1, 5, [2, 4, 3]), ((-1, 0, 1), 3, 1, 6, [2, 5, 3, 4]),
    ((0, 1, 3), 3, 1, 4, [2, 3]),
])
def test_joint_plans_are_counted_as_enumerated(controls: tuple[int, ...], lookahead: int, lo: float, hi: float,
                                               gaps: list[int]) -> None:
    """Chained through the pair sets: how many feasible joint plans end at each path of the last UAV."""
    spec = LatticeSpec(controls, lookahead, lo, hi)

    def through_pairs(team_gaps: list[int] | tuple[int, ...]) -> float:
        count = np.ones(spec.n_paths)
        for g in team_gaps:
            ps = lattice_module.spacing_pairs(spec, g)
            count = np.bincount(ps.succ, weights=count[ps.pred], minlength=spec.n_paths)
        return float(count.sum())

    assert joint_plan_count(spec, len(gaps) + 1, gaps) == through_pairs(gaps)
    spacings = lattice_module.band_spacings(spec)
    most = max(through_pairs(g) for g in itertools.product(spacings, repeat=len(gaps)))
    assert joint_plan_count(spec, len(gaps) + 1, None) == most


@pytest.mark.parametrize(("lookahead", "spacing", "hi"), [(5, 3, 5), (4, 2, 5), (4, 15, 30)])
def test_building_a_pair_set_stays_within_its_estimate(monkeypatch: pytest.MonkeyPatch, lookahead: int,
                                                       spacing: int, hi: float) -> None:
    _cold(monkeypatch)
    spec = LatticeSpec(lookahead=lookahead, max_separation=hi)
    kept: list[object] = []
    measured = _peak(lambda: kept.append(lattice_module.spacing_pairs(spec, spacing)))
    assert measured <= pair_build_bytes(spec, spacing) <= 1.2 * measured
    ps = kept[0]
    assert pair_set_bytes(spec, spacing) >= ps.indptr.nbytes + ps.pred.nbytes + ps.succ.nbytes  # type: ignore[attr-defined]


@pytest.mark.parametrize(("lookahead", "positions", "algorithm"), [
    (5, [0, 3, 6], "optimal"),
    (5, [0, 2, 4, 6], "optimal"),
    (4, [0, 3, 6], "optimal-naive"),
    (3, [0, 3, 6], "brute-force"),
    (2, [0, 2, 4, 6, 8, 10], "brute-force"),
    (5, [0, 3, 6, 9, 12, 15, 18], "best-leader"),
    (5, [0, 3, 6, 9, 12, 15, 18], "best-paths"),
])
def test_one_plan_stays_within_its_estimate(monkeypatch: pytest.MonkeyPatch, lookahead: int, positions: list[int],
                                            algorithm: str) -> None:
    _cold(monkeypatch)
    spec = LatticeSpec(lookahead=lookahead)
    window = _window(spec, max(positions) + 30)
    measured = _peak(lambda: plan_lattice(spec, window, np.array(positions), algorithm))
    _assert_bound(lattice_plan_bytes(spec, algorithm, positions), measured)


def test_a_receding_horizon_run_stays_within_its_estimate(monkeypatch: pytest.MonkeyPatch) -> None:
    """Stage after stage the team's spacings change and the pair cache fills up."""
    _cold(monkeypatch)
    spec = LatticeSpec(lookahead=4)
    width, stages = 24, 6
    rng = np.random.default_rng(3)
    rows = np.round(rng.random((stages + spec.lookahead + 1, width)) * 64) / 64

    def fly() -> None:
        pos = np.array([2, 5, 7, 10])
        for k in range(stages):
            plan = plan_lattice_with_fallback(spec, FieldWindow(0, rows[k + 1 : k + 1 + spec.lookahead]), pos,
                                              "optimal")
            assert plan.paths is not None
            pos = plan.paths[:, 0]

    measured = _peak(fly)
    assert measured <= lattice_run_bytes(spec, "optimal", 4, field_width=width, stages=stages)


def test_look_ahead_eight_for_three_uavs_needs_tens_of_gigabytes() -> None:
    """5^8 paths a UAV: one optimal plan builds pair sets of half a billion pairs."""
    spec = LatticeSpec(lookahead=8)
    need = lattice_plan_bytes(spec, "optimal", [0, 3, 6])
    assert 40 << 30 < need < 80 << 30
    assert lattice_plan_bytes(spec, "best-leader", [0, 3, 6]) < 100 << 20  # no enumeration of pairs
    assert lattice_run_bytes(spec, "best-leader", 3, field_width=30) > need  # but its fallback is the optimum


def _random_sets(n: int, k: int, seed: int) -> list[CandidateSet]:
    rng = np.random.default_rng(seed)
    sets = []
    for v in range(n):
        samples = np.cumsum(rng.normal(0.0, 0.3, (k, 12, 2)), axis=1) + [1.0 * v, 0.0]
        sets.append(CandidateSet(samples, np.round(rng.random(k) * 64), np.zeros(k, dtype=np.int64)))
    return sets


@pytest.mark.parametrize("algorithm", ["optimal", "optimal-naive", "brute-force", "best-leader", "best-paths"])
def test_a_plan_over_candidate_sets_stays_within_its_estimate(algorithm: str) -> None:
    problem = explicit_problem(_random_sets(4, 40, seed=5), 0.2, 2.0, "euclidean")
    measured = _peak(lambda: plan_candidates(problem, algorithm))
    _assert_bound(problem_plan_bytes(problem, algorithm), measured)
