"""What each command's planning needs in memory, checked before it plans (``--max-memory``).

The estimates are those of :mod:`planners.memory` and :mod:`planners.plane.memory`; this
module says which a command runs and where. ``plan``: one plan. ``simulate``: a
receding-horizon run on the lattice, the one planning step of the plane. A mission: the
coordinator's own planning (the centralised reference run, and for spawned agents the pair
sets it shares with them as files), plus, on this machine, every agent's: one process each,
or all in the coordinator's process for the in-memory runtime. Parts started by hand
(``--no-spawn``) check their own.
"""

from __future__ import annotations

from agent.memory import LATTICE_REDUCE, PLANE_REDUCE, agent_need, lattice_team, plane_team
from planners import ChainProblem
from planners.memory import lattice_plan_bytes, lattice_run_bytes, pair_files_bytes, problem_plan_bytes
from planners.plane.memory import plane_plan_bytes
from scenario import Scenario
from scenario.memory import MemoryNeed, format_size
from scenario.problems import LatticeProblem, Problem
from scenario.world import LatticeTeam, PlaneTeam, TeamWorld, team_world

__all__ = ["PROCESS_BYTES", "plan_need", "candidates_need", "simulate_need", "team_need", "mission_need"]

#: A spawned part's own interpreter, numpy and Zenoh (the netsim, each agent).
PROCESS_BYTES = 32 << 20

_HEURISTICS = ("best-leader", "best-paths")


def plan_need(problem: Problem, algorithm: str) -> MemoryNeed:
    """``coopsearch plan``: one plan of a problem file."""
    if isinstance(problem, LatticeProblem):
        spec, n = problem.spec, int(problem.positions.shape[0])
        return MemoryNeed(lattice_plan_bytes(spec, algorithm, problem.positions.tolist()),
                          f"{algorithm} for {lattice_team(spec, n)}", LATTICE_REDUCE)
    return candidates_need(problem.problem, algorithm)


def candidates_need(chain: ChainProblem, algorithm: str) -> MemoryNeed:
    """One plan over explicit candidate sets (a problem file's, or the plane's once built)."""
    largest = max(v.size for v in chain.vehicles)
    return MemoryNeed(problem_plan_bytes(chain, algorithm),
                      f"{algorithm} over {chain.n_vehicles} candidate sets of up to {largest} candidates",
                      "the candidate sets or the number of vehicles")


def _lattice_run(team: LatticeTeam, algorithm: str, stages: int, *, every_spacing: bool = False) -> int:
    return lattice_run_bytes(team.spec, algorithm, team.n_vehicles, stages=stages,
                             field_width=None if every_spacing else team.lattice_field.width)


def _falls_back(algorithm: str) -> str:
    return f"{algorithm} (and the optimum it falls back to)" if algorithm in _HEURISTICS else algorithm


def team_need(team: TeamWorld, algorithm: str, stages: int) -> MemoryNeed:
    """``coopsearch simulate`` of ``team``'s scenario: ``stages`` lattice stages, or the plane's step.

    The plane's brute force is checked once more when the candidates are built (its partial
    plans depend on which pairs are feasible): :func:`candidates_need`.
    """
    if isinstance(team, LatticeTeam):
        return MemoryNeed(_lattice_run(team, algorithm, stages),
                          f"{_falls_back(algorithm)} for {lattice_team(team.spec, team.n_vehicles)}", LATTICE_REDUCE)
    assert isinstance(team, PlaneTeam)
    return MemoryNeed(plane_plan_bytes(team.plane, algorithm), f"{_falls_back(algorithm)} for {plane_team(team)}",
                      PLANE_REDUCE)


def simulate_need(scenario: Scenario, algorithm: str, stages: int | None = None) -> MemoryNeed:
    """:func:`team_need` of a loaded scenario (``stages``: the scenario's unless given)."""
    team = team_world(scenario)
    return team_need(team, algorithm, team.stages if stages is None else stages)


def mission_need(scenario: Scenario, algorithm: str, *, spawn: bool = True, in_process: bool = False,
                 stages: int | None = None) -> MemoryNeed:
    """A mission on this machine: the coordinator's planning and, when it starts the parts
    (``spawn``), the netsim's and every agent's, as processes or containers, or all in this
    process (``in_process``, the in-memory runtime); see the module docstring."""
    team = team_world(scenario)
    n_stages = team.stages if stages is None else stages
    local = spawn and not in_process
    if isinstance(team, LatticeTeam):
        # Spawned agents read every spacing's pair set from files the coordinator writes first.
        own = _lattice_run(team, algorithm, n_stages, every_spacing=local)
        if local:
            own += pair_files_bytes(team.spec)
        reduce = LATTICE_REDUCE
        what = f"a mission of {_falls_back(algorithm)} for {lattice_team(team.spec, team.n_vehicles)}"
    else:
        assert isinstance(team, PlaneTeam)
        own = plane_plan_bytes(team.plane, algorithm)
        reduce = PLANE_REDUCE
        what = f"a mission of {_falls_back(algorithm)} for {plane_team(team)}"
    if not spawn:
        return MemoryNeed(own, f"the coordinator of {what}", reduce)
    # The pair files the agents map are counted once, with the coordinator's share.
    each = agent_need(team, 0, pairs="shared").bytes + (0 if in_process else PROCESS_BYTES)
    netsim = 0 if in_process else PROCESS_BYTES
    total = own + team.n_vehicles * each + netsim
    return MemoryNeed(total, what, reduce,
                      f"the coordinator {format_size(own)}, each of the {team.n_vehicles} agents {format_size(each)}")
