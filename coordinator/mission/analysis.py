"""What a flown mission says about itself: violations, segments, link states, plan differences.

Pure functions over the stage records the coordinator kept and the trajectory flown;
:class:`coordinator.mission.MissionReport` puts them in the report.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from coordinator.mission.stage_clock import StageRecord
from planners import InfeasibleError, LatticeSpec, plan_lattice_with_fallback
from scenario.wording import counted

__all__ = ["LinkState", "violations", "segments", "link_states", "plan_differences", "stage_cause",
           "DeadlineMiss", "deadline_misses", "deadline_warning"]

_DOWN = 0


def stage_cause(rec: StageRecord, agents: list[int]) -> str:
    """Why ``agents`` did what they did in stage ``rec``, in a few words."""
    parts = []
    missing = [n for n in agents if n in rec.missing]
    if missing:
        parts.append("no commit from " + ", ".join(f"UAV {n}" for n in missing) + " (crashed or cut off)")
    cont = [n for n in agents if rec.contingency.get(n) and n not in rec.missing]
    if cont:
        parts.append("contingency flown by " + ", ".join(f"UAV {n}" for n in cont))
    down = sorted({n for n in agents for side in (0, 1) if rec.links.get(n, (-1, -1))[side] == _DOWN})
    if down:
        parts.append("links down at " + ", ".join(f"UAV {n}" for n in down))
    fb = [n for n in agents if rec.attempt.get(n)]
    if fb:
        parts.append("fell back to the exact optimum at " + ", ".join(f"UAV {n}" for n in fb))
    if rec.events:
        parts.append("; ".join(rec.events))
    return "; ".join(parts) or "planned normally"


def violations(trajectory: np.ndarray, spec: LatticeSpec, records: list[StageRecord]) -> list[dict[str, Any]]:
    """Every stage and adjacent pair where ``A_lo < x_{n+1} - x_n < A_hi`` failed.

    ``stage`` is the stage whose step produced the spacing (row ``stage + 1``).
    """
    out = []
    traj = np.asarray(trajectory)
    for k in range(1, traj.shape[0]):
        gaps = np.diff(traj[k])
        for n in np.flatnonzero((gaps <= spec.min_separation) | (gaps >= spec.max_separation)):
            rec = records[k - 1] if k - 1 < len(records) else None
            a, b = int(n), int(n) + 1
            cause = "unknown"
            if rec is not None:
                la, lb = rec.links.get(a, (-1, -1))[1], rec.links.get(b, (-1, -1))[0]
                if la != lb and a not in rec.missing and b not in rec.missing:
                    cause = f"UAVs {a} and {b} disagreed on their link (up at {'UAV ' + str(a) if la == 1 else 'UAV ' + str(b)})"
                else:
                    cause = stage_cause(rec, [a, b])
            out.append({"stage": k - 1, "pair": [a, b], "spacing": float(gaps[n]), "cause": cause})
    return out


class LinkState(StrEnum):
    """The state of the link between adjacent UAVs ``a`` and ``a + 1`` in one stage."""

    UP = "up"
    DOWN = "down"
    RANGE = "dropped-range"
    FAULT = "dropped-fault"


def _link_views(rec: StageRecord, a: int) -> tuple[int, int]:
    """What ``a`` says of its right link and ``a + 1`` of its left one (down if it did not commit)."""
    b = a + 1
    ra = rec.links.get(a, (-1, _DOWN))[1] if a not in rec.missing else _DOWN
    lb = rec.links.get(b, (_DOWN, -1))[0] if b not in rec.missing else _DOWN
    return ra, lb


def _cut(rec: StageRecord, a: int) -> bool:
    ra, lb = _link_views(rec, a)
    return ra == _DOWN or lb == _DOWN


def segments(records: list[StageRecord], n_agents: int) -> list[dict[str, Any]]:
    """Per stage, the segments the team split into, and links whose two ends disagreed.

    A link counts as broken when either end reports it down or an end did not commit.
    """
    out = []
    for rec in records:
        cuts, disagree = [], []
        for a in range(n_agents - 1):
            b = a + 1
            ra, lb = _link_views(rec, a)
            if _cut(rec, a):
                cuts.append(a)
            if a not in rec.missing and b not in rec.missing and ra != lb:
                disagree.append([a, b])
        bounds, start = [], 0
        for a in cuts:
            bounds.append([start, a])
            start = a + 1
        bounds.append([start, n_agents - 1])
        out.append({"stage": rec.stage, "segments": bounds, "disagreeing_links": disagree})
    return out


def _dropped(counts: Mapping[str, Mapping[str, int]], a: int, counter: str) -> bool:
    """Whether the netsim counted ``counter`` on the link ``a -- a + 1``, either way, in one stage."""
    return any(int(counts.get(key, {}).get(counter, 0)) > 0 for key in (f"{a}->{a + 1}", f"{a + 1}->{a}"))


def link_states(records: Sequence[StageRecord], n_agents: int,
                netsim_stats: Mapping[str, Any]) -> list[list[LinkState]]:
    """Per stage (one list a record), the state of each adjacent link ``(a, a + 1)``, ``a = 0 .. N-2``.

    A link the team did not cut (as in :func:`segments`) is up. A cut link is
    :attr:`LinkState.FAULT` if the netsim dropped a message on it, either way, for a fault that
    stage; else :attr:`LinkState.RANGE` if it dropped one for range; else plainly down (an end
    that did not commit, or heard nothing without a drop). The drops come from the netsim's
    ``per_stage_link`` counters (:meth:`netsim.linkmodel.LinkModel.stats`).
    """
    per_stage_link = netsim_stats.get("per_stage_link", {})
    out = []
    for rec in records:
        counts = per_stage_link.get(str(rec.stage), {})
        row = []
        for a in range(n_agents - 1):
            if not _cut(rec, a):
                row.append(LinkState.UP)
            elif _dropped(counts, a, "dropped_fault"):
                row.append(LinkState.FAULT)
            elif _dropped(counts, a, "dropped_range"):
                row.append(LinkState.RANGE)
            else:
                row.append(LinkState.DOWN)
        out.append(row)
    return out


def plan_differences(
    trajectory: np.ndarray, records: list[StageRecord], spec: LatticeSpec, field: Any, algorithm: str,
    reference: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """Stages where the flown step differs from the centralised plan *from the same state*.

    The fault-free centralised planner is re-run from the positions the team actually had
    at each stage (so one difference does not mark every later stage), and each
    difference is explained from the stage record. ``reference`` (shape (S + 1, N)), the
    centralised run's own trajectory, spares the re-run wherever the team stood where it
    did: from the same state the planner takes the same step.
    """
    out = []
    traj = np.asarray(trajectory, dtype=np.int64)
    for k, rec in enumerate(records):
        if reference is not None and k + 1 < len(reference) and np.array_equal(reference[k], traj[k]):
            step = np.asarray(reference[k + 1])
        else:
            try:
                paths = plan_lattice_with_fallback(spec, field.window(k, spec.lookahead), traj[k], algorithm).paths
                assert paths is not None  # a lattice plan has its paths
                step = paths[:, 0]
            except (InfeasibleError, ValueError) as exc:
                out.append({"stage": k, "agents": [], "why": f"centralised planner: {exc}"})
                continue
        differ = [int(n) for n in np.flatnonzero(step != traj[k + 1])]
        if differ:
            involved = sorted({m for n in differ for m in (n - 1, n, n + 1) if 0 <= m < traj.shape[1]})
            out.append({"stage": k, "agents": differ, "why": stage_cause(rec, involved)})
    return out


#: How an agent's commit says its round had not decided by the stage's deadline.
_DEADLINE_DETAIL = "(deadline)"


@dataclass(frozen=True)
class DeadlineMiss:
    """What ran out of time in one stage (see :func:`deadline_misses`)."""

    stage: int
    late: list[int]
    slow_links: list[int]
    missing: list[int]


def deadline_misses(records: Sequence[StageRecord], n_agents: int,
                    netsim_stats: Mapping[str, Any]) -> list[DeadlineMiss]:
    """The stages in which something ran out of time, with what.

    ``late``: agents that flew their contingency because their round had not decided by the
    deadline (as their commits say). ``slow_links``: links ``a`` (between ``a`` and ``a + 1``)
    an end judged down although both ends committed and the netsim neither dropped nor delayed
    a message on them, so their handshake had not finished by the probe time, a fixed share of
    the deadline. ``missing``: commits that never came, counted only in a mission in which the
    coordinator took no part down (no crash, restart or disconnect), where nothing else explains
    them.
    """
    per_stage_link = netsim_stats.get("per_stage_link", {})
    nobody_down = not any(r.events for r in records)
    out = []
    for r in records:
        late = sorted(n for n, d in r.detail.items() if r.contingency.get(n) and d.endswith(_DEADLINE_DETAIL))
        counts = per_stage_link.get(str(r.stage), {})
        slow = [a for a in range(n_agents - 1)
                if _cut(r, a) and a not in r.missing and a + 1 not in r.missing
                and not any(_dropped(counts, a, c) for c in ("dropped_fault", "dropped_range", "dropped_loss", "delayed"))]
        missing = sorted(r.missing) if nobody_down else []
        if late or slow or missing:
            out.append(DeadlineMiss(r.stage, late, slow, missing))
    return out


def _stage_list(stages: Sequence[int]) -> str:
    """``0, 2, 5-9``: runs of consecutive stages as ranges."""
    runs: list[list[int]] = []
    for k in stages:
        if runs and k == runs[-1][1] + 1:
            runs[-1][1] = k
        else:
            runs.append([k, k])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def deadline_warning(records: Sequence[StageRecord], n_agents: int, netsim_stats: Mapping[str, Any],
                     budget_s: float) -> str | None:
    """One line for the user when the deadline, not the team, decided part of the flight
    (``None`` when every round and handshake finished in time); see :func:`deadline_misses`."""
    misses = deadline_misses(records, n_agents, netsim_stats)
    if not misses:
        return None
    what = []
    for attr, words in (("late", "UAV-stage|flew the contingency at the deadline"),
                        ("slow_links", "link|judged down with no message lost"),
                        ("missing", "commit|missing")):
        noun, says = words.split("|")
        n = sum(len(getattr(m, attr)) for m in misses)
        if n:
            what.append(f"{counted(n, noun)} {says}")
    return (f"--deadline {budget_s:g} s is too short: in {len(misses)} of {counted(len(records), 'stage')} "
            f"({_stage_list([m.stage for m in misses])}) planning or a link handshake had not finished in time "
            f"({', '.join(what)}); raise --deadline")
