"""The files a scenario reads besides itself, for whoever copies a scenario elsewhere (a
container's mission directory, a Compose deployment)."""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from .errors import ScenarioError
from .loader import Scenario

__all__ = ["scenario_inputs"]


def scenario_inputs(scenario: Scenario) -> list[PurePosixPath]:
    """The files ``scenario`` reads besides itself (a lattice's CSV field), relative to its directory.

    Raises
    ------
    ScenarioError
        A file outside the scenario's directory (an absolute name, or one through ``..``): the
        copy in the mission directory could not find it.
    """
    lattice = scenario.lattice
    if lattice is None or lattice.field.random is not None:
        return []
    name = lattice.field.source
    rel = PurePosixPath(Path(name).as_posix())
    base = scenario.path.parent if scenario.path is not None else Path(".")
    inside = not rel.is_absolute() and ".." not in rel.parts
    if inside:
        try:
            (base / rel).resolve().relative_to(base.resolve())
        except ValueError:
            inside = False
    if not inside:
        raise ScenarioError(f"{name!r} is outside the scenario's directory; copy it next to the scenario",
                            source=scenario.source, key="lattice.field")
    return [rel]
