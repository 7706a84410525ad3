"""Saved pair sets (the coordinator builds them once, agents load them) equal built ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planners import LatticeSpec, ProblemError
from planners import lattice as lat


@pytest.fixture(autouse=True)
def _fresh_caches():
    lat._PRELOADED.clear()
    lat._PAIR_DIRS.clear()
    lat._spacing_pairs_cached.cache_clear()
    yield
    lat._PRELOADED.clear()
    lat._PAIR_DIRS.clear()
    lat._spacing_pairs_cached.cache_clear()


@pytest.mark.parametrize("spec", [LatticeSpec(lookahead=3), LatticeSpec((-1, 0, 1), 4, 0.5, 4.5)])
def test_saved_pairs_equal_built_pairs(tmp_path: Path, spec: LatticeSpec) -> None:
    built = {d: lat.spacing_pairs(spec, d) for d in lat.band_spacings(spec)}
    files = lat.save_spacing_pairs(spec, tmp_path)
    assert len(files) == len(built) == len(lat.band_spacings(spec)) > 0
    lat._spacing_pairs_cached.cache_clear()
    assert lat.load_spacing_pairs(spec, tmp_path) == len(files)
    for d, ps in built.items():
        got = lat.spacing_pairs(spec, d)
        assert got is not ps  # it came from the file
        assert np.array_equal(got.indptr, ps.indptr) and np.array_equal(got.pred, ps.pred)
        assert np.array_equal(got.dense(), ps.dense())
    assert lat._spacing_pairs_cached.cache_info().currsize == 0


def test_files_of_another_spec_are_ignored_and_corrupt_ones_refused(tmp_path: Path) -> None:
    a, b = LatticeSpec(lookahead=3), LatticeSpec(lookahead=3, max_separation=6)
    lat.save_spacing_pairs(a, tmp_path)
    lat.load_spacing_pairs(b, tmp_path)
    ps = lat.spacing_pairs(b, 3)  # another band: built, not loaded from a's file
    assert np.array_equal(ps.dense(), lat._spacing_pairs_cached(*lat._pairs_key(b, 3)).dense())
    f = tmp_path / "pairs_3.npz"
    data = dict(np.load(f))
    data["pred"] = data["pred"][::-1].copy()
    np.savez(f, **data)
    lat._PRELOADED.clear()
    lat.load_spacing_pairs(a, tmp_path)
    with pytest.raises(ProblemError, match="not a valid pair set"):
        lat.spacing_pairs(a, 3)
