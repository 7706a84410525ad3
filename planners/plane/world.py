"""The plane world of the paper's Example 2: threats, targets and a UAV team in a rectangle.

A :class:`PlaneWorld` is an immutable, validated scenario.  :func:`random_world` draws a
seeded scenario resembling the paper's Figure 3, and :func:`world_from_mapping` builds one
from plain data (for example a parsed TOML scenario file).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from planners.plane.returns import MAX_TEAM, max_targets

__all__ = [
    "EDGE_TOLERANCE",
    "PlaneWorld",
    "PlaneWorldError",
    "random_world",
    "world_from_mapping",
]

#: Absolute tolerance (km) for "lies on the start / goal edge" and "inside the area".
EDGE_TOLERANCE: float = 1e-9


class PlaneWorldError(ValueError):
    """Invalid plane-world input; the message starts with the offending key and a colon."""


def _fail(key: str, message: str) -> PlaneWorldError:
    return PlaneWorldError(f"{key}: {message}")


def _points(key: str, value: Any, *, allow_empty: bool) -> npt.NDArray[np.float64]:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise _fail(key, f"expected an array of (x, y) points ({exc})") from None
    if arr.size == 0 and allow_empty:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise _fail(key, f"expected shape (n, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise _fail(key, "all coordinates must be finite")
    arr.setflags(write=False)
    return arr


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool):
        raise _fail(key, "expected a number, got a boolean")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise _fail(key, f"expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise _fail(key, f"must be finite, got {value!r}")
    return x


def _integer(key: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise _fail(key, f"expected an integer, got {value!r}")
    if int(value) < minimum:
        raise _fail(key, f"must be at least {minimum}, got {value}")
    return int(value)


def _outside(points: npt.NDArray[np.float64], area: tuple[float, float, float, float]) -> int:
    """Index of the first point outside the closed area, or -1."""
    x0, x1, y0, y1 = area
    t = EDGE_TOLERANCE
    bad = (
        (points[:, 0] < x0 - t)
        | (points[:, 0] > x1 + t)
        | (points[:, 1] < y0 - t)
        | (points[:, 1] > y1 + t)
    )
    idx = np.flatnonzero(bad)
    return int(idx[0]) if idx.size else -1


@dataclass(frozen=True, eq=False)
class PlaneWorld:
    """A validated Example 2 scenario (all lengths in km).

    Parameters
    ----------
    area : tuple of float
        ``(x_min, x_max, y_min, y_max)`` with ``x_min < x_max`` and ``y_min < y_max``.
    threats : array_like, shape (T, 2)
        Threat centres inside the area, ``T >= 2``, pairwise distinct.
    targets : array_like, shape (M, 2)
        Target positions inside the area; at most ``max_targets(N)`` (``2**19 / N``) so
        that the team's encoded return stays exact.
    starts : array_like, shape (N, 2)
        UAV start positions on the bottom edge ``y = y_min``, strictly increasing in x
        (the paper's ordering ``x_1 < ... < x_N``), ``1 <= N <= 1024``.
    threat_radii : array_like, shape (T,), optional
        Keep-out radius of each threat, ``>= 0`` (0, the default, is a point threat).
    goals : array_like, shape (N, 2), optional
        Goal positions on the top edge ``y = y_max``; default straight across,
        ``(x_start, y_max)``.
    sensor_width : float
        Sensor footprint width ``w``; a target within ``w / 2`` of a path is sensed.
    min_separation, max_separation : float
        ``A_lo`` (collision) and ``A_hi`` (communication) bounds on the distance of
        adjacent UAVs at every common sample, ``0 <= A_lo < A_hi``.
    k : int
        Candidate paths per UAV, ``k >= 1``.
    threat_weight : float
        ``lambda`` in the edge cost ``(1 - lambda) * length + lambda * exposure``,
        ``0 <= lambda <= 1``.
    samples : int
        Common time instants ``S >= 2`` at which every path is sampled.

    Raises
    ------
    PlaneWorldError
        On invalid input; the message starts with the key, e.g. ``"targets: ..."``.
        Starts or goals inside a threat's radius are rejected too.

    Notes
    -----
    Validation is O(N T + M).  Arrays are copied to read-only float64.  Instances compare
    equal when all fields are equal.  Paper Section 2, Example 2 (Figure 3).
    """

    area: tuple[float, float, float, float]
    threats: npt.NDArray[np.float64]
    targets: npt.NDArray[np.float64]
    starts: npt.NDArray[np.float64]
    threat_radii: npt.NDArray[np.float64] = field(default=None)  # type: ignore[arg-type]
    goals: npt.NDArray[np.float64] = field(default=None)  # type: ignore[arg-type]
    sensor_width: float = 1.0
    min_separation: float = 0.2
    max_separation: float = 2.0
    k: int = 50
    threat_weight: float = 0.5
    samples: int = 101

    def __post_init__(self) -> None:
        put = object.__setattr__
        # area
        try:
            raw = tuple(self.area)
        except TypeError:
            raise _fail("area", "expected (x_min, x_max, y_min, y_max)") from None
        if len(raw) != 4:
            raise _fail("area", f"expected 4 numbers (x_min, x_max, y_min, y_max), got {len(raw)}")
        x_lo, x_hi, y_lo, y_hi = (_number("area", v) for v in raw)
        area = (x_lo, x_hi, y_lo, y_hi)
        if not (area[0] < area[1] and area[2] < area[3]):
            raise _fail("area", f"need x_min < x_max and y_min < y_max, got {area}")
        put(self, "area", area)
        x0, x1, y0, y1 = area

        threats = _points("threats", self.threats, allow_empty=True)
        if threats.shape[0] < 2:
            raise _fail("threats", f"at least two threats are needed, got {threats.shape[0]}")
        i = _outside(threats, area)
        if i >= 0:
            raise _fail("threats", f"threat {i} at {tuple(threats[i])} lies outside the area {area}")
        if np.unique(threats, axis=0).shape[0] != threats.shape[0]:
            raise _fail("threats", "threat positions must be pairwise distinct")
        put(self, "threats", threats)

        if self.threat_radii is None:
            radii = np.zeros(threats.shape[0])
        else:
            try:
                radii = np.array(self.threat_radii, dtype=np.float64)
            except (TypeError, ValueError):
                raise _fail("threat_radii", "expected an array of numbers") from None
            if radii.ndim == 0:
                radii = np.full(threats.shape[0], float(radii))
        if radii.shape != (threats.shape[0],):
            raise _fail("threat_radii", f"expected shape ({threats.shape[0]},), got {radii.shape}")
        if not np.all(np.isfinite(radii)) or np.any(radii < 0):
            raise _fail("threat_radii", "radii must be finite and non-negative")
        radii.setflags(write=False)
        put(self, "threat_radii", radii)

        targets = _points("targets", self.targets, allow_empty=True)
        i = _outside(targets, area)
        if i >= 0:
            raise _fail("targets", f"target {i} at {tuple(targets[i])} lies outside the area {area}")
        put(self, "targets", targets)

        starts = _points("starts", self.starts, allow_empty=True)
        if not 1 <= starts.shape[0] <= MAX_TEAM:
            raise _fail("starts", f"between 1 and {MAX_TEAM} UAV starts are needed, got {starts.shape[0]}")
        cap = max_targets(starts.shape[0])
        if targets.shape[0] > cap:
            uavs = "1 UAV" if starts.shape[0] == 1 else f"{starts.shape[0]} UAVs"
            raise _fail("targets", f"at most {cap} targets for {uavs} (exact return encoding)")
        i = _outside(starts, area)
        if i >= 0:
            raise _fail("starts", f"start {i} at {tuple(starts[i])} lies outside the area {area}")
        off = np.flatnonzero(np.abs(starts[:, 1] - y0) > EDGE_TOLERANCE)
        if off.size:
            raise _fail("starts", f"start {int(off[0])} is not on the bottom edge y = {y0}")
        if np.any(np.diff(starts[:, 0]) <= 0):
            raise _fail("starts", "start x coordinates must be strictly increasing")
        self._check_clear("starts", starts, threats, radii)
        put(self, "starts", starts)

        if self.goals is None:
            goals = np.column_stack([starts[:, 0], np.full(starts.shape[0], y1)])
            goals.setflags(write=False)
        else:
            goals = _points("goals", self.goals, allow_empty=True)
        if goals.shape != starts.shape:
            raise _fail("goals", f"expected shape {starts.shape} (one per start), got {goals.shape}")
        i = _outside(goals, area)
        if i >= 0:
            raise _fail("goals", f"goal {i} at {tuple(goals[i])} lies outside the area {area}")
        off = np.flatnonzero(np.abs(goals[:, 1] - y1) > EDGE_TOLERANCE)
        if off.size:
            raise _fail("goals", f"goal {int(off[0])} is not on the top edge y = {y1}")
        self._check_clear("goals", goals, threats, radii)
        put(self, "goals", goals)

        w = _number("sensor_width", self.sensor_width)
        if w <= 0:
            raise _fail("sensor_width", f"must be positive, got {w}")
        put(self, "sensor_width", w)
        lo = _number("min_separation", self.min_separation)
        if lo < 0:
            raise _fail("min_separation", f"must be non-negative, got {lo}")
        hi = _number("max_separation", self.max_separation)
        if hi <= lo:
            raise _fail("max_separation", f"must exceed min_separation ({lo}), got {hi}")
        put(self, "min_separation", lo)
        put(self, "max_separation", hi)
        put(self, "k", _integer("k", self.k, 1))
        lam = _number("threat_weight", self.threat_weight)
        if not 0.0 <= lam <= 1.0:
            raise _fail("threat_weight", f"must lie in [0, 1], got {lam}")
        put(self, "threat_weight", lam)
        put(self, "samples", _integer("samples", self.samples, 2))

    @staticmethod
    def _check_clear(
        key: str,
        points: npt.NDArray[np.float64],
        threats: npt.NDArray[np.float64],
        radii: npt.NDArray[np.float64],
    ) -> None:
        d = np.linalg.norm(points[:, None, :] - threats[None, :, :], axis=2)
        bad = np.argwhere(d <= radii[None, :])
        if bad.size:
            n, j = (int(v) for v in bad[0])
            raise _fail(key, f"point {n} lies within the radius of threat {j}")

    @property
    def n_vehicles(self) -> int:
        """Number of UAVs ``N``."""
        return int(self.starts.shape[0])

    @property
    def n_threats(self) -> int:
        """Number of threats ``T``."""
        return int(self.threats.shape[0])

    @property
    def n_targets(self) -> int:
        """Number of targets ``M``."""
        return int(self.targets.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PlaneWorld):
            return NotImplemented
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if a.shape != b.shape or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]


_FIELDS = tuple(f.name for f in dataclasses.fields(PlaneWorld))


def world_from_mapping(mapping: Mapping[str, Any]) -> PlaneWorld:
    """Build a :class:`PlaneWorld` from plain data (e.g. a parsed scenario file).

    Parameters
    ----------
    mapping : Mapping
        Keys are the :class:`PlaneWorld` field names; ``area``, ``threats``, ``targets``
        and ``starts`` are required.  Values may be lists.

    Returns
    -------
    PlaneWorld

    Raises
    ------
    PlaneWorldError
        For an unknown or missing key (named in the message) or any invalid value.

    Notes
    -----
    O(size of the input).  Paper Section 2, Example 2.
    """
    if not isinstance(mapping, Mapping):
        raise _fail("world", f"expected a table of keys, got {type(mapping).__name__}")
    unknown = sorted(set(mapping) - set(_FIELDS))
    if unknown:
        raise _fail(str(unknown[0]), f"unknown key (expected one of {', '.join(_FIELDS)})")
    for key in ("area", "threats", "targets", "starts"):
        if key not in mapping:
            raise _fail(key, "missing required key")
    return PlaneWorld(**dict(mapping))


def random_world(
    seed: int,
    n_vehicles: int = 3,
    n_threats: int = 20,
    n_targets: int = 15,
    *,
    width: float = 10.0,
    height: float = 10.0,
    spacing: float = 1.0,
    threat_radius: float = 0.0,
    margin: float = 0.5,
    **settings: Any,
) -> PlaneWorld:
    """Draw a seeded scenario similar to the paper's Figure 3.

    Parameters
    ----------
    seed : int
        Seed of ``numpy.random.default_rng``; equal seeds give equal worlds.
    n_vehicles : int
        UAVs, started ``spacing`` apart, centred on the bottom edge.
    n_threats : int
        Threats, uniform in the area shrunk by `margin` on every side and farther than
        ``threat_radius + margin`` from every start and goal.
    n_targets : int
        Targets, uniform in the area shrunk by `margin`.
    width, height : float
        The area is ``(0, width, 0, height)`` km.
    spacing : float
        Lateral distance between adjacent starts (default 1 km, inside the default
        ``(0.2, 2.0)`` separation band).
    threat_radius : float
        Radius given to every threat (default 0: point threats).
    margin : float
        Clearance used above.
    **settings
        Further :class:`PlaneWorld` fields (``k``, ``samples``, ``sensor_width``,
        ``threat_weight``, ``min_separation``, ``max_separation``).

    Returns
    -------
    PlaneWorld

    Raises
    ------
    PlaneWorldError
        If the team does not fit on the start edge, or any resulting field is invalid.

    Notes
    -----
    O(n_threats + n_targets) expected (rejection sampling of threats).  Paper Section 2,
    Example 2 (Figure 3: three UAVs crossing a field of threats and targets).
    """
    n_vehicles = _integer("n_vehicles", n_vehicles, 1)
    n_threats = _integer("n_threats", n_threats, 0)
    n_targets = _integer("n_targets", n_targets, 0)
    width, height = _number("width", width), _number("height", height)
    spacing, margin = _number("spacing", spacing), _number("margin", margin)
    threat_radius = _number("threat_radius", threat_radius)
    if width <= 2 * margin or height <= 2 * margin:
        raise _fail("area", "width and height must exceed twice the margin")
    span = (n_vehicles - 1) * spacing
    if span >= width:
        raise _fail("starts", f"{n_vehicles} UAVs {spacing} km apart do not fit in width {width}")
    rng = np.random.default_rng(seed)
    xs = width / 2 + spacing * (np.arange(n_vehicles) - (n_vehicles - 1) / 2)
    starts = np.column_stack([xs, np.zeros(n_vehicles)])
    goals = np.column_stack([xs, np.full(n_vehicles, height)])
    ends = np.vstack([starts, goals])
    clearance = threat_radius + margin
    threats = np.empty((0, 2))
    for _ in range(1000):
        if threats.shape[0] >= n_threats:
            break
        cand = rng.uniform((margin, margin), (width - margin, height - margin), size=(2 * n_threats, 2))
        d = np.linalg.norm(cand[:, None, :] - ends[None, :, :], axis=2).min(axis=1)
        threats = np.vstack([threats, cand[d > clearance]])
    if threats.shape[0] < n_threats:
        raise _fail("threats", f"could not place {n_threats} threats clear of the starts and goals")
    threats = threats[:n_threats]
    targets = rng.uniform((margin, margin), (width - margin, height - margin), size=(n_targets, 2))
    return PlaneWorld(
        area=(0.0, width, 0.0, height),
        threats=threats,
        targets=targets,
        starts=starts,
        goals=goals,
        threat_radii=np.full(threats.shape[0], threat_radius),
        **settings,
    )
