"""Exact lexicographic return encoding for the plane world (paper Example 2).

The paper ranks a joint plan first by the number of targets sensed (summed over the
team, a target seen by several UAVs counting once per UAV) and second by total path
length, shorter winning ties.  The generic planners maximise a sum of scalar returns, so
the pair ``(targets, length)`` is packed into one integer-valued ``float64``::

    return = targets * LENGTH_BASE - round(length_km * 1e6)

i.e. the length is counted in whole millimetres.  With the per-vehicle caps below, every
partial sum over a team of at most :data:`MAX_TEAM` vehicles is an integer of magnitude
below ``2**53``, so float64 additions and comparisons are exact, and the summed
millimetres stay below :data:`LENGTH_BASE`, so one more target always outweighs any
length difference.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "LENGTH_BASE",
    "MAX_LENGTH_MM",
    "MAX_TARGETS",
    "MAX_TEAM",
    "decode_return",
    "encode_return",
    "length_to_mm",
]

#: Team size for which exactness is guaranteed (``2**10``).
MAX_TEAM: int = 2**10
#: Weight of one sensed target, in millimetres (``2**35``).
LENGTH_BASE: int = 2**35
#: Exclusive cap on one vehicle's path length in millimetres (``2**25`` mm = 33.554432 km),
#: so that ``MAX_TEAM * MAX_LENGTH_MM == LENGTH_BASE``.
MAX_LENGTH_MM: int = LENGTH_BASE // MAX_TEAM
#: Cap on the targets one vehicle can sense (``2**8 - 1``), so that
#: ``MAX_TEAM * MAX_TARGETS * LENGTH_BASE < 2**53``.
MAX_TARGETS: int = 2**8 - 1


def length_to_mm(length_km: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Round path lengths in kilometres to whole millimetres.

    Parameters
    ----------
    length_km : array_like of float
        Non-negative lengths in km.

    Returns
    -------
    numpy.ndarray of float64
        ``numpy.rint(length_km * 1e6)`` (integer-valued; half-way cases round to even).

    Raises
    ------
    ValueError
        Message starting ``"length:"`` if a length is negative, not finite, or not below
        :data:`MAX_LENGTH_MM` mm.

    Notes
    -----
    O(n) for n lengths.  Part of the Example 2 objective (paper Section 2).
    """
    km = np.asarray(length_km, dtype=np.float64)
    if not np.all(np.isfinite(km)) or np.any(km < 0):
        raise ValueError("length: path lengths must be finite and non-negative")
    mm = np.rint(km * 1e6)
    if np.any(mm >= MAX_LENGTH_MM):
        raise ValueError(
            f"length: a path of {float(np.max(km)):.6f} km reaches the exact-encoding cap of "
            f"{MAX_LENGTH_MM / 1e6} km per vehicle"
        )
    return mm


def encode_return(targets: npt.ArrayLike, length_km: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Pack (targets sensed, path length) into one exact lexicographic return.

    Parameters
    ----------
    targets : array_like of int
        Targets sensed by one vehicle's path, ``0 <= targets <= MAX_TARGETS``.
    length_km : array_like of float
        The path's length in km, below ``MAX_LENGTH_MM / 1e6`` km; broadcast with
        `targets`.

    Returns
    -------
    numpy.ndarray of float64
        ``targets * LENGTH_BASE - round(length_km * 1e6)``, integer-valued.

    Raises
    ------
    ValueError
        Message naming ``targets`` or ``length`` if a value is outside its cap.

    Notes
    -----
    O(n).  For any team of at most ``MAX_TEAM`` vehicles the sum of these returns is
    exact in float64, and team A beats team B (larger sum) if and only if A senses more
    targets, or the same number with a shorter total length in millimetres (the
    lexicographic objective of paper Section 2, Example 2).  Invert with
    :func:`decode_return`.
    """
    t = np.asarray(targets)
    if t.dtype.kind not in "iu" and not (
        t.dtype.kind == "f" and np.all(np.isfinite(t)) and np.all(t == np.rint(t))
    ):
        raise ValueError("targets: target counts must be integers")
    t = t.astype(np.float64)
    if np.any(t < 0) or np.any(t > MAX_TARGETS):
        raise ValueError(f"targets: target counts must lie in [0, {MAX_TARGETS}]")
    mm = length_to_mm(length_km)
    return t * float(LENGTH_BASE) - mm


def decode_return(
    returns: npt.ArrayLike,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Invert :func:`encode_return`, for one vehicle or for a team sum.

    Parameters
    ----------
    returns : array_like of float
        Values produced by :func:`encode_return`, or sums of such values over a team of at
        most ``MAX_TEAM`` vehicles.

    Returns
    -------
    targets : numpy.ndarray of int64
        ``ceil(returns / LENGTH_BASE)``: the (summed) targets sensed.
    length_km : numpy.ndarray of float64
        ``(targets * LENGTH_BASE - returns) / 1e6``: the (summed) length, rounded to mm.

    Raises
    ------
    ValueError
        Message starting ``"returns:"`` if a value is not a finite integer.

    Notes
    -----
    O(n).  Correct because the summed millimetres ``L`` satisfy ``0 <= L < LENGTH_BASE``,
    so ``returns = T * LENGTH_BASE - L`` determines ``T = ceil(returns / LENGTH_BASE)``;
    division by a power of two is exact in float64.  Paper Section 2, Example 2.
    """
    r = np.asarray(returns, dtype=np.float64)
    if not np.all(np.isfinite(r)) or np.any(r != np.rint(r)):
        raise ValueError("returns: encoded returns must be finite integers")
    t = np.ceil(r / float(LENGTH_BASE))
    mm = t * float(LENGTH_BASE) - r
    return t.astype(np.int64), mm / 1e6
