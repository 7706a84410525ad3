"""The centralised receding-horizon mission."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _coordinator_checks import grid_field, lattice_return, lattice_scenario, path_violation

from coordinator.central.lattice import SIMULATION_KEYS, PlannedStage, simulate
from planners import FieldWindow, InfeasibleError, LatticeSpec, plan_lattice_with_fallback
from scenario import load_scenario
from scenario.errors import ScenarioError

pytestmark = pytest.mark.unit

ALGS = ("optimal", "best-leader", "best-paths")


def _check_result(result, rows: np.ndarray, positions, controls, lo, hi, x_min=0) -> None:
    traj = result.trajectory.tolist()
    assert traj[0] == list(positions)
    for k in range(result.stages):
        why = path_violation(traj[k], [[x] for x in traj[k + 1]], controls, lo, hi, x_min, rows.shape[1])
        assert why is None, f"stage {k}: {why}"
    # team_return = sum over k = 1..S and n of field[k][trajectory[k][n]], recomputed from the raw rows.
    for k in range(1, result.stages + 1):
        assert result.stage_returns[k - 1] == lattice_return([rows[k]], x_min, [[x] for x in traj[k]])
    assert result.team_return == sum(rows[k][x - x_min] for k in range(1, result.stages + 1) for x in traj[k])


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("algorithm", ALGS)
def test_trajectory_feasible_and_return_is_the_sum_along_it(tmp_path: Path, seed: int, algorithm: str) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 5))
    lookahead = int(rng.integers(1, 4))
    stages = 8
    width = 4 * n + 6
    rows = grid_field(rng, stages + lookahead, width)
    positions = [2 + 3 * i for i in range(n)]
    p = lattice_scenario(tmp_path, rows, positions=positions, lookahead=lookahead, stages=stages)
    result = simulate(load_scenario(p), algorithm)
    assert result.stages == stages and result.trajectory.shape == (stages + 1, n)
    _check_result(result, rows, positions, (-2, -1, 0, 1, 2), 1, 5)
    assert result.fallbacks == (None,) * stages
    assert len(result.plan_time_s) == stages and all(t >= 0 for t in result.plan_time_s)


def test_each_stage_executes_the_first_step_of_the_plan_over_the_next_rows(tmp_path: Path) -> None:
    rng = np.random.default_rng(42)
    rows = grid_field(rng, 14, 22)
    p = lattice_scenario(tmp_path, rows, positions=[3, 6, 9, 12], lookahead=3, stages=10, controls=(-1, 0, 1))
    result = simulate(load_scenario(p), "best-leader")
    spec = LatticeSpec((-1, 0, 1), 3, 1, 5)
    for k in range(10):
        window = FieldWindow(0, np.array(rows[k + 1 : k + 4]))
        plan = plan_lattice_with_fallback(spec, window, np.array(result.trajectory[k]), "best-leader")
        assert plan.paths[:, 0].tolist() == result.trajectory[k + 1].tolist()


def test_seeded_simulation_is_reproducible(tmp_path: Path) -> None:
    from _coordinator_checks import write

    p = write(
        tmp_path,
        "r.toml",
        """
        [team]
        positions = [5, 8, 11, 14, 17]
        min_separation = 1
        max_separation = 5
        [lattice]
        lookahead = 3
        [lattice.random]
        seed = 123
        width = 30
        [mission]
        stages = 12
        """,
    )
    outs = []
    for _ in range(2):
        d = simulate(load_scenario(p), "optimal").to_json()
        assert list(d) == list(SIMULATION_KEYS)
        del d["plan_time_s"]
        outs.append(d)
    assert outs[0] == outs[1]


def test_callback_sees_every_stage(tmp_path: Path) -> None:
    rows = grid_field(np.random.default_rng(1), 9, 16)
    p = lattice_scenario(tmp_path, rows, positions=[4, 7], lookahead=2, stages=6)
    seen: list[PlannedStage] = []
    result = simulate(load_scenario(p), "optimal", on_stage=seen.append)
    assert [r.stage for r in seen] == list(range(6)) and all(r.stages == 6 for r in seen)
    assert [list(r.next_positions) for r in seen] == result.trajectory[1:].tolist()
    assert [r.stage_return for r in seen] == list(result.stage_returns)


def test_stages_argument_and_short_field(tmp_path: Path) -> None:
    rows = grid_field(np.random.default_rng(2), 9, 16)
    sc = load_scenario(lattice_scenario(tmp_path, rows, positions=[4, 7], lookahead=2, stages=6))
    assert simulate(sc, "optimal", stages=3).stages == 3
    assert simulate(sc, "optimal", stages=7).stages == 7  # 9 rows >= 7 + 2
    with pytest.raises(ScenarioError, match="mission.stages"):
        simulate(sc, "optimal", stages=8)
    with pytest.raises(ScenarioError, match="algorithm"):
        simulate(sc, "greedy")


def test_no_feasible_plan_names_the_stage(tmp_path: Path) -> None:
    # Only u = +1: the team drifts right. At stage 1 no 2-step plan stays in the field
    # (width 6), but the fallback's 1-step plan does; at stage 2 even one step leaves it.
    p = lattice_scenario(tmp_path, np.zeros((6, 6)), positions=[0, 3], lookahead=2, stages=3, controls=(1,))
    with pytest.raises(InfeasibleError) as info:
        simulate(load_scenario(p), "optimal")
    assert info.value.stage == 2 and str(info.value).startswith("stage 2: ")


def test_fallback_is_recorded_and_the_mission_stays_feasible(tmp_path: Path) -> None:
    # With U = {-2, 2} near the field's edge, best leader's wave dead-ends (the leader's
    # myopic path leaves no feasible path to its follower); the exact optimum takes over.
    rows = np.zeros((7, 6))
    p = lattice_scenario(tmp_path, rows, positions=[1, 3], lo=1, hi=4, controls=(-2, 2), lookahead=3, stages=4)
    result = simulate(load_scenario(p), "best-leader")
    assert result.fallbacks[0] == "optimal" and result.n_fallbacks >= 1
    assert result.to_json()["fallbacks"] == list(result.fallbacks)
    _check_result(result, rows, [1, 3], (-2, 2), 1, 4)
