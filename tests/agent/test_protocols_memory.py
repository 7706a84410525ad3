"""The decentralised protocols against the centralised planners, on the in-memory network.

Fault-free, every protocol must reproduce the centralised receding-horizon run exactly,
stage by stage, with the documented number of radio messages per stage.
"""

from __future__ import annotations

import numpy as np
import pytest
from _scale import examples

from coordinator.mission.memory_team import run_lattice_memory_mission
from planners import FieldWindow, LatticeSpec, plan_lattice_with_fallback

pytestmark = pytest.mark.memory

MESSAGES_PER_LINK = {"optimal": 2, "best-paths": 2, "best-leader": 4}
PLANNING_KINDS = {"chain_forward", "chain_backward", "leader_sweep", "leader_sums", "restart"}


def implied_acks(algorithm: str, n: int, final: bool) -> int:
    """Reliable messages of a fault-free stage, per link, acknowledged by the answer and not
    by an Ack. Everywhere the beacon that answers a link's opening beacon. In the chain rounds
    also: the forward answers that answer, the backward the forward, and the next stage's
    opening beacon the backward (except after the final stage: no beacon follows it). In best
    leader the sums answer both sweeps, the opener's sweep the answer to its beacon (except on
    the link left of the middle of an even chain: there the answer is acked at once), and on a
    link off the chain's middle the sums relayed once their sender decided also answer the
    sums it decided with."""
    if algorithm == "best-leader":
        return (n - 1) * 4 - (n % 2 == 0) + sum(2 * (v + 1) < n - 1 or 2 * v > n - 1 for v in range(n - 1))
    return (n - 1) * (3 + (0 if final else 1))


def random_mission(seed: int):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    L = int(rng.integers(1, 6))
    stages = int(rng.integers(2, 5))
    controls = (-2, -1, 0, 1, 2) if rng.random() < 0.8 else (-1, 0, 1)
    spec = LatticeSpec(controls=controls, lookahead=L, min_separation=1, max_separation=int(rng.integers(3, 7)))
    width = n * spec.max_separation + int(rng.integers(0, 8))
    field = np.round(rng.normal(size=(stages + L + 1, width)) * 64) / 64
    gaps = rng.integers(spec.min_separation + 1, spec.max_separation, size=n - 1)
    x0 = int(rng.integers(0, max(1, width - int(gaps.sum()))))
    pos = np.concatenate([[x0], x0 + np.cumsum(gaps)]).astype(np.int64)
    return spec, field, pos, stages


def centralised(spec, field, pos, algorithm, stages):
    traj = [pos.copy()]
    for k in range(stages):
        window = FieldWindow(0, field[k + 1 : k + 1 + spec.lookahead])
        traj.append(plan_lattice_with_fallback(spec, window, traj[-1], algorithm).paths[:, 0])
    return np.stack(traj)


@pytest.mark.parametrize("algorithm", ["optimal", "best-paths", "best-leader"])
@pytest.mark.parametrize("block", range(4))
def test_decentralised_equals_centralised(algorithm: str, block: int) -> None:
    fallbacks = 0
    for seed in range(block * 55, block * 55 + examples(55)):  # 220 scenarios per protocol
        spec, field, pos, stages = random_mission(seed)
        result = run_lattice_memory_mission(
            spec=spec, field=field, x_min=0, positions=pos, algorithm=algorithm,
            stages=stages, comm_range=spec.max_separation,
        )
        expected = centralised(spec, field, pos, algorithm, stages)
        assert np.array_equal(result.trajectory, expected), f"seed {seed}"
        assert not any(any(r.contingency.values()) for r in result.records), f"seed {seed}"
        n = pos.shape[0]
        fell_back = sum(a["counters"].get("fallback", 0) for a in result.agents)
        fallbacks += fell_back
        per_stage = result.netsim["per_stage"]
        totals = result.netsim["totals"]
        assert totals["dropped_range"] == totals["dropped_fault"] == 0
        if not fell_back:
            for k in range(stages):
                kinds = result.netsim["kinds"]["per_stage"][str(k)]
                planning = sum(v for kind, v in kinds.items() if kind in PLANNING_KINDS)
                assert planning == MESSAGES_PER_LINK[algorithm] * (n - 1), f"seed {seed} stage {k}"
                # Link sensing: one beacon each way per link (the opening one and its
                # answer). After committing, each agent tells its left neighbour its next
                # contingency: inside ChainBackward for the chain rounds; for best leader
                # inside the leftward LeaderSums if it committed before relaying them, else
                # in a ContingencyUpdate (counted over the mission below).
                updates = kinds.get("contingency_update", 0)
                assert kinds["beacon"] == 2 * (n - 1)
                # Best leader: agents left of the middle carry it in their sums.
                assert updates == (sum(2 * v >= n - 1 for v in range(1, n)) if algorithm == "best-leader" else 0)
                # Every reliable message is acknowledged exactly once, by an Ack or by the
                # answer (see implied_acks).
                implied = implied_acks(algorithm, n, final=k == stages - 1)
                assert kinds.get("ack", 0) == planning + kinds["beacon"] + updates - implied, f"seed {seed} stage {k}"
                assert sum(a["counters"].get("implied_ack", 0) for a in result.agents) >= implied
                assert per_stage[str(k)]["delivered"] == per_stage[str(k)]["sent"]
                assert per_stage[str(k)]["sent"] == 2 * (planning + kinds["beacon"] + updates) - implied
            if algorithm == "best-leader":
                told = sum(result.netsim["kinds"]["per_stage"][str(k)].get("contingency_update", 0)
                           for k in range(stages))
                told += sum(a["counters"].get("contingency_in_leader_sums", 0) for a in result.agents)
                assert told == (n - 1) * stages, f"seed {seed}"
        # After the final stage nobody probes a stage that will not come.
        assert set(result.netsim["kinds"]["per_stage"]) == {str(k) for k in range(stages)}, f"seed {seed}"
    if algorithm == "optimal":
        assert fallbacks == 0


@pytest.mark.parametrize("algorithm", ["optimal", "best-paths", "best-leader"])
def test_links_are_probed_while_the_previous_stage_ends(algorithm: str) -> None:
    """Beacons of stage k+1 go out on committing k, so from stage 1 on a stage takes only
    its planning hops: StageStart, 2(N-1) hops along the chain, the commit (one hop each in
    virtual time). Stage 0 has nothing to probe early with and pays the beacon round trip."""
    latency = 1e-3  # of each leg: a hop (sender, router, recipient) takes two
    hop = 2 * latency
    for seed in range(examples(12)):
        spec, field, pos, stages = random_mission(seed)
        n = pos.shape[0]
        if n < 3:
            continue
        result = run_lattice_memory_mission(
            spec=spec, field=field, x_min=0, positions=pos, algorithm=algorithm,
            stages=stages, comm_range=spec.max_separation, latency_s=latency,
        )
        if any(a["counters"].get("fallback", 0) for a in result.agents):
            continue
        lat = [(r.last_commit_at - r.started_at) / hop for r in result.records]
        assert lat[0] == pytest.approx(2 * (n - 1) + 4), f"seed {seed}: {lat}"
        assert lat[1:] == pytest.approx([2 * (n - 1) + 2] * (stages - 1)), f"seed {seed}: {lat}"


@pytest.mark.parametrize("algorithm", ["optimal", "best-paths", "best-leader"])
def test_a_fault_free_mission_wakes_no_timer(algorithm: str) -> None:
    """Retransmissions, probe times and deadlines are armed for what may go wrong; when nothing
    does, every message is acknowledged and every link decided first, so the one timer each
    runner keeps (at the protocol's next_wake) never fires, and none is left armed."""
    for seed in range(examples(20)):
        spec, field, pos, stages = random_mission(seed)
        result = run_lattice_memory_mission(
            spec=spec, field=field, x_min=0, positions=pos, algorithm=algorithm,
            stages=stages, comm_range=spec.max_separation,
        )
        assert np.array_equal(result.trajectory, centralised(spec, field, pos, algorithm, stages)), f"seed {seed}"
        assert sum(a["counters"].get("tick", 0) for a in result.agents) == 0, f"seed {seed}"


@pytest.mark.parametrize("algorithm", ["optimal", "best-paths", "best-leader"])
def test_uneven_delivery_changes_neither_plans_nor_message_counts(algorithm: str) -> None:
    """Real processes receive a StageStart at different times, so an agent's first planning
    message of a stage can reach a neighbour that has not started it yet. Such a message is
    held, and the answer that acknowledges it (a chain backward) still does: plans, and the
    radio messages of every stage, equal those of even delivery."""
    latency = 1e-3
    held = 0
    for seed in range(examples(40)):
        spec, field, pos, stages = random_mission(seed)
        kw = dict(spec=spec, field=field, x_min=0, positions=pos, algorithm=algorithm, stages=stages,
                  comm_range=spec.max_separation, latency_s=latency, seed=seed,
                  budget_s=100.0)  # retransmissions (every 1 s) never happen
        even = run_lattice_memory_mission(**kw)
        uneven = run_lattice_memory_mission(**kw, jitter_s=8 * latency)
        assert np.array_equal(uneven.trajectory, even.trajectory), f"seed {seed}"
        assert np.array_equal(uneven.trajectory, centralised(spec, field, pos, algorithm, stages)), f"seed {seed}"
        assert not any(any(r.contingency.values()) for r in uneven.records), f"seed {seed}"
        for k in range(stages):
            got, want = (r.netsim["kinds"]["per_stage"][str(k)] for r in (uneven, even))
            if k < stages - 1:
                assert got == want, f"seed {seed} stage {k}"
                assert uneven.netsim["per_stage"][str(k)] == even.netsim["per_stage"][str(k)]
            else:
                # The end of the mission can overtake what agents send after their commit.
                assert all(got.get(kind, 0) <= n for kind, n in want.items()), f"seed {seed}"
        assert sum(a["counters"].get("retransmit", 0) for a in uneven.agents) == 0
        held += sum(a["counters"].get("held_future", 0) for a in uneven.agents) - \
            sum(a["counters"].get("held_future", 0) for a in even.agents)
    assert held > 0, "jitter never made a message arrive before its stage: raise it"


@pytest.mark.parametrize("algorithm", ["optimal", "best-paths", "best-leader"])
def test_an_answer_slower_than_the_retransmission_interval_is_acked_in_time(algorithm: str) -> None:
    """Where an answer acknowledges a message (see implied_acks), it may be a whole round trip
    to the segment's end away: here 2 ms hops against a 10 ms retransmission interval (1 % of
    a 1 s budget), so a long chain's first forward waits about 28 ms for its backward. Its Ack
    then goes after half the interval instead, so nothing is retransmitted; every deferred
    Ack is one more than the fault-free count, and the plans stay the centralised ones."""
    deferred = 0
    for seed in range(examples(30)):
        spec, field, pos, stages = random_mission(seed)
        n = pos.shape[0]
        result = run_lattice_memory_mission(
            spec=spec, field=field, x_min=0, positions=pos, algorithm=algorithm, stages=stages,
            comm_range=spec.max_separation, latency_s=1e-3, budget_s=1.0,
        )
        assert np.array_equal(result.trajectory, centralised(spec, field, pos, algorithm, stages)), f"seed {seed}"
        assert sum(a["counters"].get("retransmit", 0) for a in result.agents) == 0, f"seed {seed}"
        if any(a["counters"].get("fallback", 0) for a in result.agents):
            continue
        late = sum(a["counters"].get("deferred_ack", 0) for a in result.agents)
        deferred += late
        acks = sum(result.netsim["kinds"]["per_stage"][str(k)].get("ack", 0) for k in range(stages))
        kinds = result.netsim["kinds"]["totals"]
        expected = sum(kinds.get(kind, 0) for kind in ("beacon", "contingency_update", *PLANNING_KINDS)) \
            - sum(implied_acks(algorithm, n, final=k == stages - 1) for k in range(stages))
        assert acks == expected + late, f"seed {seed}"
    assert deferred > 0, "no answer was slower than half the interval: lengthen the hops"


def test_fallback_round_matches_centralised_fallback() -> None:
    """Where a heuristic finds nothing feasible, the team falls back to the exact optimum.

    Small fields whose edges trap waves of best leader / sets of optimal best path.
    """
    found = 0
    for seed in range(600):
        rng = np.random.default_rng(seed)
        n, L = int(rng.integers(2, 4)), int(rng.integers(1, 4))
        spec = LatticeSpec(lookahead=L, min_separation=1, max_separation=int(rng.integers(3, 6)))
        width = int(rng.integers(6, 16))
        field = np.round(rng.normal(size=(L + 2, width)) * 8) / 8
        gaps = rng.integers(spec.min_separation + 1, spec.max_separation, size=n - 1)
        x0 = int(rng.integers(0, max(1, width - int(gaps.sum()))))
        pos = np.concatenate([[x0], x0 + np.cumsum(gaps)]).astype(np.int64)
        if pos[-1] >= width:
            continue
        for algorithm in ("best-leader", "best-paths"):
            window = FieldWindow(0, field[1 : 1 + L])
            plan = plan_lattice_with_fallback(spec, window, pos, algorithm)
            if plan.fallback != "optimal":
                continue
            found += 1
            result = run_lattice_memory_mission(
                spec=spec, field=field, x_min=0, positions=pos, algorithm=algorithm, stages=1,
                comm_range=spec.max_separation,
            )
            assert np.array_equal(result.trajectory[1], plan.paths[:, 0]), f"seed {seed} {algorithm}"
            assert sum(a["counters"].get("fallback", 0) for a in result.agents) == n
            assert not any(result.records[0].contingency.values())
    assert found >= 3, "too few fallback cases found: widen the search"


def test_run_twice_is_identical() -> None:
    spec, field, pos, stages = random_mission(3)
    a = run_lattice_memory_mission(spec=spec, field=field, x_min=0, positions=pos, algorithm="best-leader",
                                   stages=stages, comm_range=spec.max_separation)
    b = run_lattice_memory_mission(spec=spec, field=field, x_min=0, positions=pos, algorithm="best-leader",
                                   stages=stages, comm_range=spec.max_separation)
    assert np.array_equal(a.trajectory, b.trajectory)
    assert a.netsim == b.netsim
    assert a.elapsed_s == b.elapsed_s


def test_short_radio_range_drops_are_counted_and_mission_finishes() -> None:
    spec = LatticeSpec(lookahead=3, min_separation=1, max_separation=5)
    rng = np.random.default_rng(5)
    field = np.round(rng.normal(size=(12, 40)) * 64) / 64
    pos = np.array([5, 9, 13, 17])
    result = run_lattice_memory_mission(spec=spec, field=field, x_min=0, positions=pos, algorithm="optimal",
                                        stages=6, comm_range=3.0)
    assert result.trajectory.shape == (7, 4)
    assert result.netsim["totals"]["dropped_range"] > 0
    # Every agent either decided or flew its contingency each stage; spacing stays in the band.
    gaps = np.diff(result.trajectory, axis=1)
    assert ((gaps > spec.min_separation) & (gaps < spec.max_separation)).all()
