"""Distances from points to segments and polylines; which targets a path senses.

A target is sensed by a UAV whose path comes within a horizontal distance ``w / 2`` of it
(paper Section 2, Example 2).  All functions are vectorised over points and segments.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = [
    "path_length",
    "path_lengths",
    "point_polyline_distance",
    "point_segment_distance",
    "polylines_distance",
    "sensed_by_polyline",
    "sensed_by_polylines",
]

Array = npt.NDArray[np.float64]


def point_segment_distance(points: npt.ArrayLike, a: npt.ArrayLike, b: npt.ArrayLike) -> Array:
    """Euclidean distance from every point to every segment ``[a_j, b_j]``.

    Parameters
    ----------
    points : array_like, shape (P, 2)
    a, b : array_like, shape (E, 2)
        Segment end points; a degenerate segment (``a_j == b_j``) is a point.

    Returns
    -------
    numpy.ndarray, shape (P, E)
        ``d[p, j] = min over u in [0, 1] of |points[p] - (a_j + u (b_j - a_j))|``.

    Notes
    -----
    O(P E) time and memory.  Used for sensing (paper Section 2, Example 2) and for
    threat-radius clearance of graph edges.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    ab = b - a  # (E, 2)
    den = np.einsum("ij,ij->i", ab, ab)  # (E,)
    ap = p[:, None, :] - a[None, :, :]  # (P, E, 2)
    num = np.einsum("pej,ej->pe", ap, ab)
    safe = np.where(den > 0, den, 1.0)
    u = np.clip(np.where(den > 0, num / safe, 0.0), 0.0, 1.0)
    diff = ap - u[:, :, None] * ab[None, :, :]
    return np.sqrt(np.einsum("pej,pej->pe", diff, diff))


def point_polyline_distance(points: npt.ArrayLike, polyline: npt.ArrayLike) -> Array:
    """Distance from every point to a polyline.

    Parameters
    ----------
    points : array_like, shape (P, 2)
    polyline : array_like, shape (m, 2)
        Waypoints, ``m >= 1`` (one waypoint is a point).

    Returns
    -------
    numpy.ndarray, shape (P,)

    Notes
    -----
    O(P m).  Paper Section 2, Example 2 (sensor footprint).
    """
    line = np.asarray(polyline, dtype=np.float64).reshape(-1, 2)
    if line.shape[0] == 0:
        raise ValueError("polyline: needs at least one waypoint")
    if line.shape[0] == 1:
        line = np.vstack([line, line])
    d = point_segment_distance(points, line[:-1], line[1:])
    return d.min(axis=1) if d.shape[0] else np.zeros(0)


def polylines_distance(points: npt.ArrayLike, polylines: Sequence[npt.ArrayLike]) -> Array:
    """Distance from every point to each of several polylines, in one vectorised pass.

    Parameters
    ----------
    points : array_like, shape (P, 2)
    polylines : sequence of K array_like, shape (m_i, 2), ``m_i >= 2``

    Returns
    -------
    numpy.ndarray, shape (K, P)
        ``d[i, p]`` is the distance from point p to polyline i.

    Notes
    -----
    O(P sum_i m_i): all segments are stacked and reduced per polyline with
    ``numpy.minimum.reduceat``.  Paper Section 2, Example 2.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    lines = [np.asarray(q, dtype=np.float64).reshape(-1, 2) for q in polylines]
    if not lines:
        return np.zeros((0, pts.shape[0]))
    if any(q.shape[0] < 2 for q in lines):
        raise ValueError("polylines: every polyline needs at least two waypoints")
    a = np.vstack([q[:-1] for q in lines])
    b = np.vstack([q[1:] for q in lines])
    if pts.shape[0] == 0:
        return np.zeros((len(lines), 0))
    counts = np.array([q.shape[0] - 1 for q in lines])
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    d = point_segment_distance(pts, a, b)  # (P, total segments)
    return np.minimum.reduceat(d, offsets, axis=1).T


def sensed_by_polyline(targets: npt.ArrayLike, polyline: npt.ArrayLike, width: float) -> npt.NDArray[np.bool_]:
    """Targets within ``width / 2`` of a polyline (closed footprint).

    Parameters
    ----------
    targets : array_like, shape (M, 2)
    polyline : array_like, shape (m, 2)
    width : float
        Sensor footprint width ``w``.

    Returns
    -------
    numpy.ndarray of bool, shape (M,)

    Notes
    -----
    O(M m).  Paper Section 2, Example 2: "within a horizontal distance of w/2".
    """
    return point_polyline_distance(targets, polyline) <= width / 2.0


def sensed_by_polylines(
    targets: npt.ArrayLike, polylines: Sequence[npt.ArrayLike], width: float
) -> npt.NDArray[np.bool_]:
    """Vectorised :func:`sensed_by_polyline` over K polylines.

    Returns
    -------
    numpy.ndarray of bool, shape (K, M)

    Notes
    -----
    O(M sum_i m_i).  Paper Section 2, Example 2.
    """
    return polylines_distance(targets, polylines) <= width / 2.0


def path_length(polyline: npt.ArrayLike) -> float:
    """Euclidean length of a polyline (sum of its segment lengths).

    Notes
    -----
    O(m).  The secondary objective of paper Section 2, Example 2.
    """
    line = np.asarray(polyline, dtype=np.float64).reshape(-1, 2)
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())


def path_lengths(polylines: Sequence[npt.ArrayLike]) -> Array:
    """:func:`path_length` of each polyline, shape (K,).

    Notes
    -----
    O(sum_i m_i).
    """
    return np.array([path_length(q) for q in polylines], dtype=np.float64)
