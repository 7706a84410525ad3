"""Mission scenarios: TOML files loaded into validated, frozen dataclasses.

The format is specified in ``docs/formats.md``. In short, a lattice scenario::

    [team]
    positions = [4, 7, 10, 13]
    min_separation = 1
    max_separation = 5
    comm_range = 5            # optional, default max_separation

    [lattice]
    controls = [-2, -1, 0, 1, 2]   # optional, default [-2, -1, 0, 1, 2]
    lookahead = 3                  # optional, default 5
    field = "field.csv"            # relative to this file; or a [lattice.random] table

    [mission]
    stages = 20

A scenario with a ``[plane]`` table is a plane-world scenario (``world == "plane"``) and has no
other table; its keys are checked here and its world is built by :mod:`scenario.plane`. Any
other top-level table, and any unknown key in any table, is an error naming it.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, replace
from dataclasses import field as dc_field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from planners import FieldWindow, LatticeSpec, ProblemError
from planners.lattice import check_positions

from .errors import ScenarioError
from .fields import MAX_CELLS, RandomField, read_field_csv
from .validate import Table

__all__ = [
    "LATTICE_TABLES",
    "PLANE_TABLES",
    "MAX_PATHS",
    "MAX_CONTROLS",
    "check_lattice_size",
    "Team",
    "LatticeField",
    "Lattice",
    "Mission",
    "Scenario",
    "read_input",
    "read_toml",
    "parse_scenario",
    "load_scenario",
    "builtin_scenarios",
    "load_builtin_scenario",
    "planner_error",
]

#: Tables a lattice scenario is made of.
LATTICE_TABLES: tuple[str, ...] = ("team", "lattice", "mission")
#: Tables a plane scenario is made of.
PLANE_TABLES: tuple[str, ...] = ("plane",)
_TOP_KEYS: tuple[str, ...] = ("description",)
#: Largest path set ``|U|**L`` accepted: beyond it one plan needs gigabytes.
MAX_PATHS: int = 1_000_000
#: Largest control set accepted: a UAV with more motion primitives is almost surely a
#: typo in the scenario (the planners themselves accept up to planners.lattice.MAX_CONTROLS).
MAX_CONTROLS: int = 128

_BUILTIN_PACKAGE = "scenario.builtin"


@dataclass(frozen=True)
class Team:
    """The ``[team]`` table of a lattice scenario.

    Attributes
    ----------
    positions : tuple of int
        Initial lateral positions ``x_1 < ... < x_N`` (row 0).
    min_separation, max_separation : float
        The strict band ``A_lo < x_{n+1} - x_n < A_hi``.
    comm_range : float
        Radio range (lateral distance) for the distributed runtime; defaults to
        ``max_separation``.
    """

    positions: tuple[int, ...]
    min_separation: float
    max_separation: float
    comm_range: float

    @property
    def n_vehicles(self) -> int:
        """Team size ``N``."""
        return len(self.positions)


@dataclass(frozen=True, eq=False)
class LatticeField:
    """The field of returns of a lattice scenario.

    Attributes
    ----------
    x_min : int
        Lateral position of column 0.
    rows : ndarray of float64, shape (R, W), read-only
        ``rows[y, c]`` is the return of position ``x_min + c`` on row ``y``.
    source : str
        The CSV file it was read from, or ``"random"``.
    random : RandomField or None
        The generator parameters, for a random field.
    """

    x_min: int
    rows: np.ndarray
    source: str
    random: RandomField | None = None

    @property
    def width(self) -> int:
        """Number of lateral positions ``W``."""
        return int(self.rows.shape[1])

    @property
    def n_rows(self) -> int:
        """Number of rows ``R`` (row 0 is the start)."""
        return int(self.rows.shape[0])

    def window(self, stage: int, lookahead: int) -> FieldWindow:
        """What the team senses at ``stage``: rows ``stage+1 .. stage+lookahead``."""
        return FieldWindow(self.x_min, self.rows[stage + 1 : stage + 1 + lookahead])

    def value(self, row: int, x: int) -> float:
        """Return of lateral position ``x`` on ``row``."""
        return float(self.rows[row, x - self.x_min])


@dataclass(frozen=True)
class Lattice:
    """The ``[lattice]`` table: dynamics and field.

    Attributes
    ----------
    controls : tuple of int
        The control set ``U`` (its order is the planners' tie order).
    lookahead : int
        ``L``.
    field : LatticeField
    """

    controls: tuple[int, ...]
    lookahead: int
    field: LatticeField


@dataclass(frozen=True)
class Mission:
    """The ``[mission]`` table.

    Attributes
    ----------
    stages : int
        Number of receding-horizon stages ``S``.
    """

    stages: int


@dataclass(frozen=True, eq=False)
class Scenario:
    """A loaded and validated scenario.

    Attributes
    ----------
    source : str
        Name of the file (for messages).
    world : {"lattice", "plane"}
    team, lattice, mission : Team, Lattice, Mission or None
        Set for a lattice scenario; ``None`` for a plane scenario (parsed by its world).
    description : str
    tables : Mapping
        Every top-level table as parsed (treat as read-only).
    path : Path or None
        The file, when loaded from disk.
    """

    source: str
    world: str
    team: Team | None
    lattice: Lattice | None
    mission: Mission | None
    description: str = ""
    tables: Mapping[str, Any] = dc_field(default_factory=lambda: MappingProxyType({}))
    path: Path | None = None

    @property
    def spec(self) -> LatticeSpec:
        """The planners' :class:`~planners.LatticeSpec` of a lattice scenario."""
        if self.team is None or self.lattice is None:
            raise ScenarioError("not a lattice scenario", source=self.source)
        return LatticeSpec(
            self.lattice.controls, self.lattice.lookahead, self.team.min_separation, self.team.max_separation
        )

def check_lattice_size(table: Table, controls: tuple[int, ...], lookahead: int) -> None:
    """Refuse a control set or path set too large to plan (names ``controls`` / ``lookahead``)."""
    if len(controls) > MAX_CONTROLS:
        raise table.error("controls", f"{len(controls)} controls exceed the limit {MAX_CONTROLS}")
    if len(controls) ** lookahead > MAX_PATHS:
        raise table.error(
            "lookahead", f"|U|^L = {len(controls)}^{lookahead} paths per vehicle exceeds the limit {MAX_PATHS}"
        )


def planner_error(exc: ProblemError, source: str, keys: Mapping[str, str]) -> ScenarioError:
    """Translate a :class:`planners.ProblemError` (``"name: why"``) into a ScenarioError.

    ``keys`` maps the planner's leading name (``"positions"``) to the dotted key of the
    input file (``"team.positions"``).
    """
    text = str(exc)
    name, sep, rest = text.partition(": ")
    if sep and name in keys:
        return ScenarioError(rest, source=source, key=keys[name])
    return ScenarioError(text, source=source)


def read_input(path: Path, what: str) -> str:
    """The text of an input file; one ScenarioError naming it (and ``what`` it is) if unreadable."""
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ScenarioError(f"cannot read the {what}: {reason}", source=str(path)) from exc


def read_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text; a syntax error becomes a ScenarioError naming the line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message ends with "(at line L, column C)": lift the line out.
        msg = str(exc)
        line = None
        if msg.endswith("(at end of document)"):
            line = max(text.count("\n") + (0 if text.endswith("\n") else 1), 1)
        elif "(at line " in msg:
            head, _, tail = msg.rpartition("(at line ")
            num = tail.split(",")[0].rstrip(")")
            if num.isdigit():
                line, msg = int(num), f"{head.strip()} (column {tail.split('column ')[-1].rstrip(')')})"
        raise ScenarioError(f"invalid TOML: {msg}", source=source, line=line) from exc


def _team(top: Table) -> Team:
    t = top.table("team")
    t.reject_unknown(("positions", "min_separation", "max_separation", "comm_range"))
    positions = t.integers("positions")
    lo = t.number("min_separation", minimum=0)
    hi = t.number("max_separation")
    comm = t.number("comm_range", hi, positive=True)
    # Lattice spacings are integers strictly above min_separation: the closest two UAVs can fly.
    closest = math.floor(lo) + 1
    if comm < closest:
        raise t.error("comm_range", f"{comm:g} is below {closest}, the closest two UAVs can fly (spacing > "
                                    f"min_separation {lo:g}): no link could ever be up")
    return Team(positions, lo, hi, comm)


def _random_field(lat: Table) -> RandomField:
    r = lat.table("random")
    r.reject_unknown(
        (
            "seed",
            "width",
            "rows",
            "x_min",
            "opportunity_density",
            "hazard_density",
            "opportunity_magnitude",
            "hazard_magnitude",
        )
    )
    cfg = RandomField(
        seed=r.integer("seed", minimum=0),
        width=r.integer("width", minimum=1),
        rows=r.integer("rows", None, minimum=1),
        x_min=r.integer("x_min", 0),
        opportunity_density=r.number("opportunity_density", 0.15, minimum=0, maximum=1),
        hazard_density=r.number("hazard_density", 0.10, minimum=0, maximum=1),
        opportunity_magnitude=r.number("opportunity_magnitude", 1.0, minimum=0),
        hazard_magnitude=r.number("hazard_magnitude", 1.0, minimum=0),
    )
    if cfg.opportunity_density + cfg.hazard_density > 1:
        raise r.error("hazard_density", "opportunity_density + hazard_density must be at most 1")
    return cfg


def _check_field_length(where: Table, field: LatticeField, stages: int, lookahead: int) -> None:
    need = stages + lookahead
    if field.n_rows < need:
        key = "lattice.random.rows" if field.random is not None else "lattice.field"
        raise ScenarioError(
            f"the field has {field.n_rows} rows; {stages} stages with look-ahead {lookahead} need at least "
            f"stages + lookahead = {need}",
            source=where.source,
            key=key,
        )


def _field(lat: Table, base_dir: Path | None, stages: int, lookahead: int) -> LatticeField:
    has_csv, has_random = "field" in lat, "random" in lat
    if has_csv and has_random:
        raise lat.error("field", "give either field = \"file.csv\" or a [lattice.random] table, not both")
    if not has_csv and not has_random:
        raise lat.error("field", "missing required key (a CSV file name, or a [lattice.random] table)")
    if has_random:
        if "x_min" in lat:
            raise lat.error("x_min", "with [lattice.random], give x_min inside that table")
        cfg = _random_field(lat)
        n_rows = cfg.rows if cfg.rows is not None else stages + lookahead
        if n_rows * cfg.width > MAX_CELLS:
            raise lat.error("random", f"a {n_rows} x {cfg.width} field exceeds {MAX_CELLS} cells")
        rows = cfg.generate(n_rows)
        field = LatticeField(cfg.x_min, rows, "random", cfg)
    else:
        name = lat.string("field")
        x_min = lat.integer("x_min", 0)
        path = Path(name) if base_dir is None else base_dir / name
        if not path.is_file():
            raise lat.error("field", f"no such file {str(path)!r} (the name is relative to the scenario file)")
        rows = read_field_csv(path)
        field = LatticeField(x_min, rows, name)
    field.rows.setflags(write=False)
    return field


def _lattice(top: Table, base_dir: Path | None, stages_override: int | None) -> tuple[Lattice, Mission]:
    lat = top.table("lattice")
    lat.reject_unknown(("controls", "lookahead", "field", "x_min", "random"))
    controls = lat.integers("controls", (-2, -1, 0, 1, 2))
    lookahead = lat.integer("lookahead", 5, minimum=1)
    check_lattice_size(lat, controls, lookahead)
    mis = top.table("mission", None)
    if mis is not None:
        mis.reject_unknown(("stages",))
    if stages_override is not None:
        stages = stages_override
    elif mis is None:
        raise top.error("mission", "missing required table [mission] with stages (or give --stages)")
    else:
        stages = mis.integer("stages", minimum=1)
    field = _field(lat, base_dir, stages, lookahead)
    _check_field_length(top, field, stages, lookahead)
    return Lattice(controls, lookahead, field), Mission(stages)


def parse_scenario(
    data: Mapping[str, Any], *, source: str, base_dir: Path | None = None, stages: int | None = None
) -> Scenario:
    """Validate parsed TOML data into a :class:`Scenario`.

    Parameters
    ----------
    data : Mapping
        The parsed TOML document.
    source : str
        File name for messages.
    base_dir : Path, optional
        Directory a CSV field name is relative to (the scenario file's directory).
    stages : int, optional
        Overrides ``[mission] stages`` (the CLI's ``--stages``); the random field's
        default length follows it.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Naming the offending key: unknown tables or keys, missing or wrongly typed keys,
        positions not strictly increasing, initial spacing outside the band, a start
        outside the field, a field shorter than ``stages + lookahead`` rows.
    """
    top = Table(data, source)
    world_tables = PLANE_TABLES if "plane" in data else LATTICE_TABLES
    for key, value in data.items():
        if key in _TOP_KEYS:
            continue
        if key not in world_tables or not isinstance(value, Mapping):
            kind = "table" if isinstance(value, Mapping) else "key"
            if "plane" in data and key in LATTICE_TABLES:
                raise top.error(key, f"a plane scenario has only a [plane] table, not [{key}]")
            raise top.error(key, f"unknown top-level {kind} (expected tables {', '.join(LATTICE_TABLES)}, "
                                 f"or {', '.join(PLANE_TABLES)} alone)")
    description = top.string("description", "")
    tables = MappingProxyType(dict(data))
    if "plane" in data:
        from .plane import check_plane_keys

        check_plane_keys(data["plane"], source)
        return Scenario(source, "plane", None, None, None, description, tables)
    if stages is not None and (isinstance(stages, bool) or not isinstance(stages, int) or stages < 1):
        raise ScenarioError(f"must be a positive integer, got {stages!r}", source="command line", key="--stages")
    team = _team(top)
    lattice, mission = _lattice(top, base_dir, stages)
    keys = {
        "controls": "lattice.controls",
        "lookahead": "lattice.lookahead",
        "min_separation": "team.min_separation",
        "max_separation": "team.max_separation",
        "positions": "team.positions",
    }
    try:
        spec = LatticeSpec(lattice.controls, lattice.lookahead, team.min_separation, team.max_separation)
        check_positions(spec, FieldWindow(lattice.field.x_min, lattice.field.rows), np.asarray(team.positions))
    except ProblemError as exc:
        raise planner_error(exc, source, keys) from exc
    return Scenario(source, "lattice", team, lattice, mission, description, tables)


def load_scenario(path: str | Path, *, stages: int | None = None) -> Scenario:
    """Load and validate a scenario TOML file (see :func:`parse_scenario`).

    Raises
    ------
    ScenarioError
        If the file cannot be read, is not valid TOML (the message names the line), or
        is invalid.
    """
    path = Path(path)
    source = str(path)
    data = read_toml(read_input(path, "scenario"), source)
    scenario = parse_scenario(data, source=source, base_dir=path.parent, stages=stages)
    return replace(scenario, path=path)


def builtin_scenarios() -> tuple[str, ...]:
    """Names of the scenarios shipped in :mod:`scenario.builtin` (without ``.toml``)."""
    root = resources.files(_BUILTIN_PACKAGE)
    return tuple(sorted(p.name[: -len(".toml")] for p in root.iterdir() if p.name.endswith(".toml")))


def load_builtin_scenario(name: str, *, stages: int | None = None) -> Scenario:
    """Load a built-in scenario by name (e.g. ``"example1"``), through ``importlib.resources``."""
    if name not in builtin_scenarios():
        raise ScenarioError(
            f"no built-in scenario {name!r} (available: {', '.join(builtin_scenarios())})", source="built-in"
        )
    res = resources.files(_BUILTIN_PACKAGE) / f"{name}.toml"
    # as_file gives a real directory, so a CSV field next to the scenario also resolves.
    with resources.as_file(res) as path:
        return load_scenario(path, stages=stages)
