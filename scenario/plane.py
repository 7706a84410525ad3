"""The plane world's scenario table: ``[plane]`` -> :class:`~planners.plane.world.PlaneWorld`.

The format is specified in ``docs/plane.md``: an explicit world (threats, targets, starts,
goals) or a seeded ``[plane.random]`` one, plus planner settings, every key validated and
named in errors.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from planners.plane.world import PlaneWorld, PlaneWorldError, random_world, world_from_mapping

from .errors import ScenarioError
from .validate import Table

__all__ = ["EXPLICIT_KEYS", "SETTING_KEYS", "RANDOM_KEYS", "check_plane_keys", "plane_world_from_table"]

#: Keys of an explicit ``[plane]`` world (besides :data:`SETTING_KEYS`).
EXPLICIT_KEYS: tuple[str, ...] = ("area", "threats", "threat_radii", "targets", "starts", "goals")
#: Planner settings allowed in ``[plane]`` for both explicit and random worlds.
SETTING_KEYS: tuple[str, ...] = (
    "sensor_width",
    "min_separation",
    "max_separation",
    "k",
    "threat_weight",
    "samples",
)
#: Keys of ``[plane.random]`` (the parameters of :func:`planners.plane.world.random_world`).
RANDOM_KEYS: tuple[str, ...] = (
    "seed",
    "n_vehicles",
    "n_threats",
    "n_targets",
    "width",
    "height",
    "spacing",
    "threat_radius",
    "margin",
)
# random_world names the world field it failed on; these belong to [plane.random] keys.
_RANDOM_ERROR_KEYS: dict[str, str] = {
    "area": "width",
    "starts": "n_vehicles",
    "threats": "n_threats",
    "targets": "n_targets",
}




def _world_error(exc: PlaneWorldError, source: str, keys: Mapping[str, str]) -> ScenarioError:
    """``"name: why"`` from the plane world -> ScenarioError naming the scenario key."""
    name, sep, rest = str(exc).partition(": ")
    if sep:
        return ScenarioError(rest, source=source, key=keys.get(name, f"plane.{name}"))
    return ScenarioError(str(exc), source=source, key="plane")


def check_plane_keys(data: Any, source: str) -> None:
    """Refuse a ``[plane]`` table that is not a table or has unknown keys (in it or in ``random``)."""
    if not isinstance(data, Mapping):
        raise ScenarioError("expected a table", source=source, key="plane")
    top = Table(data, source, "plane")
    top.reject_unknown((*EXPLICIT_KEYS, *SETTING_KEYS, "random"))
    if isinstance(data.get("random"), Mapping):
        top.table("random").reject_unknown(RANDOM_KEYS)


def plane_world_from_table(data: Mapping[str, Any], source: str = "<plane>") -> PlaneWorld:
    """Build a :class:`PlaneWorld` from a parsed ``[plane]`` table.

    Parameters
    ----------
    data : Mapping
        The ``[plane]`` table: either an explicit world (:data:`EXPLICIT_KEYS`, of which
        ``area``, ``threats``, ``targets`` and ``starts`` are required) or a
        ``random`` sub-table (:data:`RANDOM_KEYS`, ``seed`` required), plus optional
        :data:`SETTING_KEYS` in both cases.
    source : str
        File name for messages.

    Returns
    -------
    PlaneWorld

    Raises
    ------
    ScenarioError
        One line naming the dotted key (``plane.targets``, ``plane.k``,
        ``plane.random.n_threats``, ...): unknown or missing keys, explicit and random
        geometry mixed, targets / starts / goals outside the area, fewer than two
        threats, ``k < 1``, and every other check of :class:`PlaneWorld`.

    Notes
    -----
    O(size of the table) plus the world's validation.  Format: ``docs/plane.md``.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError("expected a table", source=source, key="plane")
    top = Table(data, source, "plane")
    top.reject_unknown((*EXPLICIT_KEYS, *SETTING_KEYS, "random"))
    settings = {k: data[k] for k in SETTING_KEYS if k in data}
    if "random" not in data:
        try:
            return world_from_mapping(dict(data))
        except PlaneWorldError as exc:
            raise _world_error(exc, source, {}) from exc
    mixed = [k for k in EXPLICIT_KEYS if k in data]
    if mixed:
        raise top.error(mixed[0], "give either an explicit world or a [plane.random] table, not both")
    r = top.table("random")
    r.reject_unknown(RANDOM_KEYS)
    kwargs: dict[str, Any] = {
        "n_vehicles": r.integer("n_vehicles", 3, minimum=1),
        "n_threats": r.integer("n_threats", 20, minimum=0),
        "n_targets": r.integer("n_targets", 15, minimum=0),
        "width": r.number("width", 10.0, positive=True),
        "height": r.number("height", 10.0, positive=True),
        "spacing": r.number("spacing", 1.0, positive=True),
        "threat_radius": r.number("threat_radius", 0.0, minimum=0),
        "margin": r.number("margin", 0.5, minimum=0),
    }
    seed = r.integer("seed", minimum=0)
    keys = {name: f"plane.random.{key}" for name, key in _RANDOM_ERROR_KEYS.items()}
    keys.update({k: f"plane.random.{k}" for k in RANDOM_KEYS})
    try:
        return random_world(seed, **kwargs, **settings)
    except PlaneWorldError as exc:
        raise _world_error(exc, source, keys) from exc
