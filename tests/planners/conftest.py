"""Shared helpers of the planner tests: random instances and independent references.

Everything here is written from the paper and the documented conventions of
:mod:`planners`, *not* from the planners' code: paths are enumerated with
:func:`itertools.product`, returns and feasibility are recomputed from the raw field and
the raw positions, and the reference algorithms are plain Python loops. The test modules
reach these helpers through the session fixture ``ref`` (the module itself), so they do
not depend on how pytest names conftest modules.

Returns are multiples of 1/64 of small magnitude, so every float sum is exact and the
tie rule is tested without rounding noise.
"""

from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass
from types import ModuleType

import numpy as np
import pytest

from planners import FieldWindow, LatticeSpec

_SELF: ModuleType = sys.modules[__name__]

#: Control sets exercised by the random instances (order matters: it defines the tie rule).
CONTROL_SETS: tuple[tuple[int, ...], ...] = (
    (-2, -1, 0, 1, 2),
    (-1, 0, 1),
    (0, 1, 3),
    (1, -1, 0),
    (-2, 0, 1),
    (2, -2, 1, -1, 0),
)

NEG_INF = float("-inf")


@pytest.fixture(scope="session")
def ref() -> ModuleType:
    """This module: random instances and the independent reference implementations."""
    return _SELF


# --------------------------------------------------------------------------- instances


@dataclass(frozen=True, eq=False)
class Case:
    """A random lattice stage: spec, the L rows the team sees, and the team's positions."""

    spec: LatticeSpec
    x_min: int
    rows: np.ndarray  # (L, W), multiples of 1/64
    positions: tuple[int, ...]

    @property
    def window(self) -> FieldWindow:
        return FieldWindow(self.x_min, self.rows.copy())

    def __repr__(self) -> str:  # printed by hypothesis / pytest on failure
        return (
            f"Case(spec={self.spec!r}, x_min={self.x_min}, positions={self.positions}, "
            f"rows={self.rows.tolist()})"
        )


def q64(rng: np.random.Generator, shape: tuple[int, ...], magnitude: int = 4, zero_frac: float = 0.3) -> np.ndarray:
    """Random returns on the 1/64 grid in ``[-magnitude, magnitude]``, some exact zeros (ties)."""
    vals = rng.integers(-magnitude * 64, magnitude * 64 + 1, size=shape) / 64.0
    if rng.random() < 0.5:  # coarse values: many exact ties between paths
        vals = np.round(vals)
    vals[rng.random(shape) < zero_frac] = 0.0
    return vals


def random_case(
    seed: int,
    n: int,
    lookahead: int,
    controls: tuple[int, ...] | None = None,
    band: tuple[float, float] | None = None,
    margin: int | None = None,
    quantised: bool = True,
) -> Case:
    """A random stage with ``n`` vehicles and look-ahead ``lookahead``.

    The band, the spacings, the field's extent (often tight, so the field edges bind)
    and the returns are drawn from ``seed``. ``quantised=False`` draws unrounded normal
    returns instead (float sums then round: only the shared arithmetic convention makes
    the implementations agree).
    """
    rng = np.random.default_rng(seed)
    if controls is None:
        controls = CONTROL_SETS[int(rng.integers(len(CONTROL_SETS)))]
    if band is None:
        lo = float(rng.choice([0, 0, 1, 1, 1, 2, 0.5, -1]))
        width_band = int(rng.integers(2, 6))
        hi = float(max(np.floor(lo) + width_band, 2) + (0.5 if rng.random() < 0.2 else 0))
        band = (lo, hi)
    lo, hi = band
    spacings = [s for s in range(1, int(np.ceil(hi)) + 1) if lo < s < hi]
    gaps = [int(rng.choice(spacings)) for _ in range(n - 1)]
    pos = np.concatenate([[0], np.cumsum(gaps)]).astype(int) if n > 1 else np.zeros(1, dtype=int)
    reach = lookahead * max(abs(u) for u in controls)
    if margin is None:
        margin = int(rng.integers(0, reach + 2))
    left = int(rng.integers(0, margin + 1))
    right = int(rng.integers(0, margin + 1))
    width = int(pos[-1]) + 1 + left + right
    x_min = int(rng.integers(-6, 7))
    positions = tuple(int(x_min + left + p) for p in pos)
    spec = LatticeSpec(tuple(controls), lookahead, lo, hi)
    rows = q64(rng, (lookahead, width)) if quantised else rng.normal(size=(lookahead, width)) * 10.0 ** rng.integers(-3, 4)
    return Case(spec, x_min, rows, positions)


# --------------------------------------------------------------------------- enumeration


def enumerate_paths(spec: LatticeSpec, start: int) -> list[tuple[int, tuple[int, ...]]]:
    """Every path from ``start`` as ``(canonical index, positions at steps 1..L)``.

    Canonical index (module docs of :mod:`planners.lattice`): the control of step ``t`` is
    ``U[d_t]`` with ``d_t`` digit ``t`` in base ``|U|``, step 0 least significant.
    Returned in ascending index order.
    """
    base, L = len(spec.controls), spec.lookahead
    out = []
    for digits in itertools.product(range(base), repeat=L):  # digits[t] = d_t
        idx = sum(d * base**t for t, d in enumerate(digits))
        x, path = start, []
        for d in digits:
            x += spec.controls[d]
            path.append(x)
        out.append((idx, tuple(path)))
    out.sort()
    return out


def cell(x_min: int, rows: np.ndarray, step: int, x: int) -> float:
    """Return of lateral position ``x`` at look-ahead ``step`` (1-based); ``-inf`` outside."""
    c = x - x_min
    if 0 <= c < rows.shape[1]:
        return float(rows[step - 1, c])
    return NEG_INF


def path_value(x_min: int, rows: np.ndarray, path: tuple[int, ...] | np.ndarray) -> float:
    """``R(p)`` accumulated in time order; ``-inf`` if the path leaves the field."""
    total = 0.0
    for t, x in enumerate(path):
        total += cell(x_min, rows, t + 1, int(x))
    return total


def pair_ok(lo: float, hi: float, a_start: int, a: tuple[int, ...], b_start: int, b: tuple[int, ...]) -> bool:
    """``(p_a, p_b) in F``: ``lo < b - a < hi`` at step 0 and at every step 1..L."""
    return all(lo < xb - xa < hi for xa, xb in zip((a_start, *a), (b_start, *b), strict=True))


def plan_problems(case: Case, paths: np.ndarray | list) -> list[str]:
    """Everything wrong with a joint lattice plan, checked from the raw data (empty if none)."""
    spec, rows, x_min = case.spec, case.rows, case.x_min
    paths = np.asarray(paths)
    n, L = len(case.positions), spec.lookahead
    errs = []
    if paths.shape != (n, L):
        return [f"paths have shape {paths.shape}, expected {(n, L)}"]
    full = np.concatenate([np.asarray(case.positions)[:, None], paths], axis=1)
    for v in range(n):
        for t in range(L):
            if int(full[v, t + 1] - full[v, t]) not in spec.controls:
                errs.append(f"vehicle {v} step {t + 1}: move {full[v, t + 1] - full[v, t]} is not a control")
            if not x_min <= full[v, t + 1] < x_min + rows.shape[1]:
                errs.append(f"vehicle {v} step {t + 1}: position {full[v, t + 1]} outside the field")
    for v in range(n - 1):
        for t in range(L + 1):
            gap = full[v + 1, t] - full[v, t]
            if not spec.min_separation < gap < spec.max_separation:
                errs.append(f"vehicles {v},{v + 1} step {t}: spacing {gap} outside the band")
    return errs


def plan_value(case: Case, paths: np.ndarray) -> float:
    """Team return of a joint lattice plan, recomputed from the field."""
    return sum(path_value(case.x_min, case.rows, tuple(int(x) for x in p)) for p in paths)


def index_paths(case: Case, choices: tuple[int, ...]) -> np.ndarray:
    """Positions of canonical path indices (decoded digit by digit, independently)."""
    base, L = len(case.spec.controls), case.spec.lookahead
    out = np.empty((len(choices), L), dtype=np.int64)
    for v, c in enumerate(choices):
        x = case.positions[v]
        for t in range(L):
            x += case.spec.controls[(int(c) // base**t) % base]
            out[v, t] = x
    return out


@dataclass(frozen=True)
class Reference:
    """Result of a reference algorithm: value, choices (canonical indices), extra info."""

    value: float
    choices: tuple[int, ...] | None
    leader: int | None = None
    waves: tuple[float, ...] | None = None
    sizes: tuple[int, ...] | None = None  # Algorithm 6.1: |C^(n)| per vehicle


class _Team:
    """Per-vehicle enumeration of a case: indices, positions, returns (``-inf`` outside)."""

    def __init__(self, case: Case) -> None:
        self.case = case
        self.paths = [enumerate_paths(case.spec, x) for x in case.positions]
        self.values = [[path_value(case.x_min, case.rows, p) for _, p in ps] for ps in self.paths]
        self.lo, self.hi = case.spec.min_separation, case.spec.max_separation

    def feasible_with(self, v: int, k: int, nb: int, kn: int) -> bool:
        """Path ``k`` of ``v`` and path ``kn`` of its neighbour ``nb`` (= v +- 1)."""
        c = self.case
        if nb == v - 1:
            return pair_ok(self.lo, self.hi, c.positions[nb], self.paths[nb][kn][1], c.positions[v], self.paths[v][k][1])
        return pair_ok(self.lo, self.hi, c.positions[v], self.paths[v][k][1], c.positions[nb], self.paths[nb][kn][1])

    def best(self, v: int, allowed: list[int]) -> int | None:
        """Best allowed path of ``v`` by value, smallest index among ties; ``None`` if none."""
        best_k = None
        for k in allowed:
            val = self.values[v][k]
            if val == NEG_INF:
                continue
            if best_k is None or val > self.values[v][best_k]:
                best_k = k
        return best_k

    def best_per_endpoint(self, v: int, allowed: list[int]) -> dict[int, int]:
        """``C``: endpoint -> best allowed path of ``v`` ending there (smallest index among ties)."""
        out: dict[int, int] = {}
        for k in allowed:
            val = self.values[v][k]
            if val == NEG_INF:
                continue
            e = self.paths[v][k][1][-1]
            if e not in out or val > self.values[v][out[e]]:
                out[e] = k
        return dict(sorted(out.items()))


def ref_optimum(case: Case) -> Reference:
    """Problem (6) by enumerating the joint space (numpy over the independent enumeration).

    Tie rule: lexicographically smallest ``(c_N, ..., c_1)``. ``choices=None`` if infeasible.
    """
    team = _Team(case)
    n = len(case.positions)
    size = int(np.prod([len(p) for p in team.paths], dtype=np.float64))
    assert size <= 5_000_000, f"ref_optimum is dense over the joint space: {size} plans is too many"
    vals = [np.asarray(v) for v in team.values]
    offs = [np.asarray([p for _, p in ps], dtype=np.int64) for ps in team.paths]
    full = [np.concatenate([np.full((o.shape[0], 1), x), o], axis=1) for o, x in zip(offs, case.positions)]
    total = vals[0].copy()
    for v in range(1, n):
        gap = full[v][None, :, :] - full[v - 1][:, None, :]
        ok = np.all((gap > team.lo) & (gap < team.hi), axis=2)  # (K_{v-1}, K_v)
        shape_prev = total.shape
        total = total[..., None] + vals[v].reshape((1,) * len(shape_prev) + (-1,))
        mask = ok.reshape((1,) * (len(shape_prev) - 1) + ok.shape)
        total = np.where(mask, total, NEG_INF)
    best = float(total.max()) if total.size else NEG_INF
    if best == NEG_INF:
        return Reference(NEG_INF, None)
    hits = np.argwhere(total == best)  # rows (c_1, ..., c_N)
    key = sorted(tuple(int(c) for c in reversed(h)) for h in hits)[0]
    return Reference(best, tuple(reversed(key)))


def ref_best_leader(case: Case) -> Reference:
    """Algorithm 5.1 read from the paper, on the enumeration.

    Leader ``m`` takes its best path; followers right of it their best path feasible with
    the left neighbour's, then followers left of it with the right neighbour's. A wave
    dies when a vehicle has no allowed path. Wave value: ``(R_m + ... + R_N) + (R_{m-1} +
    ... + R_1)``. Best wave, smaller leader on ties. ``choices=None`` if every wave dies.
    """
    team = _Team(case)
    n = len(case.positions)
    waves: list[float] = []
    plans: list[tuple[int, ...] | None] = []
    for m in range(n):
        ch: dict[int, int] = {}
        k = team.best(m, list(range(len(team.paths[m]))))
        alive = k is not None
        if alive:
            ch[m] = k
        order = [(v, v - 1) for v in range(m + 1, n)] + [(v, v + 1) for v in range(m - 1, -1, -1)]
        for v, nb in order:
            if not alive:
                break
            allowed = [kk for kk in range(len(team.paths[v])) if team.feasible_with(v, kk, nb, ch[nb])]
            k = team.best(v, allowed)
            if k is None:
                alive = False
            else:
                ch[v] = k
        if not alive:
            waves.append(NEG_INF)
            plans.append(None)
            continue
        right = 0.0
        for v in range(m, n):
            right += team.values[v][ch[v]]
        left = 0.0
        for v in range(m - 1, -1, -1):
            left += team.values[v][ch[v]]
        waves.append(left + right)
        plans.append(tuple(ch[v] for v in range(n)))
    best = max(waves)
    if best == NEG_INF:
        return Reference(NEG_INF, None, None, tuple(waves))
    m = waves.index(best)
    return Reference(best, plans[m], m, tuple(waves))


def ref_best_paths(case: Case) -> Reference:
    """Algorithm 6.1 read from the paper (steps 2b-2c), on the enumeration.

    ``C^(1)``: best path of vehicle 1 to each endpoint. For each later vehicle and each
    endpoint ``e``: over the kept paths ``i`` of the previous vehicle (ordered by
    endpoint), ``m_ie = mu_i + R(best path to e constrained by p_i)``; keep the first
    maximising ``i``. Finally the best endpoint of vehicle N (the smallest on ties), and
    walk back. ``choices=None`` if some vehicle keeps nothing.
    """
    team = _Team(case)
    n = len(case.positions)
    c1 = team.best_per_endpoint(0, list(range(len(team.paths[0]))))
    kept = list(c1.values())  # path index per kept row, rows by endpoint ascending
    mu = [team.values[0][k] for k in kept]
    hist: list[tuple[list[int], list[int]]] = [(kept, [])]
    for v in range(1, n):
        table: dict[int, list[tuple[float, int, int]]] = {}
        for row, kp in enumerate(kept):
            allowed = [kk for kk in range(len(team.paths[v])) if team.feasible_with(v, kk, v - 1, kp)]
            for e, k in team.best_per_endpoint(v, allowed).items():
                table.setdefault(e, []).append((mu[row] + team.values[v][k], row, k))
        new_kept, new_mu, arg = [], [], []
        for e in sorted(table):
            cands = table[e]
            top = max(c[0] for c in cands)
            val, row, k = next(c for c in cands if c[0] == top)  # first maximising row
            new_kept.append(k)
            new_mu.append(val)
            arg.append(row)
        kept, mu = new_kept, new_mu
        hist.append((kept, arg))
        if not kept:
            return Reference(NEG_INF, None)
    if not kept:
        return Reference(NEG_INF, None)
    sizes = tuple(len(h[0]) for h in hist)
    best = max(mu)
    row = mu.index(best)
    choices = []
    for v in range(n - 1, -1, -1):
        kept_v, arg_v = hist[v]
        choices.append(kept_v[row])
        if v > 0:
            row = arg_v[row]
    return Reference(best, tuple(reversed(choices)), sizes=sizes)


def ref_best_to_endpoints(
    case: Case, v: int, neighbour: tuple[int, tuple[int, ...], str] | None = None
) -> dict[int, tuple[float, int]]:
    """Algorithms 4.1 / 4.3 by enumeration: endpoint -> (value, smallest optimal index).

    ``neighbour = (start, path, side)`` constrains vehicle ``v``'s paths by a neighbour's
    path on the given side ("left": the neighbour is the predecessor).
    """
    spec = case.spec
    out: dict[int, tuple[float, int]] = {}
    start = case.positions[v]
    for idx, p in enumerate_paths(spec, start):
        val = path_value(case.x_min, case.rows, p)
        if val == NEG_INF:
            continue
        if neighbour is not None:
            ns, npath, side = neighbour
            lo, hi = spec.min_separation, spec.max_separation
            ok = pair_ok(lo, hi, ns, npath, start, p) if side == "left" else pair_ok(lo, hi, start, p, ns, npath)
            if not ok:
                continue
        e = p[-1]
        if e not in out or val > out[e][0]:
            out[e] = (val, idx)
    return out


# --------------------------------------------------------------------------- explicit sets


def random_explicit_sets(
    seed: int, n: int, metric: str
) -> tuple[list[tuple[np.ndarray, np.ndarray, np.ndarray]], float, float]:
    """Random explicit candidate data: per vehicle ``(samples, returns, endpoints)``, and a band.

    Lateral samples are integers drifting right along the chain; euclidean samples are
    integer points in the plane, so ``lo < ||d|| < hi`` with integer ``lo, hi`` is exact.
    Some returns are ``-inf`` (forbidden candidates).
    """
    rng = np.random.default_rng(seed)
    s = int(rng.integers(1, 4))
    lo, hi = (float(rng.integers(0, 2)), float(rng.integers(3, 6)))
    data = []
    for v in range(n):
        k = int(rng.integers(1, 9))
        if metric == "lateral":
            samples = 3 * v + rng.integers(-2, 3, size=(k, s))
        else:
            samples = np.stack([3 * v + rng.integers(-2, 3, size=(k, s)), rng.integers(-2, 3, size=(k, s))], axis=-1)
        returns = q64(rng, (k,))
        returns[rng.random(k) < 0.15] = NEG_INF
        endpoints = rng.integers(0, 3, size=k)
        data.append((samples.astype(np.float64), returns, endpoints.astype(np.int64)))
    return data, lo, hi


def explicit_pair_ok(a: np.ndarray, b: np.ndarray, lo: float, hi: float, metric: str) -> bool:
    """Independent separation check of two sample sequences (shape (S,) or (S, 2))."""
    for t in range(a.shape[0]):
        if metric == "lateral":
            if not lo < b[t] - a[t] < hi:
                return False
        else:
            d2 = float(np.sum((b[t] - a[t]) ** 2))
            if not lo * lo < d2 < hi * hi:
                return False
    return True


def explicit_optimum(
    data: list[tuple[np.ndarray, np.ndarray, np.ndarray]], lo: float, hi: float, metric: str
) -> Reference:
    """Brute force over explicit sets with :mod:`itertools`; tie rule as :func:`ref_optimum`."""
    best_val, best_key = NEG_INF, None
    for combo in itertools.product(*(range(d[1].shape[0]) for d in data)):
        if any(d[1][c] == NEG_INF for d, c in zip(data, combo)):
            continue
        if not all(
            explicit_pair_ok(data[v][0][combo[v]], data[v + 1][0][combo[v + 1]], lo, hi, metric)
            for v in range(len(data) - 1)
        ):
            continue
        val = 0.0
        for d, c in zip(data, combo):
            val += float(d[1][c])
        key = tuple(reversed(combo))
        if val > best_val or (val == best_val and best_key is not None and key < best_key):
            best_val, best_key = val, key
    if best_key is None:
        return Reference(NEG_INF, None)
    return Reference(best_val, tuple(reversed(best_key)))


def assert_plan_ok(case: Case, plan) -> None:  # noqa: ANN001 - a planners.Plan
    """A lattice :class:`planners.Plan` is feasible and worth what it says, checked independently.

    Feasible: spacing strictly inside the band at every step including step 0, every
    position inside the field, consecutive steps differ by a control. Its ``paths`` are
    the canonical paths of its ``choices``, and ``team_return`` equals the return
    recomputed from the field.
    """
    assert plan.paths is not None
    errs = plan_problems(case, plan.paths)
    assert not errs, f"infeasible plan {plan.paths.tolist()} for {case!r}: {errs}"
    np.testing.assert_array_equal(index_paths(case, plan.choices), plan.paths)
    assert plan.team_return == plan_value(case, plan.paths)
    assert plan.elapsed_s >= 0.0
