"""Every algorithm through :mod:`planners.api` against independent references.

Random small lattice stages (N <= 3, L <= 3, several control sets and bands, tight
fields so the edges bind, returns on the 1/64 grid so sums are exact):

* the three exact planners (fast, naive, brute force) return the enumerated optimum,
  value *and* choices under the tie rule;
* every plan of every algorithm is feasible and worth its reported return, both checked
  from the raw positions and field;
* J_best-leader <= J_optimal and J_best-paths <= J_optimal;
* fallback, errors, and plan_candidates.
"""

from __future__ import annotations

import numpy as np
import pytest
from _scale import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import (
    ALGORITHMS,
    FieldWindow,
    InfeasibleError,
    LatticeSpec,
    PlannerError,
    ProblemError,
    explicit_problem,
    lattice_paths,
    plan_candidates,
    plan_lattice,
    plan_lattice_with_fallback,
)
from planners.candidates import CandidateSet

pytestmark = pytest.mark.unit

EXACT = ("optimal", "optimal-naive", "brute-force")
HEURISTIC = ("best-leader", "best-paths")


def check_all_algorithms(ref, case) -> dict[str, float]:  # noqa: ANN001
    """Run every algorithm on ``case`` and check it; returns each plan's team return."""
    opt = ref.ref_optimum(case)
    out: dict[str, float] = {}
    for alg in ALGORITHMS:
        if opt.choices is None:
            with pytest.raises(InfeasibleError):
                plan_lattice(case.spec, case.window, np.asarray(case.positions), alg)
            continue
        try:
            plan = plan_lattice(case.spec, case.window, np.asarray(case.positions), alg)
        except InfeasibleError:
            # Only a heuristic may fail where a joint plan exists.
            assert alg in HEURISTIC, f"{alg} found nothing but the optimum exists: {case!r}"
            continue
        assert plan.algorithm == alg
        ref.assert_plan_ok(case, plan)
        if alg in EXACT:
            assert plan.team_return == opt.value, f"{alg}: {plan.team_return} != {opt.value} for {case!r}"
            assert plan.choices == opt.choices, f"{alg}: tie rule broken for {case!r}"
        else:
            assert plan.team_return <= opt.value, f"{alg} beats the optimum for {case!r}"
        out[alg] = plan.team_return
    return out


@pytest.mark.parametrize("seed", range(300))
def test_every_algorithm_seeded(ref, seed: int) -> None:
    n, lookahead = 1 + seed % 3, 1 + (seed // 3) % 3
    check_all_algorithms(ref, ref.random_case(seed, n, lookahead))


@settings(max_examples=examples(250), deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3), lookahead=st.integers(1, 3))
def test_every_algorithm_hypothesis(ref, seed: int, n: int, lookahead: int) -> None:
    check_all_algorithms(ref, ref.random_case(seed, n, lookahead))


@pytest.mark.parametrize("seed", range(40))
def test_every_algorithm_trapping_controls(ref, seed: int) -> None:
    """Control sets without 0 and tight fields: infeasible stages are common here."""
    controls = [(1, 2), (-1, 1), (2, -1), (-2, 1, 3)][seed % 4]
    check_all_algorithms(ref, ref.random_case(seed, 1 + seed % 3, 1 + (seed // 4) % 3, controls=controls, margin=1))


def test_best_leader_reports_its_leader(ref) -> None:
    for seed in range(30):
        case = ref.random_case(seed, 3, 2)
        expected = ref.ref_best_leader(case)
        if expected.choices is None:
            continue
        plan = plan_lattice(case.spec, case.window, np.asarray(case.positions), "best-leader")
        assert plan.leader == expected.leader
        assert plan.choices == expected.choices


def test_lattice_paths_decodes_canonical_indices(ref) -> None:
    case = ref.random_case(3, 3, 3)
    rng = np.random.default_rng(0)
    choices = tuple(int(c) for c in rng.integers(0, case.spec.n_paths, size=3))
    np.testing.assert_array_equal(
        lattice_paths(case.spec, np.asarray(case.positions), choices), ref.index_paths(case, choices)
    )


# --------------------------------------------------------------------------- fallback

# Found by random search, frozen. U = {-1, 0, 1}, band (0, 3), and three vehicles on a
# field three cells wide: the team fills the field, so flying straight is the only joint
# plan (worth -11). Every vehicle's best path leaves its column at step 1 (a 4 in the
# middle of row 1), so every best-leader wave hits a follower with no room, and every
# path of C^(1) to every endpoint passes through x = 1 at step 1, which leaves vehicles 2
# and 3 no room either: both heuristics find nothing.
TRAP_SPEC = LatticeSpec((-1, 0, 1), 2, 0, 3)
TRAP_ROWS = np.array([[1.0, 4.0, -2.0], [-8.0, -5.0, -1.0]])
TRAP_POS = np.array([0, 1, 2])


@pytest.mark.parametrize("alg", HEURISTIC)
def test_heuristics_find_nothing_but_optimal_does(alg: str) -> None:
    window = FieldWindow(0, TRAP_ROWS)
    with pytest.raises(InfeasibleError):
        plan_lattice(TRAP_SPEC, window, TRAP_POS, alg)
    opt = plan_lattice(TRAP_SPEC, window, TRAP_POS, "optimal")
    assert opt.team_return == -11.0
    np.testing.assert_array_equal(opt.paths, [[0, 0], [1, 1], [2, 2]])
    plan = plan_lattice_with_fallback(TRAP_SPEC, window, TRAP_POS, alg)
    assert plan.algorithm == alg
    assert plan.fallback == "optimal"
    assert plan.team_return == -11.0
    np.testing.assert_array_equal(plan.paths, opt.paths)


def test_fallback_is_a_no_op_when_the_algorithm_succeeds(ref) -> None:
    case = ref.random_case(5, 3, 3, controls=(-2, -1, 0, 1, 2))
    for alg in ALGORITHMS:
        direct = plan_lattice(case.spec, case.window, np.asarray(case.positions), alg)
        fb = plan_lattice_with_fallback(case.spec, case.window, np.asarray(case.positions), alg)
        assert fb.fallback is None
        assert fb.choices == direct.choices


@pytest.mark.parametrize("seed", range(60))
def test_fallback_plan_always_feasible_with_zero_control(ref, seed: int) -> None:
    """With 0 in U the fallback always returns a feasible full-horizon plan."""
    controls = [(-1, 0, 1), (-2, -1, 0, 1, 2), (0, 1, 3)][seed % 3]
    case = ref.random_case(seed, 1 + seed % 3, 1 + (seed // 3) % 3, controls=controls, margin=1)
    opt = ref.ref_optimum(case)
    for alg in HEURISTIC + ("optimal",):
        plan = plan_lattice_with_fallback(case.spec, case.window, np.asarray(case.positions), alg)
        ref.assert_plan_ok(case, plan)
        if plan.fallback is not None:
            assert plan.fallback == "optimal"
            assert (plan.team_return, plan.choices) == (opt.value, opt.choices)


# Field edge: U = {1, 2} (no 0: the team can only drift right), L = 3, the field is
# x = 0..5 and the team is at (2, 4). Vehicle 2 reaches x = 5 after one step and is out
# of the field after two: only a 1-step plan exists.
EDGE_SPEC = LatticeSpec((1, 2), 3, 0, 3)
EDGE_WINDOW_ROWS = np.zeros((3, 6))
EDGE_POS = np.array([2, 4])


@pytest.mark.parametrize("alg", ALGORITHMS)
def test_field_edge_only_a_shorter_horizon(alg: str) -> None:
    window = FieldWindow(0, EDGE_WINDOW_ROWS)
    with pytest.raises(InfeasibleError):
        plan_lattice(EDGE_SPEC, window, EDGE_POS, alg)
    # The 1-step problem is feasible ...
    short = LatticeSpec((1, 2), 1, 0, 3)
    p1 = plan_lattice(short, FieldWindow(0, EDGE_WINDOW_ROWS[:1]), EDGE_POS, "optimal")
    np.testing.assert_array_equal(p1.paths, [[3], [5]])
    # ... and the documented fallback returns it: only the first step is executed.
    plan = plan_lattice_with_fallback(EDGE_SPEC, window, EDGE_POS, alg)
    assert plan.fallback == "optimal over 1 step"
    np.testing.assert_array_equal(plan.paths, [[3], [5]])


def test_field_edge_fallback_returns_an_executable_plan() -> None:
    window = FieldWindow(0, EDGE_WINDOW_ROWS)
    plan = plan_lattice_with_fallback(EDGE_SPEC, window, EDGE_POS, "optimal")
    assert plan.fallback is not None and "1 step" in plan.fallback
    first = plan.paths[:, 0]
    assert list(first) == [3, 5]  # the only feasible first step, inside the field and the band


def test_fallback_trapped_everywhere() -> None:
    """Band (1, 3) forces spacing 2; U = {-1, 1} forces both to move together off a 3-wide field."""
    spec = LatticeSpec((-1, 1), 2, 1, 3)
    with pytest.raises(InfeasibleError, match="even one step"):
        plan_lattice_with_fallback(spec, FieldWindow(0, np.zeros((2, 3))), np.array([0, 2]), "best-paths")


# --------------------------------------------------------------------------- errors


def test_unknown_algorithm() -> None:
    spec = LatticeSpec((-1, 0, 1), 1, 0, 3)
    with pytest.raises(ProblemError, match="algorithm"):
        plan_lattice(spec, FieldWindow(0, np.zeros((1, 5))), np.array([1, 3]), "dijkstra")
    with pytest.raises(ProblemError, match="algorithm"):
        plan_candidates(explicit_problem([_one_candidate()], 0, 1), "dijkstra")


@pytest.mark.parametrize(
    ("positions", "match"),
    [
        ([3, 1], "strictly increasing"),
        ([1, 1], "strictly increasing"),
        ([1, 5], "spacing 4"),  # outside (0, 3)
        ([-1, 1], "outside the field"),
        ([3, 5], "outside the field"),  # field is x = 0..4
        ([], "non-empty"),
        ([[1, 2]], "non-empty"),
        ([1.0, 2.0], "integers"),
    ],
)
def test_bad_positions(positions: list, match: str) -> None:
    spec = LatticeSpec((-1, 0, 1), 2, 0, 3)
    for alg in ALGORITHMS:
        with pytest.raises(ProblemError, match=match):
            plan_lattice(spec, FieldWindow(0, np.zeros((2, 5))), np.array(positions), alg)


def test_wrong_number_of_rows() -> None:
    spec = LatticeSpec((-1, 0, 1), 3, 0, 3)
    for alg in ALGORITHMS:
        with pytest.raises(ProblemError, match="rows"):
            plan_lattice(spec, FieldWindow(0, np.zeros((2, 5))), np.array([1, 3]), alg)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"controls": ()}, "controls"),
        ({"controls": (0, 1, 1)}, "controls"),
        ({"controls": (0, 1.5)}, "controls"),
        ({"controls": (True, 0)}, "controls"),
        ({"lookahead": 0}, "lookahead"),
        ({"lookahead": 2.0}, "lookahead"),
        ({"min_separation": 1, "max_separation": 2}, "max_separation"),  # no integer strictly inside
        ({"min_separation": 3, "max_separation": 1}, "max_separation"),
        ({"min_separation": float("nan")}, "min_separation"),
        ({"max_separation": float("inf")}, "max_separation"),
        ({"max_separation": "5"}, "max_separation"),
    ],
)
def test_bad_spec(kwargs: dict, match: str) -> None:
    with pytest.raises(ProblemError, match=match):
        LatticeSpec(**kwargs)


@pytest.mark.parametrize(
    "rows",
    [np.zeros(5), np.zeros((2, 0)), np.array([[0.0, np.nan]]), np.array([[0.0, np.inf]]), np.array([[-np.inf]])],
)
def test_bad_field(rows: np.ndarray) -> None:
    with pytest.raises(ProblemError, match="field"):
        FieldWindow(0, rows)


@pytest.mark.parametrize("x_min", [0.5, "0"])
def test_bad_field_x_min(x_min: object) -> None:
    spec = LatticeSpec((-1, 0, 1), 1, 0, 3)
    with pytest.raises(ProblemError, match="x_min"):  # at construction or at planning time
        window = FieldWindow(x_min, np.zeros((1, 5)))  # type: ignore[arg-type]
        plan_lattice(spec, window, np.array([1, 2]), "optimal")


def test_infeasible_everywhere_when_controls_lack_zero(ref) -> None:
    """U = {1, 2} and the last vehicle one cell from the right edge of a 2-step window."""
    spec = LatticeSpec((1, 2), 2, 0, 4)
    case = ref.Case(spec, 0, np.ones((2, 6)), (1, 4))
    assert ref.ref_optimum(case).choices is None
    for alg in ALGORITHMS:
        with pytest.raises(InfeasibleError):
            plan_lattice(spec, case.window, np.asarray(case.positions), alg)


def test_errors_form_one_hierarchy() -> None:
    assert issubclass(ProblemError, PlannerError) and issubclass(ProblemError, ValueError)
    assert issubclass(InfeasibleError, PlannerError)


# --------------------------------------------------------------------------- candidates


def _one_candidate() -> CandidateSet:
    return CandidateSet(np.zeros((1, 1)), np.zeros(1), np.zeros(1, dtype=np.int64))


@pytest.mark.parametrize("metric", ["lateral", "euclidean"])
@pytest.mark.parametrize("seed", range(20))
def test_plan_candidates(ref, seed: int, metric: str) -> None:
    data, lo, hi = ref.random_explicit_sets(seed, 1 + seed % 3, metric)
    problem = explicit_problem([CandidateSet(*d) for d in data], lo, hi, metric)  # type: ignore[arg-type]
    opt = ref.explicit_optimum(data, lo, hi, metric)
    for alg in ALGORITHMS:
        if opt.choices is None:
            with pytest.raises(InfeasibleError):
                plan_candidates(problem, alg)
            continue
        try:
            plan = plan_candidates(problem, alg)
        except InfeasibleError:
            assert alg in HEURISTIC
            continue
        assert plan.paths is None and plan.algorithm == alg and plan.elapsed_s >= 0
        total = 0.0
        for d, c in zip(data, plan.choices, strict=True):
            assert d[1][c] > -np.inf
            total += float(d[1][c])
        assert plan.team_return == total
        assert all(
            ref.explicit_pair_ok(data[v][0][plan.choices[v]], data[v + 1][0][plan.choices[v + 1]], lo, hi, metric)
            for v in range(len(data) - 1)
        )
        if alg in EXACT:
            assert (plan.team_return, plan.choices) == (opt.value, opt.choices)
        else:
            assert plan.team_return <= opt.value
