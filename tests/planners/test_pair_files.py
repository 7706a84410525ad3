"""Saved pair sets (the coordinator builds them once, agents load them) equal built ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planners import LatticeSpec, ProblemError
from planners import lattice as lat

pytestmark = pytest.mark.unit


@pytest.fixture(autouse=True)
def _fresh_caches():
    lat._PRELOADED.clear()
    lat._PAIR_DIRS.clear()
    lat._CHECKED.clear()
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
    f = tmp_path / "pairs_3_pred.npy"
    np.save(f, np.load(f)[::-1].copy())
    lat._PRELOADED.clear()
    lat.load_spacing_pairs(a, tmp_path)
    with pytest.raises(ProblemError, match="not a valid pair set"):
        lat.spacing_pairs(a, 3)


def test_loaded_spacings_stay_within_the_byte_budget_and_evicted_ones_read_back_equal(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spec = LatticeSpec((-1, 0, 1), 4, 0.5, 5.5)  # spacings 1..5
    built = {d: lat.spacing_pairs(spec, d) for d in lat.band_spacings(spec)}
    assert len(built) == 5
    lat.save_spacing_pairs(spec, tmp_path)
    lat._spacing_pairs_cached.cache_clear()
    lat.load_spacing_pairs(spec, tmp_path)
    size = {d: ps.indptr.nbytes + 4 * ps.nnz for d, ps in built.items()}  # files hold int32
    monkeypatch.setattr(lat, "MAX_LOADED_BYTES", size[1] + size[2] + 1)  # about two at once
    for d in [1, 2, 3, 1, 5, 2, 4, 4, 1]:
        got = lat.spacing_pairs(spec, d)
        assert np.array_equal(got.indptr, built[d].indptr) and np.array_equal(got.pred, built[d].pred)
        held = sum(size[k[-1]] for k in lat._PRELOADED)
        assert len(lat._PRELOADED) == 1 or held <= lat.MAX_LOADED_BYTES
        assert 1 <= len(lat._PRELOADED) < 5
        assert got._succ is None  # the successor array is not held
        assert isinstance(got.pred, np.memmap) and got.pred.dtype == np.int32  # mapped, not read
    assert np.array_equal(got.succ, built[1].succ)  # but built when asked
    assert lat._spacing_pairs_cached.cache_info().currsize == 0
    assert len(lat._CHECKED) == 5  # every file checked once, re-reads not re-checked


def test_a_row_out_of_order_is_refused_even_after_the_file_was_checked(tmp_path: Path) -> None:
    spec = LatticeSpec(lookahead=3)
    lat.save_spacing_pairs(spec, tmp_path)
    lat.load_spacing_pairs(spec, tmp_path)
    ps = lat.spacing_pairs(spec, 2)
    row = int(np.argmax(np.diff(ps.indptr) >= 2))
    i = int(ps.indptr[row])
    pred = np.load(tmp_path / "pairs_2_pred.npy")
    pred[[i, i + 1]] = pred[[i + 1, i]]  # still in range, rows intact
    np.save(tmp_path / "pairs_2_pred.npy", pred)
    lat._PRELOADED.clear()
    with pytest.raises(ProblemError, match="not a valid pair set"):
        lat.spacing_pairs(spec, 2)


def test_a_missing_or_truncated_pred_file_is_refused_or_built(tmp_path: Path) -> None:
    spec = LatticeSpec(lookahead=3)
    lat.save_spacing_pairs(spec, tmp_path)
    lat.load_spacing_pairs(spec, tmp_path)
    (tmp_path / "pairs_2_pred.npy").unlink()
    built = lat._spacing_pairs_cached(*lat._pairs_key(spec, 2))
    assert lat.spacing_pairs(spec, 2) is built  # no file: built here
    f = tmp_path / "pairs_3_pred.npy"
    f.write_bytes(f.read_bytes()[:-16])
    with pytest.raises(ProblemError):
        lat.spacing_pairs(spec, 3)
