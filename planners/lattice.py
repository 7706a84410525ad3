"""The lattice world of the paper's Example 1.

Integer lateral positions, a finite control set ``U`` (default ``{-2, ..., 2}``), the
dynamics ``x[k+1] = x[k] + u`` (eq. 4), a look-ahead window of ``L`` steps, and a field
of returns of which a vehicle senses rows ``k+1 .. k+L``.

Path enumeration and the canonical order
----------------------------------------
The ``|U|^L`` paths from a start are enumerated once per ``(U, L)`` as offsets from the
start (:func:`path_offsets`). Path ``p`` applies control ``U[d_t(p)]`` at step ``t``
where ``d_t(p)`` is digit ``t`` of ``p`` in base ``|U|`` — *step 0 is the least
significant digit*. So comparing two path indices compares their control sequences from
the *last* step backwards; with this order the forward DP of Algorithm 4.1, breaking
ties by the smallest control index while walking back from the endpoint, returns
exactly the smallest-index optimal path, as enumeration does.

Feasible pairs depend only on spacing
-------------------------------------
Whether path ``i`` of a vehicle at ``x`` and path ``j`` of its right neighbour at
``x + d`` are feasible depends on ``d`` and the offsets only, never on the returns. The
pairs of each spacing are enumerated once (step by step, extending only feasible
prefixes: cost proportional to the output) and cached (:func:`spacing_pairs`).
"""

from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .candidates import CandidateSet, ChainProblem, PairSet
from .errors import ProblemError

__all__ = [
    "DEFAULT_CONTROLS",
    "MAX_CONTROLS",
    "LatticeSpec",
    "FieldWindow",
    "path_offsets",
    "path_index",
    "path_returns",
    "lattice_candidates",
    "spacing_pairs",
    "lattice_problem",
    "band_spacings",
    "save_spacing_pairs",
    "load_spacing_pairs",
    "check_positions",
    "lattice_team_return",
]

DEFAULT_CONTROLS: tuple[int, ...] = (-2, -1, 0, 1, 2)
#: Largest control set (the DPs store control indices as int16).
MAX_CONTROLS = 32767


@dataclass(frozen=True)
class LatticeSpec:
    """Mission parameters every vehicle knows.

    Attributes
    ----------
    controls : tuple of int
        The control set ``U``, distinct integers (order defines the tie rule).
    lookahead : int
        ``L >= 1``.
    min_separation, max_separation : int
        ``A_lo < x_{n+1} - x_n < A_hi`` at every step (strict).
    """

    controls: tuple[int, ...] = DEFAULT_CONTROLS
    lookahead: int = 5
    min_separation: float = 1
    max_separation: float = 5

    def __post_init__(self) -> None:
        if len(self.controls) == 0 or len(set(self.controls)) != len(self.controls):
            raise ProblemError("controls: must be a non-empty list of distinct integers")
        if len(self.controls) > MAX_CONTROLS:
            raise ProblemError(f"controls: at most {MAX_CONTROLS} controls are supported, got {len(self.controls)}")
        if not all(isinstance(u, (int, np.integer)) and not isinstance(u, bool) for u in self.controls):
            raise ProblemError("controls: must be integers")
        if not isinstance(self.lookahead, (int, np.integer)) or self.lookahead < 1:
            raise ProblemError("lookahead: must be an integer >= 1")
        for name in ("min_separation", "max_separation"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
                raise ProblemError(f"{name}: must be a finite number")
        if not np.floor(self.min_separation) + 1 < self.max_separation:
            raise ProblemError(
                "max_separation: the band (min_separation, max_separation) must contain an integer spacing"
            )

    @property
    def n_paths(self) -> int:
        """``|P| = |U|^L``."""
        return len(self.controls) ** self.lookahead

    @property
    def reach(self) -> int:
        """Largest lateral distance a vehicle can cover over the window."""
        return self.lookahead * max(abs(u) for u in self.controls)


@dataclass(frozen=True, eq=False)
class FieldWindow:
    """The returns a planner sees: rows ``k+1 .. k+L`` of the field.

    Attributes
    ----------
    x_min : int
        Lateral position of column 0.
    rows : ndarray of float64, shape (L, W)
        ``rows[j-1, c]`` is the return of position ``x_min + c`` at look-ahead step ``j``.
        Positions outside ``[x_min, x_min + W)`` are outside the state space.
    """

    x_min: int
    rows: np.ndarray

    def __post_init__(self) -> None:
        if isinstance(self.x_min, bool) or not isinstance(self.x_min, (int, np.integer)):
            raise ProblemError(f"field.x_min: must be an integer, got {self.x_min!r}")
        if not isinstance(self.rows, np.ndarray) or self.rows.ndim != 2 or self.rows.shape[1] == 0:
            raise ProblemError("field.rows: must be a non-empty 2-D array")
        if not np.isfinite(self.rows).all():
            raise ProblemError("field.rows: returns must be finite numbers")

    @property
    def width(self) -> int:
        """``W``."""
        return int(self.rows.shape[1])

    def values_at(self, step: int, positions: np.ndarray) -> np.ndarray:
        """Returns at look-ahead ``step`` (1-based) of integer ``positions``; ``-inf`` outside."""
        col = np.asarray(positions, dtype=np.int64) - self.x_min
        inside = (col >= 0) & (col < self.width)
        out = np.full(col.shape, -np.inf)
        out[inside] = self.rows[step - 1, col[inside]]
        return out


@lru_cache(maxsize=32)
def _offsets_cached(controls: tuple[int, ...], lookahead: int) -> np.ndarray:
    u = np.asarray(controls, dtype=np.int64)
    base = len(controls)
    idx = np.arange(base**lookahead, dtype=np.int64)
    steps = np.empty((idx.shape[0], lookahead), dtype=np.int64)
    for t in range(lookahead):
        steps[:, t] = u[(idx // base**t) % base]
    out = np.cumsum(steps, axis=1)
    out.setflags(write=False)
    return out


def path_offsets(spec: LatticeSpec) -> np.ndarray:
    """Offsets from the start of every path, shape (|U|^L, L), read-only, canonical order.

    Notes
    -----
    ``O(L |U|^L)``, computed once per ``(U, L)``.
    """
    return _offsets_cached(tuple(int(u) for u in spec.controls), int(spec.lookahead))


def path_index(spec: LatticeSpec, path: np.ndarray, start: int) -> int:
    """Canonical index of the path ``path`` (positions at steps 1..L) from ``start``."""
    pos = np.concatenate([[start], np.asarray(path, dtype=np.int64)])
    steps = np.diff(pos)
    lookup = {int(u): k for k, u in enumerate(spec.controls)}
    base = len(spec.controls)
    try:
        return int(sum(lookup[int(s)] * base**t for t, s in enumerate(steps)))
    except KeyError as exc:
        raise ProblemError(f"path step {exc.args[0]} is not a control") from exc


def path_returns(spec: LatticeSpec, window: FieldWindow, start: int) -> np.ndarray:
    """``R(p)`` of every path from ``start``, shape (|U|^L,), ``-inf`` if it leaves the field.

    Accumulated step by step in time order (the shared arithmetic convention).
    """
    offs = path_offsets(spec)
    total = np.zeros(offs.shape[0])
    for t in range(spec.lookahead):
        total = total + window.values_at(t + 1, start + offs[:, t])
    return total


def lattice_candidates(spec: LatticeSpec, window: FieldWindow, start: int) -> CandidateSet:
    """The full path set ``P(x, L)`` of a vehicle at ``start`` as a :class:`CandidateSet`.

    Samples are positions at steps 0..L (sample 0 = ``start``, so a pair's check also
    covers the current spacing); endpoints are the final positions.
    """
    offs = path_offsets(spec)
    samples = np.empty((offs.shape[0], spec.lookahead + 1), dtype=np.int64)
    samples[:, 0] = start
    samples[:, 1:] = start + offs
    return CandidateSet(samples, path_returns(spec, window, start), samples[:, -1].copy())


@lru_cache(maxsize=256)
def _spacing_pairs_cached(controls: tuple[int, ...], lookahead: int, lo: float, hi: float, d: int) -> PairSet:
    u = np.asarray(controls, dtype=np.int64)
    base = len(controls)
    du = (u[None, :] - u[:, None]).ravel()  # du[ka * base + kb] = u[kb] - u[ka]
    ka = np.repeat(np.arange(base, dtype=np.int64), base)
    kb = np.tile(np.arange(base, dtype=np.int64), base)
    pa = np.zeros(1, dtype=np.int64)
    pb = np.zeros(1, dtype=np.int64)
    gap = np.full(1, d, dtype=np.int64)
    if not lo < d < hi:
        pa, pb, gap = pa[:0], pb[:0], gap[:0]
    for t in range(lookahead):
        # Extend every feasible prefix pair by every control pair; keep those in the band.
        new_gap = (gap[:, None] + du[None, :]).ravel()
        keep = (new_gap > lo) & (new_gap < hi)
        rep = np.repeat(np.arange(gap.shape[0]), du.shape[0])[keep]
        sel = np.tile(np.arange(du.shape[0]), gap.shape[0])[keep]
        pa = pa[rep] + ka[sel] * base**t
        pb = pb[rep] + kb[sel] * base**t
        gap = new_gap[keep]
    n = base**lookahead
    return PairSet.from_pairs(pa, pb, n, n)


def spacing_pairs(spec: LatticeSpec, spacing: int) -> PairSet:
    """Feasible path pairs of two vehicles ``spacing`` apart (cached per spacing).

    Parameters
    ----------
    spec : LatticeSpec
    spacing : int
        ``x_{n+1} - x_n``.

    Returns
    -------
    PairSet
        Over the canonical enumeration of both vehicles' paths.

    Notes
    -----
    Built by extending feasible prefix pairs one step at a time: ``O(|U|^2 nnz_t)``
    per step instead of ``O(L |U|^{2L})`` for checking every pair. The returns play no
    part, so the result is reused at every stage and for every link of that spacing.
    """
    key = _pairs_key(spec, spacing)
    loaded = _PRELOADED.get(key)
    if loaded is not None:
        _PRELOADED.move_to_end(key)
    elif key[:4] in _PAIR_DIRS:
        loaded = _load_one(spec, int(spacing), _PAIR_DIRS[key[:4]])
    return loaded if loaded is not None else _spacing_pairs_cached(*key)


def _pairs_key(spec: LatticeSpec, spacing: int) -> tuple:
    return (tuple(int(u) for u in spec.controls), int(spec.lookahead), float(spec.min_separation),
            float(spec.max_separation), int(spacing))


#: Pair sets loaded from files (:func:`load_spacing_pairs`), consulted before building;
#: least recently used first, at most :data:`MAX_LOADED_BYTES` of them mapped (the newest
#: always stays). An agent needs one spacing per stage (to its left neighbour), and the
#: spacing changes from stage to stage, so every set of the band should stay: mapping an
#: evicted one again (page faults, slow in a VM) cost 6 ms a stage at N = 7, L = 5. Sets
#: are int32 (~1.2 MB each at L = 5), so the band (1, 5)'s three fit in 3.6 MB: holding
#: them as intp took an optimal agent from 53 to 69 MB RSS.
_PRELOADED: OrderedDict[tuple, PairSet] = OrderedDict()

#: Bytes of loaded pair sets kept mapped at once (wide bands or L = 6 exceed it).
MAX_LOADED_BYTES = 8 * 1024 * 1024

#: Pair files already checked, by path and (inode, size, mtime) of both files: a re-read skips the checks.
_CHECKED: set[tuple] = set()


def band_spacings(spec: LatticeSpec) -> list[int]:
    """Every integer spacing strictly inside the band (the links a team can have)."""
    lo = int(np.floor(spec.min_separation)) + 1
    return [d for d in range(lo, int(np.ceil(spec.max_separation))) if spec.min_separation < d < spec.max_separation]


def save_spacing_pairs(spec: LatticeSpec, directory: str | os.PathLike[str]) -> list[str]:
    """Build the pair sets of every band spacing and write them as ``.npz`` files.

    A mission's coordinator does this once, so that its agents map the sets instead of
    each building them (a tenth of a second each at L = 5, more beyond) — see
    :func:`load_spacing_pairs`. Returns the files written.
    """
    out = []
    for d in band_spacings(spec):
        ps = spacing_pairs(spec, d)
        path = os.path.join(os.fspath(directory), f"pairs_{d}.npz")
        # pred apart, as a plain .npy: an agent maps it instead of reading it (see _load_one).
        # int32: half the memory of intp in every agent that maps it (indices < |P| <= 2^31).
        np.save(os.path.join(os.fspath(directory), f"pairs_{d}_pred.npy"), np.asarray(ps.pred, dtype=np.int32))
        np.savez(path, key=np.array(repr(_pairs_key(spec, d))), indptr=ps.indptr)
        out.append(path)
    return out


def load_spacing_pairs(spec: LatticeSpec, directory: str | os.PathLike[str]) -> int:
    """Use the pair sets :func:`save_spacing_pairs` wrote for this ``spec``.

    Each file is read when its spacing is first needed (an agent running a protocol
    that never uses the full enumeration loads nothing). Files made for another spec are
    ignored; arrays are checked for shape and range, so a corrupt file cannot hand out
    wrong pairs silently (it raises :class:`ProblemError`). Returns how many files there are.
    """
    _PAIR_DIRS[_pairs_key(spec, 0)[:4]] = os.fspath(directory)
    return sum(os.path.exists(os.path.join(os.fspath(directory), f"pairs_{d}.npz")) for d in band_spacings(spec))


#: Directories of saved pair sets, by spec (see :func:`load_spacing_pairs`).
_PAIR_DIRS: dict[tuple, str] = {}


def _load_one(spec: LatticeSpec, d: int, directory: str) -> PairSet | None:
    n_paths = spec.n_paths
    path = os.path.join(directory, f"pairs_{d}.npz")
    pred_path = os.path.join(directory, f"pairs_{d}_pred.npy")
    key = _pairs_key(spec, d)
    try:
        st, sp = os.stat(path), os.stat(pred_path)
    except OSError:
        return None
    signature = (path, st.st_ino, st.st_size, st.st_mtime_ns, sp.st_ino, sp.st_size, sp.st_mtime_ns)
    try:
        with np.load(path, allow_pickle=False) as f:
            if str(f["key"]) != repr(key):
                return None
            indptr = f["indptr"].astype(np.int64, copy=False)
        # Mapped, not read: the pages come from the page cache (shared by every agent of
        # the machine), and an evicted set costs only page faults to map again.
        pred = np.load(pred_path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, KeyError) as exc:
        raise ProblemError(f"{path}: unreadable pair set: {exc}") from exc
    if pred.dtype != np.int32 or pred.ndim != 1:
        raise ProblemError(f"{pred_path}: not a valid pair set for this lattice")
    if signature not in _CHECKED:
        if not _valid_pairs(indptr, pred, n_paths):
            raise ProblemError(f"{path}: not a valid pair set for this lattice")
        _CHECKED.add(signature)
    # No successor array: the protocols read rows by indptr; PairSet.succ builds it if asked.
    ps = PairSet(n_paths, n_paths, indptr, pred)
    _PRELOADED[key] = ps
    while len(_PRELOADED) > 1 and sum(p.indptr.nbytes + p.pred.nbytes for p in _PRELOADED.values()) > MAX_LOADED_BYTES:
        _PRELOADED.popitem(last=False)
    return ps


def _valid_pairs(indptr: np.ndarray, pred: np.ndarray, n_paths: int) -> bool:
    """CSR by successor over ``n_paths`` paths, predecessors ascending within each row."""
    if not (indptr.shape == (n_paths + 1,) and indptr[0] == 0 and indptr[-1] == pred.shape[0]
            and np.all(np.diff(indptr) >= 0) and (pred.size == 0 or (pred.min() >= 0 and pred.max() < n_paths))):
        return False
    rising = np.diff(pred) > 0
    rising[indptr[1:-1][(indptr[1:-1] > 0) & (indptr[1:-1] < pred.shape[0])] - 1] = True  # a row starts here
    return bool(np.all(rising))


def lattice_team_return(window: FieldWindow, paths: np.ndarray) -> float:
    """Team return of lattice paths (shape (N, L), positions at steps 1..L).

    Each path accumulated in step order, then the team in chain order; ``-inf`` if any
    position is outside the field.
    """
    paths = np.asarray(paths, dtype=np.int64)
    # One lookup per step for the whole team; the sums stay scalar, in that order.
    values = np.stack([window.values_at(t + 1, paths[:, t]) for t in range(paths.shape[1])], axis=1).tolist()
    total = 0.0
    for row in values:
        r_n = 0.0
        for v in row:
            r_n = r_n + v
        total = total + r_n
    return total


def check_positions(spec: LatticeSpec, window: FieldWindow, positions: np.ndarray) -> np.ndarray:
    """Validate a team's positions; returns them as int64.

    Raises :class:`ProblemError` when they are not integers, not strictly increasing,
    spaced outside the band, or outside the field.
    """
    pos = np.asarray(positions)
    if pos.ndim != 1 or pos.shape[0] == 0:
        raise ProblemError("positions: must be a non-empty list of integers")
    if not np.issubdtype(pos.dtype, np.integer):
        raise ProblemError("positions: must be integers")
    pos = pos.astype(np.int64)
    gaps = np.diff(pos)
    if (gaps <= 0).any():
        raise ProblemError("positions: must be strictly increasing")
    bad = np.flatnonzero((gaps <= spec.min_separation) | (gaps >= spec.max_separation))
    if bad.size:
        n = int(bad[0])
        raise ProblemError(
            f"positions: spacing {int(gaps[n])} between vehicles {n} and {n + 1} is outside "
            f"({spec.min_separation}, {spec.max_separation})"
        )
    outside = np.flatnonzero((pos < window.x_min) | (pos >= window.x_min + window.width))
    if outside.size:
        raise ProblemError(
            f"positions: vehicle {int(outside[0])} at {int(pos[outside[0]])} is outside the field "
            f"[{window.x_min}, {window.x_min + window.width})"
        )
    return pos


def lattice_problem(spec: LatticeSpec, window: FieldWindow, positions: np.ndarray) -> ChainProblem:
    """The full-enumeration :class:`ChainProblem` of a lattice team (Algorithm 3.3's input).

    Notes
    -----
    ``O(N L |U|^L)`` for the returns; the links come from the spacing cache.
    """
    if window.rows.shape[0] != spec.lookahead:
        raise ProblemError(f"field: expected exactly {spec.lookahead} rows (the look-ahead), got {window.rows.shape[0]}")
    pos = check_positions(spec, window, positions)
    sets = tuple(lattice_candidates(spec, window, int(x)) for x in pos)
    links = tuple(spacing_pairs(spec, int(pos[n + 1] - pos[n])) for n in range(pos.shape[0] - 1))
    return ChainProblem(sets, links, float(spec.min_separation), float(spec.max_separation), "lateral")
