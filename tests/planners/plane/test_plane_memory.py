"""The plane world's memory estimates against what planning it really allocates (tracemalloc).

Small seeded worlds only, each planned in well under a second. The estimate takes every
candidate path as long as the graph allows, so it may be a few times the measured peak.
"""

from __future__ import annotations

import gc
import tracemalloc

import pytest

from coordinator.central.plane import plane_problem, simulate_plane
from planners.memory import PLAN_OVERHEAD, problem_plan_bytes
from planners.plane.candidates import team_candidates
from planners.plane.memory import plane_agent_bytes, plane_plan_bytes
from planners.plane.world import random_world

pytestmark = pytest.mark.unit

WORLDS = [
    dict(n_vehicles=3, k=5, samples=21, n_threats=6, n_targets=40),
    dict(n_vehicles=2, k=8, samples=51, n_threats=4, n_targets=400),
]


def _peak_of(run) -> int:  # noqa: ANN001
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        run()
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("kw", WORLDS)
def test_planning_a_world_stays_within_its_estimate(kw: dict) -> None:
    world = random_world(3, **kw)
    simulate_plane(world, "optimal")  # first calls set up the interpreter's own things
    measured = _peak_of(lambda: simulate_plane(world, "optimal"))
    assert measured <= plane_plan_bytes(world, "optimal") <= 5 * measured + PLAN_OVERHEAD


def test_the_brute_force_is_estimated_on_the_built_problem() -> None:
    """Its partial plans depend on which pairs are feasible: the built problem counts them exactly."""
    world = random_world(3, n_vehicles=4, k=12, samples=31, n_threats=6, n_targets=10)
    problem = plane_problem(world, team_candidates(world))
    measured = _peak_of(lambda: simulate_plane(world, "brute-force", candidates=team_candidates(world)))
    assert plane_plan_bytes(world, "brute-force") + problem_plan_bytes(problem, "brute-force") >= measured


def test_the_estimates_grow_with_what_the_arrays_grow_with() -> None:
    base = random_world(3)
    assert plane_plan_bytes(random_world(3, n_targets=4000), "optimal") > 20 * plane_plan_bytes(base, "optimal")
    assert plane_plan_bytes(random_world(3, k=10_000), "optimal") > 4 << 30  # k x k pairs a link
    assert plane_agent_bytes(random_world(3, samples=20_000)) > 10 * plane_agent_bytes(base)
