"""What a plan needs in memory, before it starts: an upper bound from the planners' array shapes.

Every estimate walks the steps of the planner it stands for and tallies, step by step, the
arrays that step keeps and the temporaries it makes on the way (:class:`Tally`). Numpy may
reuse a temporary's buffer for the next one; the estimates never count on it, so they run a
little high (up to about a sixth), never low. They count numpy's buffers plus
:data:`PLAN_OVERHEAD` for a plan's Python objects, not the interpreter itself.

The lattice's large arrays come from the full path enumeration (``|P| = |U|^L`` paths a UAV)
and from the feasible pairs of two UAVs' paths, which depend only on their spacing
(:func:`planners.lattice.spacing_pairs`); how many pairs, and how many partial joint plans the
brute force holds, :mod:`planners.counts` counts without building any.

:func:`lattice_plan_bytes` is one :func:`~planners.plan_lattice`; :func:`lattice_run_bytes` a
receding-horizon run of :func:`~planners.plan_lattice_with_fallback` (the optimum a heuristic
falls back to, and every pair set the caches keep from stage to stage);
:func:`lattice_agent_bytes` one UAV's part of a distributed stage; :func:`problem_plan_bytes`
one :func:`~planners.plan_candidates` on explicit candidate sets.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from .api import ALGORITHMS
from .candidates import ChainProblem
from .chain_dp import BRUTE_FORCE_LIMIT
from .counts import joint_plan_count, pair_counts, spacing_groups
from .errors import ProblemError
from .lattice import MAX_LOADED_BYTES, LatticeSpec

__all__ = [
    "PLAN_OVERHEAD",
    "Tally",
    "pair_set_bytes",
    "pair_build_bytes",
    "pair_files_bytes",
    "lattice_plan_bytes",
    "lattice_run_bytes",
    "lattice_agent_bytes",
    "problem_plan_bytes",
    "dense_pairs_bytes",
    "chain_plan_bytes",
]

#: A plan's Python objects (results, lists, small arrays) on top of its large arrays.
PLAN_OVERHEAD = 256 * 1024
#: Pair sets :func:`~planners.lattice.spacing_pairs` keeps cached (its ``lru_cache``).
PAIR_CACHE_SIZE = 256

_F = 8  # float64, int64, intp
Pairs = Literal["built", "mapped", "shared"]


class Tally:
    """Bytes held and the peak of held plus a step's temporaries, as a plan's arrays come and go."""

    def __init__(self) -> None:
        self.held = 0
        self.peak = 0

    def hold(self, n: int) -> None:
        """Arrays that stay (until :meth:`drop`)."""
        self.held += int(n)
        self.peak = max(self.peak, self.held)

    def spike(self, n: int) -> None:
        """Temporaries of one step, gone when it ends."""
        self.peak = max(self.peak, self.held + int(n))

    def drop(self, n: int) -> None:
        """Arrays released."""
        self.held -= int(n)


# --- the lattice: pair sets --------------------------------------------------------------


def pair_set_bytes(spec: LatticeSpec, spacing: int) -> int:
    """What a built pair set keeps: predecessors and successors (intp) and the row pointers."""
    return 2 * _F * pair_counts(spec, spacing)[-1] + _F * (spec.n_paths + 1)


def pair_build_bytes(spec: LatticeSpec, spacing: int) -> int:
    """Peak of :func:`~planners.lattice.spacing_pairs` building one spacing's set (it included).

    Each step extends the ``n`` prefix pairs by every control pair (``m = n |U|^2``
    candidates, the int64 gaps and their mask) and keeps ``n'`` of them (five int64 arrays);
    sorting them into rows, with the step's arrays still held, is the usual peak.
    """
    counts = pair_counts(spec, spacing)
    k2 = len(spec.controls) ** 2
    peak = 0
    m_prev = 0
    for t in range(spec.lookahead):
        n, n_next = counts[t], counts[t + 1]
        m = n * k2
        rest = 9 * m_prev + 16 * n  # the step before's gaps, mask, rows and columns
        peak = max(peak,
                   rest + 24 * n + 8 * m,  # candidate gaps
                   rest + 24 * n + 11 * m,  # their mask
                   9 * m + 16 * n + 24 * n + 8 * m + 16 * n_next,  # rows, columns: an int64 per candidate
                   9 * m + 40 * n_next + 24 * n,  # new predecessor indices
                   9 * m + 48 * n_next + 16 * n)  # new successor indices
        m_prev = m
    n = counts[-1]
    # Sorted into rows (the loop's arrays still held): order, sorted copies, intp copies, row pointers.
    peak = max(peak, 9 * m_prev + 40 * n + 48 * n + 2 * _F * (spec.n_paths + 1))
    return peak


def _pair_cache_peak(spec: LatticeSpec, spacings: Sequence[tuple[int, int]]) -> tuple[int, int]:
    """``(held, peak)`` of building every one of ``spacings`` into the pair cache, one after another.

    The cache keeps :data:`PAIR_CACHE_SIZE` sets: while one more is built, the others stay.
    """
    if not spacings:
        return 0, 0
    groups = [(pair_set_bytes(spec, d), pair_build_bytes(spec, d), m) for d, m in spacings]
    built = max(b for _, b, _ in groups)
    if sum(m for _, _, m in groups) <= PAIR_CACHE_SIZE:
        total = sum(k * m for k, _, m in groups)
        return total, max(total - k + b for k, b, _ in groups)
    top, room = 0, PAIR_CACHE_SIZE
    for k, _, m in sorted(groups, reverse=True):
        top += k * min(m, room)
        room -= min(m, room)
    return top, top + built


def _largest_set(spec: LatticeSpec, spacings: Sequence[tuple[int, int]]) -> int:
    return max((pair_counts(spec, d)[-1] for d, _ in spacings), default=0)


def pair_files_bytes(spec: LatticeSpec) -> int:
    """What :func:`~planners.lattice.save_spacing_pairs` writes: int32 predecessors and row pointers a spacing."""
    return sum(m * (4 * pair_counts(spec, d)[-1] + _F * (spec.n_paths + 1)) for d, m in spacing_groups(spec, None))


# --- the lattice: one plan ------------------------------------------------------------


def _offsets(t: Tally, spec: LatticeSpec) -> None:
    """The path enumeration (cached per ``(U, L)``): built, then kept."""
    P, L = spec.n_paths, spec.lookahead
    t.spike(_F * P * (2 * L + 4))
    t.hold(_F * P * L)


def _candidate_sets(t: Tally, spec: LatticeSpec, n: int) -> None:
    """``n`` full candidate sets: samples at steps 0..L, returns, endpoints; each built with a few temporaries."""
    P, L = spec.n_paths, spec.lookahead
    for _ in range(n):
        t.spike(_F * P * (L + 1) + 7 * _F * P)
        t.hold(_F * P * (L + 3))


def _sparse_dp(t: Tally, sizes: Sequence[int], nnz: Sequence[int]) -> None:
    """:func:`~planners.chain_dp.chain_dp`: per link mu and argmax kept; rank order, the gather of ranks."""
    t.hold(_F * sizes[0])
    for n, pairs in enumerate(nnz):
        ka, kb = sizes[n], sizes[n + 1]
        t.spike(2 * _F * kb + 32 * ka + 24 * kb + 4 * pairs)
        t.hold(2 * _F * kb)
        t.drop(_F * ka)


def _naive_dp(t: Tally, sizes: Sequence[int], samples: int, dims: int, metric: str) -> None:
    """:func:`~planners.chain_dp.chain_dp_naive`: the full matrix of every link, from the samples."""
    t.hold(_F * sizes[0])
    before = 0
    for n in range(len(sizes) - 1):
        cells = sizes[n] * sizes[n + 1]
        t.spike(before + cells + _separation_bytes(cells, samples=1, dims=dims, metric=metric))
        t.spike(before + 20 * cells)
        before = 17 * cells  # its matrix, mask and ties stay until the next link's are made
        t.hold(2 * _F * sizes[n + 1])
        t.drop(_F * sizes[n])
    t.spike(before)


def _separation_bytes(cells: int, *, samples: int, dims: int, metric: str) -> int:
    """Temporaries of :func:`~planners.candidates.separation_ok` over ``cells`` pairs of ``samples`` samples."""
    s = cells * samples
    if metric == "lateral":
        return 11 * s + cells  # differences (int64), both bounds and their conjunction, the result
    # Differences, their squares and the sum of those; then the distances beside the differences.
    return max(16 * dims * s + 8 * s, 8 * dims * s + 16 * s) + cells


def _brute_force(t: Tally, sizes: Sequence[int], plans: Sequence[float | None], samples: int, dims: int,
                 metric: str, limit: int = BRUTE_FORCE_LIMIT) -> None:
    """:func:`~planners.chain_dp.brute_force`: the partial plans of vehicles 0..n (``plans[n]``; ``None``:
    bounded by the product of the sizes) and, per vehicle, every partial plan's samples against every
    candidate's. It stops where the partial plans exceed ``limit``."""
    p_prev = float(sizes[0]) if plans[0] is None else float(plans[0])
    t.spike(int(3 * _F * p_prev))
    t.hold(int(2 * _F * p_prev))  # plans (one column) and sums
    left = 0.0  # the step before's feasibility matrix and pair indices, until rebound
    for n in range(1, len(sizes)):
        k = sizes[n]
        cells = p_prev * k
        known = plans[n]
        p = cells if known is None else min(float(known), cells)
        gather = _F * (p_prev + k) * samples * dims  # the partial plans' last samples, the candidates'
        t.spike(int(left + gather + _separation_bytes(int(cells), samples=samples, dims=dims, metric=metric)))
        found = cells + 2 * _F * p  # the feasibility matrix and the pairs found in it
        if p > limit:
            t.spike(int(found))
            return
        t.spike(int(found + _F * p * n + _F * p + _F * p * (n + 1)))  # the extended plans, concatenated
        t.spike(int(found + _F * p * (n + 1) + 4 * _F * p))  # their sums
        t.drop(int(_F * p_prev * (n + 1)))
        t.hold(int(_F * p * (n + 2)))
        left = found
        p_prev = p
    t.spike(int(left + p_prev))


def _myopic_dp(t: Tally, spec: LatticeSpec, batch: int, keep: bool = False) -> int:
    """One batched DP of :mod:`planners.myopic` (Algorithms 4.1 / 4.3); returns what its result keeps."""
    u = np.asarray(spec.controls, dtype=np.int64)
    L = spec.lookahead
    width = max(0, L * int(u.max())) - min(0, L * int(u.min())) + 1
    pad = int(np.abs(u).max())
    cells = batch * width
    # Constraint masks and gaps (4.3), rewards and their gather, values, decisions, per-step candidates,
    # read-back paths.
    work = (11 * cells * L + 16 * cells * L + 2 * cells * L + _F * batch * (width + 2 * pad)
            + 2 * _F * len(u) * cells + 10 * _F * cells + _F * cells * L)
    result = _F * cells * (L + 2)
    t.spike(work + result)
    if keep:
        t.hold(result)
    return result


def _leader(t: Tally, spec: LatticeSpec, n: int) -> None:
    """:func:`~planners.best_leader.best_leader_lattice`: every wave's paths, and the batched DPs."""
    t.hold(_F * n * n * (spec.lookahead + 2))
    _myopic_dp(t, spec, n, keep=True)
    _myopic_dp(t, spec, n)


def _best_paths(t: Tally, spec: LatticeSpec, n: int) -> None:
    """:func:`~planners.best_paths.optimal_best_path_lattice`: one path kept per endpoint and vehicle."""
    u = spec.controls
    width = max(0, spec.lookahead * max(u)) - min(0, spec.lookahead * min(u)) + 1
    _myopic_dp(t, spec, 1)
    t.hold(_F * n * width * (spec.lookahead + 3))
    _myopic_dp(t, spec, width)


def _enumerated(t: Tally, spec: LatticeSpec, algorithm: str, n: int, build: Sequence[tuple[int, int]],
                links: Sequence[int],
                gaps: Sequence[int] | None) -> None:
    """A plan over the full enumeration: candidate sets, the pair sets of ``build`` (the others
    held already), then the algorithm over links of ``links`` pairs (``gaps``: the team's
    spacings, for the brute force's count; ``None``: the most over any)."""
    P = spec.n_paths
    _candidate_sets(t, spec, n)
    held, peak = _pair_cache_peak(spec, build)
    t.spike(peak)
    t.hold(held)
    sizes = [P] * n
    if algorithm == "optimal":
        _sparse_dp(t, sizes, links)
    elif algorithm == "optimal-naive":
        _naive_dp(t, sizes, spec.lookahead + 1, 1, "lateral")
    elif algorithm == "brute-force":
        plans = [joint_plan_count(spec, m, None if gaps is None else gaps[: m - 1]) for m in range(1, n + 1)]
        _brute_force(t, sizes, plans, spec.lookahead + 1, 1, "lateral")
    t.drop(held)
    t.drop(_F * P * (spec.lookahead + 3) * n)


def _check(algorithm: str) -> None:
    if algorithm not in ALGORITHMS:
        raise ProblemError(f"algorithm: unknown {algorithm!r} (choose from {', '.join(ALGORITHMS)})")


def _plan(t: Tally, spec: LatticeSpec, algorithm: str, n: int, build: Sequence[tuple[int, int]],
          links: Sequence[int], gaps: Sequence[int] | None) -> None:
    if algorithm == "best-leader":
        _leader(t, spec, n)
    elif algorithm == "best-paths":
        _best_paths(t, spec, n)
    else:
        _enumerated(t, spec, algorithm, n, build, links, gaps)


def lattice_plan_bytes(spec: LatticeSpec, algorithm: str, positions: Sequence[int]) -> int:
    """Peak bytes of one :func:`~planners.plan_lattice` of a team at ``positions`` (nothing cached before).

    The enumeration-based algorithms build the pair set of each distinct spacing of the team.
    """
    _check(algorithm)
    pos = [int(x) for x in positions]
    gaps = [b - a for a, b in zip(pos, pos[1:])]
    t = Tally()
    _offsets(t, spec)
    build = [(d, 1) for d in sorted(set(gaps))]
    _plan(t, spec, algorithm, len(pos), build, [pair_counts(spec, d)[-1] for d in gaps], gaps)
    return t.peak + PLAN_OVERHEAD


def _horizon(t: Tally, spec: LatticeSpec, algorithms: Sequence[str], n: int, field_width: int | None) -> None:
    """Plans at one horizon from stage to stage: the enumeration and every reachable spacing's pair
    set stay cached; each stage builds its candidate sets (the pair sets fill in beside them)."""
    spacings = spacing_groups(spec, field_width)
    _offsets(t, spec)
    if any(a not in ("best-leader", "best-paths") for a in algorithms):
        held, peak = _pair_cache_peak(spec, spacings)
        t.spike(peak + _F * spec.n_paths * (spec.lookahead + 3) * n)
        t.hold(held)
    largest = _largest_set(spec, spacings)
    for name in algorithms:
        _plan(t, spec, name, n, [], [largest] * (n - 1), None)


def lattice_run_bytes(spec: LatticeSpec, algorithm: str, n_vehicles: int, *, field_width: int | None,
                      stages: int = 1) -> int:
    """Peak bytes of a receding-horizon run: :func:`~planners.plan_lattice_with_fallback` every stage.

    From stage to stage the caches keep the enumeration and the pair set of every spacing the
    team has had: any spacing of the band narrower than the field (with ``field_width`` ``None``
    any of the band), :data:`PAIR_CACHE_SIZE` at most. A heuristic may fall back to the
    optimum, and without ``0`` in ``U`` the optimum to a shorter horizon. ``stages`` sizes the
    plans the run keeps.
    """
    _check(algorithm)
    t = Tally()
    t.hold(_F * stages * n_vehicles * (spec.lookahead + 2))
    fallback = [] if algorithm in ("optimal", "optimal-naive", "brute-force") else ["optimal"]
    _horizon(t, spec, [algorithm, *fallback], n_vehicles, field_width)
    if 0 not in spec.controls:
        for h in range(spec.lookahead - 1, 0, -1):
            short = LatticeSpec(spec.controls, h, spec.min_separation, spec.max_separation)
            _horizon(t, short, ["optimal"], n_vehicles, field_width)
    return t.peak + PLAN_OVERHEAD


def lattice_agent_bytes(spec: LatticeSpec, *, n_vehicles: int, pairs: Pairs, field_width: int) -> int:
    """Peak bytes of one UAV's planning in a distributed lattice mission (any protocol, and the optimal fallback).

    ``pairs`` says where its pair sets come from: ``"built"`` by the agent (its left spacing
    changes, so eventually every spacing's); ``"mapped"`` from the coordinator's files (their
    pages counted here); ``"shared"`` held by its process for every agent in it (not counted).
    """
    P = spec.n_paths
    spacings = spacing_groups(spec, field_width)
    largest = _largest_set(spec, spacings)
    t = Tally()
    _offsets(t, spec)
    if pairs == "built":
        held, peak = _pair_cache_peak(spec, spacings)
        t.spike(peak)
        t.hold(held)
    elif pairs == "mapped":
        # Mapped from the files: the sets a process keeps mapped (MAX_LOADED_BYTES, or the newest).
        files = [(4 * pair_counts(spec, d)[-1] + _F * (P + 1), m) for d, m in spacings]
        t.hold(max(max((f for f, _ in files), default=0), min(sum(f * m for f, m in files), MAX_LOADED_BYTES)))
    _candidate_sets(t, spec, 2)  # this stage's and the next's, computed ahead
    t.hold(6 * _F * P)  # mu and the argmax in, out, and encoded in messages
    _sparse_dp(t, [P, P], [largest])
    _myopic_dp(t, spec, n_vehicles)  # best leader's waves, batched
    _best_paths(t, spec, 1)
    return t.peak + PLAN_OVERHEAD


# --- explicit candidate sets ------------------------------------------------------------


def dense_pairs_bytes(k_a: int, k_b: int, *, samples: int, dims: int, metric: str) -> tuple[int, int]:
    """``(kept, peak)`` of :func:`~planners.candidates.pairs_from_samples`: one sample at a time, then rows."""
    cells = k_a * k_b
    check = cells + _separation_bytes(cells, samples=1, dims=dims, metric=metric)
    rows = cells + 4 * _F * cells + 2 * _F * (k_b + 1)  # the matrix, its pairs, their intp copies
    return 2 * _F * cells + _F * (k_b + 1), max(check, rows)


def _transpose(t: Tally, k_pred: int, nnz: int) -> None:
    """A pair set's rows by predecessor, built on first use and kept with it."""
    t.spike(4 * _F * nnz + 2 * _F * (k_pred + 1))
    t.hold(_F * nnz + _F * (k_pred + 1))


def _leader_sets(t: Tally, sizes: Sequence[int], nnz: Sequence[int]) -> None:
    """:func:`~planners.best_leader.best_leader` over explicit sets: each link walked both ways."""
    n = len(sizes)
    t.hold(3 * _F * n * n)
    for k, pairs in zip(sizes[:-1], nnz):
        _transpose(t, k, pairs)
    t.spike(3 * _F * max(sizes))


def _best_sets(t: Tally, sizes: Sequence[int], nnz: Sequence[int], labels: Sequence[int]) -> None:
    """:func:`~planners.best_paths.optimal_best_path` over explicit sets: the best successor of each kept
    candidate per endpoint label, then a reduced step over that table."""
    t.spike(6 * _F * sizes[0])
    kept = labels[0]
    t.hold(2 * _F * kept)
    for n in range(1, len(sizes)):
        _transpose(t, sizes[n - 1], nnz[n - 1])
        cells = kept * labels[n]
        t.spike(5 * _F * cells + 6 * _F * sizes[n])  # the table, the returns it picks, the step's sums
        t.hold(3 * _F * labels[n])
        kept = labels[n]


def chain_plan_bytes(algorithm: str, sizes: Sequence[int], nnz: Sequence[int], *, samples: int, dims: int,
                     metric: str, plans: Sequence[float | None] | None = None,
                     labels: Sequence[int] | None = None) -> int:
    """Peak bytes of one algorithm on a chain problem of candidate sets of ``sizes`` and links of ``nnz`` pairs.

    ``plans[n]``: the brute force's partial plans of vehicles 0..n (``None`` or absent: bounded
    by the product of the sizes). ``labels``: each set's endpoint labels (default: all distinct).
    """
    _check(algorithm)
    t = Tally()
    if algorithm == "optimal":
        _sparse_dp(t, sizes, nnz)
    elif algorithm == "optimal-naive":
        _naive_dp(t, sizes, samples, dims, metric)
    elif algorithm == "brute-force":
        _brute_force(t, sizes, list(plans) if plans is not None else [None] * len(sizes), samples, dims, metric)
    elif algorithm == "best-leader":
        _leader_sets(t, sizes, nnz)
    else:
        _best_sets(t, sizes, nnz, list(labels) if labels is not None else list(sizes))
    return t.peak + PLAN_OVERHEAD


def problem_plan_bytes(problem: ChainProblem, algorithm: str) -> int:
    """Peak bytes of :func:`~planners.plan_candidates` on ``problem`` (its arrays already held).

    The brute force's partial plans are counted exactly, over the problem's feasible pairs.
    """
    _check(algorithm)
    sizes = [v.size for v in problem.vehicles]
    shape = problem.vehicles[0].samples.shape
    samples, dims = shape[1], (shape[2] if len(shape) == 3 else 1)
    plans: list[float | None] | None = None
    if algorithm == "brute-force":
        finite = [np.isfinite(v.returns) for v in problem.vehicles]
        sizes = [int(f.sum()) for f in finite]
        count = finite[0].astype(np.float64)
        plans = [float(count.sum())]
        for n, link in enumerate(problem.links):
            count = np.bincount(link.succ, weights=count[link.pred], minlength=link.n_succ) * finite[n + 1]
            plans.append(float(count.sum()))
    labels = [int(np.unique(v.endpoints).shape[0]) for v in problem.vehicles]
    return chain_plan_bytes(algorithm, sizes, [link.nnz for link in problem.links], samples=samples, dims=dims,
                            metric=problem.metric, plans=plans, labels=labels)
