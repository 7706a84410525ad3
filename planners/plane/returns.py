"""Exact lexicographic return encoding for the plane world (paper Example 2).

The paper ranks a joint plan first by the number of targets sensed (summed over the
team, a target seen by several UAVs counting once per UAV) and second by total path
length, shorter winning ties.  The generic planners maximise a sum of scalar returns, so
the pair ``(targets, length)`` is packed into one integer-valued ``float64``::

    return = targets * LENGTH_BASE - round(length_km * 1e6),     LENGTH_BASE = 2**34

i.e. the length is counted in whole millimetres.  For a team of ``N`` vehicles
(``N <= MAX_TEAM = 2**10``) the encoding is exact when

* every path is shorter than ``LENGTH_BASE / N`` mm (17 179 km / N: 5 726 km for N = 3,
  16.7 km at N = 1024), so the team's summed millimetres stay below ``LENGTH_BASE`` and
  one more target always outweighs any length difference;
* every vehicle senses fewer than ``2**19 / N`` targets, so every partial sum over the
  team is an integer of magnitude below ``2**53`` and float64 sums and comparisons are
  exact.

:func:`encode_return` checks both for the ``team_size`` it is given.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "LENGTH_BASE",
    "MAX_TEAM",
    "decode_return",
    "encode_return",
    "length_to_mm",
    "max_length_mm",
    "max_targets",
]

#: Largest team for which the encoding is exact (``2**10``).
MAX_TEAM: int = 2**10
#: Weight of one sensed target, in millimetres of path (``2**34``).
LENGTH_BASE: int = 2**34
_EXACT = 2**53


def _team(team_size: int) -> int:
    if isinstance(team_size, bool) or not isinstance(team_size, (int, np.integer)):
        raise ValueError(f"team_size: expected an integer, got {team_size!r}")
    if not 1 <= int(team_size) <= MAX_TEAM:
        raise ValueError(f"team_size: must lie in [1, {MAX_TEAM}], got {team_size}")
    return int(team_size)


def max_length_mm(team_size: int) -> int:
    """Exclusive cap on one vehicle's path length (mm) for an exact team of `team_size`.

    Notes
    -----
    O(1).  ``ceil(LENGTH_BASE / team_size)``: then ``team_size`` lengths each at most
    one below it sum to less than ``LENGTH_BASE``.
    """
    n = _team(team_size)
    return -(-LENGTH_BASE // n)


def max_targets(team_size: int) -> int:
    """Largest per-vehicle target count that keeps a team of `team_size` exact.

    Notes
    -----
    O(1).  The largest ``t`` with ``team_size * t * LENGTH_BASE < 2**53``.
    """
    n = _team(team_size)
    return (_EXACT // LENGTH_BASE - 1) // n


def length_to_mm(length_km: npt.ArrayLike, *, team_size: int = 1) -> npt.NDArray[np.float64]:
    """Round path lengths in kilometres to whole millimetres.

    Parameters
    ----------
    length_km : array_like of float
        Non-negative lengths in km.
    team_size : int
        Team size the lengths will be summed over (sets the cap).

    Returns
    -------
    numpy.ndarray of float64
        ``numpy.rint(length_km * 1e6)`` (integer-valued; half-way cases round to even).

    Raises
    ------
    ValueError
        Message starting ``"length:"`` if a length is negative, not finite, or not below
        ``max_length_mm(team_size)``.

    Notes
    -----
    O(n) for n lengths.  Part of the Example 2 objective (paper Section 2).
    """
    cap = max_length_mm(team_size)
    km = np.asarray(length_km, dtype=np.float64)
    if not np.all(np.isfinite(km)) or np.any(km < 0):
        raise ValueError("length: path lengths must be finite and non-negative")
    mm = np.rint(km * 1e6)
    if np.any(mm >= cap):
        raise ValueError(
            f"length: a path of {float(np.max(km)):.6f} km reaches the exact-encoding cap of "
            f"{cap / 1e6} km per vehicle for a team of {team_size}"
        )
    return mm


def encode_return(
    targets: npt.ArrayLike, length_km: npt.ArrayLike, *, team_size: int = 1
) -> npt.NDArray[np.float64]:
    """Pack (targets sensed, path length) into one exact lexicographic return.

    Parameters
    ----------
    targets : array_like of int
        Targets sensed by one vehicle's path, ``0 <= targets <= max_targets(team_size)``.
    length_km : array_like of float
        The path's length in km, below ``max_length_mm(team_size) / 1e6``; broadcast with
        `targets`.
    team_size : int
        Number of vehicles whose returns will be summed (1 .. ``MAX_TEAM``).

    Returns
    -------
    numpy.ndarray of float64
        ``targets * LENGTH_BASE - round(length_km * 1e6)``, integer-valued.

    Raises
    ------
    ValueError
        Message naming ``targets``, ``length`` or ``team_size`` if a value is outside its
        cap.

    Notes
    -----
    O(n).  For a team of `team_size` vehicles the sum of these returns is exact in
    float64, and team A beats team B (larger sum) if and only if A senses more targets,
    or the same number with a shorter total length in millimetres (the lexicographic
    objective of paper Section 2, Example 2).  Invert with :func:`decode_return`.
    """
    cap = max_targets(team_size)
    t = np.asarray(targets)
    if t.dtype.kind not in "iu" and not (
        t.dtype.kind == "f" and np.all(np.isfinite(t)) and np.all(t == np.rint(t))
    ):
        raise ValueError("targets: target counts must be integers")
    t = t.astype(np.float64)
    if np.any(t < 0) or np.any(t > cap):
        raise ValueError(f"targets: target counts must lie in [0, {cap}] for a team of {team_size}")
    mm = length_to_mm(length_km, team_size=team_size)
    return t * float(LENGTH_BASE) - mm


def decode_return(
    returns: npt.ArrayLike,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Invert :func:`encode_return`, for one vehicle or for a team sum.

    Parameters
    ----------
    returns : array_like of float
        Values produced by :func:`encode_return`, or sums of such values over a team
        within the caps.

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
