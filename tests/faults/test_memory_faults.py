"""Random lattice missions under random fault schedules on the in-memory network.

Thousands of stages (N = 2..8, L = 1..4, every protocol) through
:func:`coordinator.memory_mission.run_lattice_memory_mission`, checked from the outside:

* always: no exception, every UAV moves by a control, every stage ends by its deadline
  (the agents commit within the budget, the coordinator closes it within 1.5 budgets), and
  only crashed agents miss a commit;
* in the safe class (stage-aligned link down, one-way too, partitions, crashes and restarts
  at stage boundaries, radio range below the band's top): zero separation violations,
  recomputed from the trajectory, and both ends of every link agree on it;
* outside it (random loss, bursts, delay, duplication, reordering, time-windowed link
  faults): violations are counted and printed at the end of the run, not asserted;
* accounting: what the report says the radio dropped, delayed and duplicated equals what
  the link model did (every verdict recorded by a :class:`RecordingLinkModel`) and what the
  agents' handlers actually received, per stage and kind.
"""

from __future__ import annotations

from collections import Counter, defaultdict, deque

import numpy as np
import pytest
from _faults_common import (
    MEASURED,
    STAGES_FLOWN,
    TALLY,
    Case,
    bad_steps,
    band_violations,
    crashed_at,
    explain_stage,
    late_stages,
    lattice_case,
    lossy_schedule,
    random_field,
    run_dropping,
    run_instrumented,
    safe_schedule,
    verdict_counts,
    write_faults,
    write_scenario,
)
from _scale import examples
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

from coordinator.mission import Flight, MemoryTeam, run_lattice_memory_mission
from coordinator.mission.analysis import segments
from netsim.faults import FaultSchedule, fault_from_dict
from netsim.messages import ContingencyUpdate
from planners import LatticeSpec

pytestmark = pytest.mark.memory

BUDGET_S = 1.0
MIN_TOTAL_STAGES = examples(5000)

PROPERTY = settings(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow,
                                                                             HealthCheck.data_too_large])


def _fly(case: Case) -> Flight:
    note(case.repro())
    return run_lattice_memory_mission(**case.kwargs(), budget_s=BUDGET_S)


def _always(case: Case, r: Flight) -> None:
    """What must hold under every schedule."""
    assert r.trajectory.shape == (case.stages + 1, case.n)
    assert len(r.records) == case.stages
    assert not bad_steps(r.trajectory, case.spec), f"a UAV moved by a non-control: {bad_steps(r.trajectory, case.spec)}"
    late = late_stages(r.records, BUDGET_S)
    assert not late, f"stages past their deadline (stage, duration, last commit): {late}"
    for rec in r.records:
        # Agents always commit by their own deadline; only a dead process can miss one.
        assert set(rec.missing) <= crashed_at(case.faults, rec.stage), (rec.stage, rec.missing)
    for a in r.agents:
        bad = {k: v for k, v in a["counters"].items() if k.startswith("inconsistent")}
        assert not bad and not a["rejected"], a


def _tally(name: str, case: Case, r: Flight, violations: list) -> None:
    t = TALLY.setdefault(name, Counter())
    t["missions"] += 1
    t["stages"] += case.stages
    t["vehicle_stages"] += case.stages * case.n
    t["violations"] += len(violations)
    t["disagreeing_links"] += sum(len(s["disagreeing_links"]) for s in segments(r.records, case.n))
    t["contingency"] += sum(sum(rec.contingency.values()) for rec in r.records)
    STAGES_FLOWN[name] += case.stages


# --------------------------------------------------------------------------- safe class


@settings(PROPERTY, max_examples=examples(480))
@given(lattice_case(faults=safe_schedule, short_range=True))
def test_safe_class_never_leaves_the_band(case: Case) -> None:
    r = _fly(case)
    _always(case, r)
    viol = band_violations(r.trajectory, case.spec)
    _tally("safe class", case, r, viol)
    if viol:
        k, a, gap = viol[0]
        pytest.fail(f"violation at stage {k}, UAVs {a}-{a + 1}, spacing {gap}: "
                    f"{explain_stage(r.records[k], [a, a + 1])}")
    for s in segments(r.records, case.n):
        assert not s["disagreeing_links"], f"stage {s['stage']}: ends disagree on {s['disagreeing_links']}"
    for f in case.faults:
        # A restarted agent is back (commits again) within two stages of its window's end.
        u = f.get("until_stage")
        if f["kind"] == "crash" and u is not None and u + 1 < case.stages:
            still_down = crashed_at(case.faults, u + 1)
            if f["agent"] not in still_down:
                assert f["agent"] not in r.records[u + 1].missing


# --------------------------------------------------------------------------- lost reports

def _reports(stage: int, kind: str, sender: int, recipient: int) -> bool:
    """Every ContingencyUpdate: a report of what its sender flies next that no commit waits for."""
    return kind == ContingencyUpdate.KIND


def test_a_lost_report_then_a_crash_keeps_the_band() -> None:
    """Best leader, N = 2: in stage 1 UAV 1 commits a plan, its report of what it flies next is
    lost, and it crashes before stage 2. UAV 0 last heard UAV 1's contingency before that plan:
    rolled on, it is not what UAV 1's autopilot flies, so UAV 0 flies its own contingency."""
    spec = LatticeSpec(lookahead=3, min_separation=1, max_separation=5)
    case = Case(spec, random_field(0, (8, 12)), np.array([4, 7]), 3, "best-leader", 5.0,
                [{"kind": "crash", "agent": 1, "from_stage": 2}], seed=0, field_seed=0)
    r, dropped = run_dropping(case, lambda stage, kind, sender, recipient: stage == 1 and _reports(
        stage, kind, sender, recipient))
    assert dropped == {(1, ContingencyUpdate.KIND, 1, 0): 1}, dropped
    assert not band_violations(r.trajectory, spec), r.trajectory.tolist()
    assert r.records[2].contingency == {0: True, 1: True}


def _crash_case(seed: int, algorithm: str) -> Case:
    """N = 2..4, L = 2..3, 3..6 stages, one UAV down for two stages from stage 1 or later (so a
    stage with its links up comes before)."""
    rng = np.random.default_rng([seed, 7])
    n = int(rng.integers(2, 5))
    spec = LatticeSpec(lookahead=int(rng.integers(2, 4)), min_separation=1, max_separation=5)
    pos = 4 + np.concatenate([[0], np.cumsum(rng.integers(2, 5, size=n - 1))])
    stages = int(rng.integers(3, 7))
    start = int(rng.integers(1, stages - 1))
    crash = {"kind": "crash", "agent": int(rng.integers(0, n)), "from_stage": start, "until_stage": start + 2}
    field = random_field(seed, (stages + spec.lookahead + 1, int(pos[-1]) + 6))
    return Case(spec, field, pos, stages, algorithm, 5.0, [crash], seed=seed, field_seed=seed)


@pytest.mark.parametrize("algorithm", ["optimal", "best-leader", "best-paths"])
def test_crashes_keep_the_band_with_every_report_lost(algorithm: str) -> None:
    """Crashes at stage boundaries with every ContingencyUpdate lost: a UAV whose right
    neighbour's report after a stage with their link up is missing never plans against an
    older one."""
    for seed in range(examples(16)):
        case = _crash_case(seed, algorithm)
        r, _ = run_dropping(case, _reports, budget_s=BUDGET_S)
        STAGES_FLOWN["lost reports"] += case.stages
        viol = band_violations(r.trajectory, case.spec)
        if viol:
            k, a, gap = viol[0]
            pytest.fail(f"seed {seed}: violation at stage {k}, UAVs {a}-{a + 1}, spacing {gap}: "
                        f"{explain_stage(r.records[k], [a, a + 1])}; replay: {case.repro()}")


# --------------------------------------------------------------------------- lossy: measured


@settings(PROPERTY, max_examples=examples(200))
@given(lattice_case(faults=lossy_schedule))
def test_lossy_schedules_are_measured(case: Case) -> None:
    r = _fly(case)
    _always(case, r)
    viol = band_violations(r.trajectory, case.spec)
    _tally("lossy schedules", case, r, viol)
    if viol:
        k, a, gap = viol[0]
        seen = f"{len(viol)} violations, first at stage {k}, UAVs {a}-{a + 1}, spacing {gap}: " \
               f"{explain_stage(r.records[k], [a, a + 1])}"
        note(seen)
        MEASURED.append(("lossy schedules", case.repro(), seen))


@settings(PROPERTY, max_examples=examples(40))
@given(lattice_case(stages=(8, 16)), st.floats(0.05, 0.5))
def test_uniform_random_loss_is_measured(case: Case, p: float) -> None:
    """Global loss only, the benchmark's setting at smaller scale."""
    case.faults = [{"kind": "loss", "p": p}]
    r = _fly(case)
    _always(case, r)
    _tally("uniform loss 5..50%", case, r, band_violations(r.trajectory, case.spec))


# --------------------------------------------------------------------------- accounting


def _any_schedule(n: int, stages: int, spec: LatticeSpec) -> st.SearchStrategy:
    return st.one_of(safe_schedule(n, stages, spec), lossy_schedule(n, stages, spec))


@settings(PROPERTY, max_examples=examples(50))
@given(lattice_case(faults=_any_schedule, stages=(3, 10), short_range=True))
def test_counts_equal_what_the_link_model_and_the_agents_saw(case: Case) -> None:
    note(case.repro())
    inst = run_instrumented(case, budget_s=BUDGET_S)
    ref = run_lattice_memory_mission(**case.kwargs(), budget_s=BUDGET_S)
    STAGES_FLOWN["accounting"] += case.stages
    # The instrumented wiring is the real mission's: same flight, same statistics.
    assert np.array_equal(inst.trajectory, ref.trajectory)
    assert inst.netsim == ref.netsim
    stats = ref.netsim

    # 1. The link model routed exactly what the agents sent, in order on every link and stage
    #    (one hop, FIFO; holding a next-stage message until its positions are known only lets
    #    messages of other links or stages overtake it).
    assert len(inst.verdicts) == len(inst.log.sent)
    queues: dict[tuple[int, int, int], deque] = defaultdict(deque)
    for stage, kind, src, dst in inst.log.sent:
        queues[(stage, src, dst)].append(kind)
    paired = []
    for stage, src, dst, v in inst.verdicts:
        assert queues[(stage, src, dst)], f"routed more than was sent on {src}->{dst} in stage {stage}"
        paired.append((stage, queues[(stage, src, dst)].popleft(), src, dst, v))
    assert not any(queues.values())
    sent_kinds: dict[str, Counter] = {}
    for stage, kind, _src, _dst in inst.log.sent:
        sent_kinds.setdefault(str(stage), Counter())[kind] += 1
    assert {k: dict(v) for k, v in sent_kinds.items()} == stats["kinds"]["per_stage"]

    # 2. The reported counters are the verdicts', per stage and in total.
    per_stage = verdict_counts(inst.verdicts)
    counters = ("sent", "delivered", "dropped_range", "dropped_fault", "dropped_loss", "duplicated", "delayed")
    for stage, c in per_stage.items():
        assert {k: stats["per_stage"][str(stage)][k] for k in counters} == {k: c[k] for k in counters}, stage
    assert set(stats["per_stage"]) == {str(s) for s in per_stage}
    for k in counters:
        assert stats["totals"][k] == sum(c[k] for c in per_stage.values()), k
    # Every drop by a fault is charged to exactly one fault; so is every duplicate.
    effects = stats["faults"]
    assert sum(e["dropped"] for e in effects) == stats["totals"]["dropped_fault"]
    assert sum(e["duplicated"] for e in effects) == stats["totals"]["duplicated"]
    assert sum(e["delayed"] for e in effects) >= stats["totals"]["delayed"]
    if sum(f["kind"] in ("delay", "reorder") for f in case.faults) <= 1:
        assert sum(e["delayed"] for e in effects) == stats["totals"]["delayed"]

    # 3. Every delivered copy reached the recipient's handler, unless the recipient was dead.
    copies: Counter = Counter()
    for stage, kind, src, dst, v in paired:
        copies[(stage, kind, src, dst)] += len(v.delays)
    crashed = {f["agent"] for f in case.faults if f["kind"] == "crash"}
    for key in copies.keys() | inst.log.received.keys():
        if key[3] not in crashed:
            assert inst.log.received[key] == copies[key], key
        else:
            assert inst.log.received[key] <= copies[key], key
    assert sum(copies.values()) - sum(inst.log.received.values()) == inst.undeliverable
    assert sum(copies.values()) == sum(c["copies"] for c in per_stage.values())


@settings(PROPERTY, max_examples=examples(12))
@given(lattice_case(faults=_any_schedule, stages=(3, 8)))
def test_mission_report_counts_what_the_link_model_did(tmp_path_factory: pytest.TempPathFactory,
                                                       case: Case) -> None:
    """``mission --json`` (in memory, from files) reports the verdicts' counts and effects."""
    from coordinator.mission.run import run_mission
    from scenario import load_scenario

    d = tmp_path_factory.mktemp("report")
    toml = write_scenario(d, positions=case.positions.tolist(), spec=case.spec, field=case.field,
                          stages=case.stages, comm_range=case.comm_range)
    faults = write_faults(d / "faults.toml", case.faults)
    report = run_mission(load_scenario(toml), case.algorithm, team=MemoryTeam(algorithm=case.algorithm), faults=faults,
                         seed=case.seed, budget_s=BUDGET_S).to_json()
    inst = run_instrumented(case, budget_s=BUDGET_S)
    STAGES_FLOWN["report"] += case.stages
    assert report["trajectory"] == inst.trajectory.tolist()
    per_stage = verdict_counts(inst.verdicts)
    totals = report["messages"]["totals"]
    for k in ("sent", "delivered", "dropped_range", "dropped_fault"):
        assert totals[k] == sum(c[k] for c in per_stage.values()), k
        assert [row[k] for row in report["messages"]["per_stage"]] == [per_stage.get(s, {}).get(k, 0)
                                                                      for s in range(case.stages)]
    effects = report["faults"]["effects"]
    assert [e["spec"] for e in effects] == [fault_from_dict(f).to_dict() for f in case.faults]
    assert sum(e["dropped"] for e in effects) == totals["dropped_fault"]
    assert sum(e["duplicated"] for e in effects) == sum(c["duplicated"] for c in per_stage.values())
    assert len(report["violations"]) == len(band_violations(inst.trajectory, case.spec))
    started = {(e["fault"]) for e in report["faults"]["applied"] if e["event"] == "start"}
    for i, e in enumerate(effects):
        if e["dropped"] or e["delayed"] or e["duplicated"]:
            assert i in started, f"fault {i} had effects but no start in the applied log"


# --------------------------------------------------------------------------- named cases


def _spec7() -> tuple[LatticeSpec, np.ndarray, np.ndarray]:
    spec = LatticeSpec(lookahead=4, min_separation=1, max_separation=5)
    field = np.round(np.random.default_rng(11).normal(size=(30, 40)) * 64) / 64
    return spec, field, np.array([8, 11, 14, 17, 20, 23, 26])


@pytest.mark.parametrize("algorithm", ["optimal", "best-leader", "best-paths"])
@pytest.mark.parametrize("faults,heads", [
    ([{"kind": "link_down", "a": 2, "b": 3, "from_stage": 3, "until_stage": 7}], {3}),
    ([{"kind": "link_down", "a": 3, "b": 2, "bidirectional": False, "from_stage": 3, "until_stage": 7}], {3}),
    ([{"kind": "partition", "groups": [[0, 1], [2, 3, 4]], "from_stage": 2, "until_stage": 9}], {2, 5}),
])
def test_link_faults_split_the_chain_where_expected(algorithm: str, faults: list[dict], heads: set[int]) -> None:
    """Across each cut link the right vehicle flies its contingency, and the team plans normally after."""
    spec, field, pos = _spec7()
    sched = FaultSchedule(tuple(fault_from_dict(f) for f in faults))
    r = run_lattice_memory_mission(spec=spec, field=field, x_min=0, positions=pos, algorithm=algorithm, stages=12,
                                   comm_range=5, faults=sched, budget_s=BUDGET_S)
    assert not band_violations(r.trajectory, spec)
    f = faults[0]
    window = range(f["from_stage"], f["until_stage"])
    for rec in r.records:
        cut = [a for a in range(6) if rec.links[a][1] == 0]
        if rec.stage in window:
            assert {a + 1 for a in cut} == heads, rec.stage
            assert all(rec.links[a + 1][0] == 0 for a in cut)
        else:
            assert not cut and not any(rec.contingency.values()), rec.stage


@pytest.mark.parametrize("until", [None, 6])
def test_crash_neighbours_plan_around_the_dead_uav(until: int | None) -> None:
    spec, field, pos = _spec7()
    crash = {"kind": "crash", "agent": 3, "from_stage": 2, **({} if until is None else {"until_stage": until})}
    r = run_lattice_memory_mission(spec=spec, field=field, x_min=0, positions=pos, algorithm="best-leader",
                                   stages=10, comm_range=5, faults=FaultSchedule((fault_from_dict(crash),)),
                                   budget_s=BUDGET_S)
    assert not band_violations(r.trajectory, spec)
    for rec in r.records:
        down = 2 <= rec.stage and (until is None or rec.stage < until)
        assert (rec.missing == [3]) == down, rec.stage
    if until is not None:
        assert "agent 3 restarted" in r.records[until].events
        assert not any(any(rec.contingency.values()) for rec in r.records[until + 1:])


def test_nobody_in_range_flies_straight() -> None:
    spec, field, pos = _spec7()
    r = run_lattice_memory_mission(spec=spec, field=field, x_min=0, positions=pos, algorithm="optimal", stages=6,
                                   comm_range=0.5, budget_s=BUDGET_S)
    assert (r.trajectory == pos).all()
    assert all(all(rec.contingency.values()) for rec in r.records)
    assert r.netsim["totals"]["delivered"] == 0 and r.netsim["totals"]["dropped_range"] > 0


def test_enough_stages_were_flown() -> None:
    """The property tests above flew at least 5,000 stages (when they all ran)."""
    if not {"safe class", "lossy schedules", "accounting"} <= set(STAGES_FLOWN):
        pytest.skip("run the whole module to count the stages")
    total = sum(STAGES_FLOWN.values())
    assert total >= MIN_TOTAL_STAGES, dict(STAGES_FLOWN)
