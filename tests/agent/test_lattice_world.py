"""The agent's lattice world: its memo of starting sets (prepared ahead of a stage)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.sensor import LatticeSensor
from agent.world import LatticeWorld
from planners import LatticeSpec
from planners.lattice import lattice_candidates
from planners.myopic import best_myopic_paths

pytestmark = pytest.mark.unit


def _world(seed: int, stages: int = 30) -> tuple[LatticeWorld, LatticeSensor]:
    rng = np.random.default_rng(seed)
    spec = LatticeSpec(lookahead=int(rng.integers(1, 5)), min_separation=1, max_separation=4)
    field = np.round(rng.normal(size=(stages + spec.lookahead + 1, 24)) * 16) / 16
    sensor = LatticeSensor(field, 0, spec)
    return LatticeWorld(spec, sensor), sensor


@pytest.mark.parametrize("seed", range(6))
def test_memoised_sets_equal_fresh_ones_and_only_the_latest_stage_is_kept(seed: int) -> None:
    world, sensor = _world(seed)
    spec = world.spec
    rng = np.random.default_rng(100 + seed)
    for stage in range(20):
        x = int(rng.integers(6, 18))
        pos = np.array([float(x)])
        algorithm = ("optimal", "best-leader", "best-paths")[stage % 3]
        world.prepare(stage, pos, algorithm)
        got_c, got_m = world.candidates(stage, pos), world.myopic(stage, pos)
        want_c = lattice_candidates(spec, sensor.window(stage, x), x)
        want_m = best_myopic_paths(spec, sensor.window(stage, x), x)
        np.testing.assert_array_equal(got_c.samples, want_c.samples)
        np.testing.assert_array_equal(got_c.returns, want_c.returns)
        np.testing.assert_array_equal(got_m.values, want_m.values)
        np.testing.assert_array_equal(got_m.paths[got_m.values > -np.inf], want_m.paths[want_m.values > -np.inf])
        # Asked again: the same objects, not recomputed.
        assert world.candidates(stage, pos) is got_c and world.myopic(stage, pos) is got_m
        # A neighbour's fixed path is not known ahead: never memoised.
        extra = [(np.full(spec.lookahead, x + 2.0), "right")]
        assert world.myopic(stage, pos, extra=extra) is not world.myopic(stage, pos, extra=extra)
        assert {k[1] for k in world._memo} == {stage}  # bounded over a long mission


def test_prepare_fills_what_the_next_round_starts_from() -> None:
    world, _ = _world(7)
    pos = np.array([12.0])
    world.prepare(3, pos, "optimal")
    assert set(world._memo) == {("candidates", 3, 12)}
    world.prepare(4, pos, "best-leader")
    assert set(world._memo) == {("myopic", 4, 12)}


def test_memo_stays_bounded_without_prepare() -> None:
    """An agent that never prepares (best paths off the chain's head) may still ask for its
    sets (as a segment's head, or in the optimal fallback): nothing accumulates."""
    world, _ = _world(8)
    for stage in range(25):
        world.candidates(stage, np.array([10.0 + stage % 3]))
        world.myopic(stage, np.array([11.0]))
    assert {k[1] for k in world._memo} == {24} and len(world._memo) == 2
