"""The exact lexicographic return: round trips, team sums, and strict target-first order."""

from __future__ import annotations

import numpy as np
import pytest

from planners.plane.returns import (
    LENGTH_BASE,
    MAX_TEAM,
    decode_return,
    encode_return,
    max_length_mm,
    max_targets,
)

pytestmark = pytest.mark.unit


def test_constants():
    assert LENGTH_BASE == 2**34 and MAX_TEAM == 2**10
    assert max_length_mm(1) == 2**34 and max_length_mm(MAX_TEAM) == 2**24
    assert MAX_TEAM * max_targets(MAX_TEAM) * LENGTH_BASE < 2**53
    assert 3 * max_targets(3) * LENGTH_BASE < 2**53 <= 3 * (max_targets(3) + 1) * LENGTH_BASE


@pytest.mark.parametrize("seed", range(10))
def test_round_trip(seed):
    rng = np.random.default_rng(seed)
    t = rng.integers(0, 500, size=200)
    km = rng.uniform(0, 50, size=200)
    km[:3] = [0.0, 1e-7, 49.9999995]
    r = encode_return(t, km, team_size=3)
    assert r.dtype == np.float64 and np.all(r == np.rint(r))
    t2, km2 = decode_return(r)
    assert np.array_equal(t2, t)
    assert np.array_equal(np.rint(km2 * 1e6), np.rint(km * 1e6))
    assert np.all(np.abs(km2 - km) <= 5e-7)


@pytest.mark.parametrize("n", [1, 2, 3, 7, 64, MAX_TEAM])
def test_team_sums_exact_and_lexicographic(n):
    rng = np.random.default_rng(n)
    tcap, lcap = max_targets(n), max_length_mm(n) - 1
    for _ in range(200):
        ta = rng.integers(0, tcap + 1, size=n)
        tb = rng.integers(0, tcap + 1, size=n)
        la = rng.integers(0, lcap + 1, size=n)
        lb = rng.integers(0, lcap + 1, size=n)
        ra = encode_return(ta, la / 1e6, team_size=n)
        rb = encode_return(tb, lb / 1e6, team_size=n)
        # chain-order float accumulation equals the exact integer sum
        sa, sb = 0.0, 0.0
        for x in ra:
            sa += x
        for x in rb:
            sb += x
        ia = int(ta.sum()) * LENGTH_BASE - int(la.sum())
        ib = int(tb.sum()) * LENGTH_BASE - int(lb.sum())
        assert sa == ia and sb == ib
        key_a, key_b = (int(ta.sum()), -int(la.sum())), (int(tb.sum()), -int(lb.sum()))
        assert (sa > sb) == (key_a > key_b) and (sa == sb) == (key_a == key_b)
        dt, dl = decode_return(sa)
        assert int(dt) == ta.sum() and round(float(dl) * 1e6) == la.sum()


@pytest.mark.parametrize("n", [1, 3, MAX_TEAM])
def test_one_more_target_beats_any_length(n):
    cap = max_length_mm(n) - 1
    # team A: one more target in total but every path at the length cap; team B: zero length
    ra = encode_return(np.r_[1, np.zeros(n - 1, dtype=int)], np.full(n, cap / 1e6), team_size=n)
    rb = encode_return(np.zeros(n, dtype=int), np.zeros(n), team_size=n)
    sa = float(np.sum(ra))
    assert sa > float(np.sum(rb))
    # same targets: shorter wins by exactly one millimetre
    r1 = encode_return([4, 5], [10.000001, 3.0], team_size=2).sum()
    r2 = encode_return([4, 5], [10.000002, 3.0], team_size=2).sum()
    assert r1 - r2 == 1.0


def test_caps_are_enforced():
    with pytest.raises(ValueError, match="^length: "):
        encode_return(1, max_length_mm(3) / 1e6, team_size=3)
    with pytest.raises(ValueError, match="^length: "):
        encode_return(1, -1.0)
    with pytest.raises(ValueError, match="^length: "):
        encode_return(1, np.nan)
    with pytest.raises(ValueError, match="^targets: "):
        encode_return(max_targets(3) + 1, 1.0, team_size=3)
    with pytest.raises(ValueError, match="^targets: "):
        encode_return(1.5, 1.0)
    with pytest.raises(ValueError, match="^targets: "):
        encode_return(-1, 1.0)
    with pytest.raises(ValueError, match="^team_size: "):
        encode_return(1, 1.0, team_size=MAX_TEAM + 1)
    with pytest.raises(ValueError, match="^returns: "):
        decode_return(0.5)
    with pytest.raises(ValueError, match="^returns: "):
        decode_return(np.inf)
