"""Loading and validating scenario TOML files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _coordinator_checks import lattice_scenario, write, write_csv

from scenario import builtin_scenarios, load_builtin_scenario, load_scenario
from scenario.errors import ScenarioError
from scenario.fields import random_field

pytestmark = pytest.mark.unit

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_example_scenario_loads() -> None:
    sc = load_scenario(EXAMPLES / "scenario.toml")
    assert sc.world == "lattice"
    assert sc.team.positions == (4, 7, 10, 13)
    assert (sc.team.min_separation, sc.team.max_separation, sc.team.comm_range) == (1, 5, 5)
    assert sc.lattice.controls == (-2, -1, 0, 1, 2) and sc.lattice.lookahead == 3
    assert sc.mission.stages == 20
    raw = np.loadtxt(EXAMPLES / "field.csv", delimiter=",", ndmin=2)
    assert np.array_equal(sc.lattice.field.rows, raw)
    assert sc.lattice.field.x_min == 0
    assert not sc.lattice.field.rows.flags.writeable
    spec = sc.spec
    assert (spec.lookahead, spec.min_separation, spec.max_separation) == (3, 1, 5)


def test_defaults_and_stage_override(tmp_path: Path) -> None:
    write_csv(tmp_path, "f.csv", np.zeros((12, 20)))
    p = write(
        tmp_path,
        "s.toml",
        """
        [team]
        positions = [2, 5]
        min_separation = 1
        max_separation = 4.5
        [lattice]
        field = "f.csv"
        x_min = -3
        [mission]
        stages = 3
        """,
    )
    sc = load_scenario(p)
    assert sc.lattice.controls == (-2, -1, 0, 1, 2) and sc.lattice.lookahead == 5
    assert sc.team.comm_range == 4.5
    assert sc.lattice.field.x_min == -3
    assert load_scenario(p, stages=7).mission.stages == 7
    with pytest.raises(ScenarioError, match="lattice.field"):
        load_scenario(p, stages=8)  # 12 rows < 8 + 5


def test_random_field_table(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        "r.toml",
        """
        [team]
        positions = [10, 13, 16]
        min_separation = 1
        max_separation = 5
        comm_range = 3
        [lattice]
        lookahead = 4
        [lattice.random]
        seed = 77
        width = 30
        x_min = 5
        hazard_density = 0.2
        [mission]
        stages = 6
        """,
    )
    sc = load_scenario(p)
    f = sc.lattice.field
    assert (f.n_rows, f.width, f.x_min) == (10, 30, 5)  # rows default: stages + lookahead
    assert np.array_equal(f.rows, random_field(77, 30, 10, hazard_density=0.2))
    assert sc.team.comm_range == 3
    # A longer mission extends the same field.
    longer = load_scenario(p, stages=20).lattice.field.rows
    assert longer.shape[0] == 24 and np.array_equal(longer[:10], f.rows)


@pytest.mark.parametrize("table, text", [
    ("faults", '[faults]\nbogus = 1\n'),
    ("agent", '[agent]\nwhatever = "x"\n'),
    ("netsim", '[netsim]\nrange = 3\n'),
])
def test_tables_nobody_reads_are_refused(tmp_path: Path, table: str, text: str) -> None:
    p = lattice_scenario(tmp_path, np.zeros((10, 20)), positions=[3, 6])
    p.write_text(p.read_text() + "\n" + text)
    with pytest.raises(ScenarioError, match=rf"{p.name}: {table}: unknown top-level table"):
        load_scenario(p)


def test_plane_scenario_is_recognised_and_its_keys_checked(tmp_path: Path) -> None:
    p = write(tmp_path, "p.toml", '[plane]\narea = [0, 10, 0, 10]\n')
    sc = load_scenario(p)
    assert sc.world == "plane" and sc.team is None and sc.lattice is None
    assert sc.tables["plane"]["area"] == [0, 10, 0, 10]
    with pytest.raises(ScenarioError, match="mission: a plane scenario has only a \\[plane\\] table"):
        load_scenario(write(tmp_path, "m.toml", '[plane]\narea = [0, 10, 0, 10]\n[mission]\nstages = 1\n'))
    with pytest.raises(ScenarioError, match="plane.bogus"):
        load_scenario(write(tmp_path, "b.toml", '[plane]\nbogus = 1\n'))
    with pytest.raises(ScenarioError, match="plane.random.bogus"):
        load_scenario(write(tmp_path, "r.toml", '[plane.random]\nseed = 1\nbogus = 1\n'))


def test_builtin_example1_is_the_papers_setting() -> None:
    assert "example1" in builtin_scenarios()
    sc = load_builtin_scenario("example1")
    assert sc.team.n_vehicles == 7 and sc.lattice.lookahead == 5 and len(sc.lattice.controls) == 5
    with pytest.raises(ScenarioError, match="no built-in scenario"):
        load_builtin_scenario("nope")


GOOD = {
    "team": 'positions = [4, 7, 10]\nmin_separation = 1\nmax_separation = 5\n',
    "lattice": 'controls = [-2, -1, 0, 1, 2]\nlookahead = 3\nfield = "field.csv"\n',
    "mission": "stages = 5\n",
}


def _render(tables: dict[str, str]) -> str:
    return "".join(f"[{name}]\n{body}\n" for name, body in tables.items())


# (table to replace, its new body or None to drop it, the key the error must name)
BAD = [
    ("team", 'positions = [7, 4, 10]\nmin_separation = 1\nmax_separation = 5\n', "team.positions"),
    ("team", 'positions = [4, 5, 10]\nmin_separation = 1\nmax_separation = 5\n', "team.positions"),
    ("team", 'positions = [4, 7, 12]\nmin_separation = 1\nmax_separation = 5\n', "team.positions"),
    ("team", 'positions = [-1, 2]\nmin_separation = 1\nmax_separation = 5\n', "team.positions"),
    ("team", 'positions = [14, 17, 20]\nmin_separation = 1\nmax_separation = 5\n', "team.positions"),
    ("team", 'positions = [4.0, 7]\nmin_separation = 1\nmax_separation = 5\n', "team.positions"),
    ("team", 'positions = []\nmin_separation = 1\nmax_separation = 5\n', "team.positions"),
    ("team", 'min_separation = 1\nmax_separation = 5\n', "team.positions"),
    ("team", 'positions = [4, 7]\nmin_separation = "1"\nmax_separation = 5\n', "team.min_separation"),
    ("team", 'positions = [4, 7]\nmin_separation = true\nmax_separation = 5\n', "team.min_separation"),
    ("team", 'positions = [4, 7]\nmin_separation = 1\n', "team.max_separation"),
    ("team", 'positions = [4, 7]\nmin_separation = 2\nmax_separation = 3\n', "team.max_separation"),
    ("team", 'positions = [4, 7]\nmin_separation = 1\nmax_separation = 5\ncomm_range = 0\n', "team.comm_range"),
    ("team", 'positions = [4, 7]\nmin_separation = -1\nmax_separation = 5\n', "team.min_separation"),
    # Spacings are integers > 1, so no pair is ever closer than 2: a range of 1.5 never links anyone.
    ("team", 'positions = [4, 7]\nmin_separation = 1\nmax_separation = 5\ncomm_range = 1.5\n', "team.comm_range"),
    ("team", 'positions = [4, 7]\nmin_separation = 1\nmax_separation = 5\nspeed = 3\n', "team.speed"),
    ("lattice", 'lookahead = 0\nfield = "field.csv"\n', "lattice.lookahead"),
    ("lattice", 'lookahead = 9\nfield = "field.csv"\n', "lattice.lookahead"),
    ("lattice", 'controls = [0, 0]\nfield = "field.csv"\nlookahead = 3\n', "lattice.controls"),
    ("lattice", 'controls = "all"\nfield = "field.csv"\nlookahead = 3\n', "lattice.controls"),
    ("lattice", f'controls = {list(range(-70, 70))}\nfield = "field.csv"\nlookahead = 1\n', "lattice.controls"),
    ("lattice", "lookahead = 3\n", "lattice.field"),
    ("lattice", 'lookahead = 3\nfield = "missing.csv"\n', "lattice.field"),
    ("lattice", "lookahead = 3\nfield = 3\n", "lattice.field"),
    ("lattice", 'lookahead = 3\nfield = "field.csv"\n[lattice.random]\nseed = 1\nwidth = 9\n', "lattice.field"),
    ("lattice", "lookahead = 3\n[lattice.random]\nwidth = 9\n", "lattice.random.seed"),
    ("lattice", "lookahead = 3\n[lattice.random]\nseed = 1\nwidth = 0\n", "lattice.random.width"),
    ("lattice", "lookahead = 3\n[lattice.random]\nseed = 1\nwidth = 20\nrows = 4\n", "lattice.random.rows"),
    ("lattice", "lookahead = 3\n[lattice.random]\nseed = 1\nwidth = 20\nhazard_density = 1.5\n",
     "lattice.random.hazard_density"),
    ("lattice", "lookahead = 3\n[lattice.random]\nseed = 1\nwidth = 20\nopportunity_density = 0.6\n"
     "hazard_density = 0.6\n", "lattice.random.hazard_density"),
    ("lattice", "lookahead = 3\n[lattice.random]\nseed = 1\nwidth = 20\ndensity = 0.1\n", "lattice.random.density"),
    ("mission", "stages = 0\n", "mission.stages"),
    ("mission", 'stages = "5"\n', "mission.stages"),
    ("mission", "stages = 6\n", "lattice.field"),  # 8 rows < 6 + 3
    ("mission", None, "mission"),
    ("team", None, "team"),
    ("lattice", None, "lattice"),
    ("extras", "x = 1\n", "extras"),
]


@pytest.mark.parametrize("table, body, key", BAD)
def test_bad_scenarios_name_the_key(tmp_path: Path, table: str, body: str | None, key: str) -> None:
    write_csv(tmp_path, "field.csv", np.zeros((8, 15)))
    tables = dict(GOOD)
    if body is None:
        del tables[table]
    else:
        tables[table] = body
    p = write(tmp_path, "bad.toml", _render(tables))
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    msg = str(info.value)
    assert info.value.key == key, msg
    assert msg.startswith(f"{p}: {key}: ") and "\n" not in msg


def test_toml_syntax_error_names_the_line(tmp_path: Path) -> None:
    p = write(tmp_path, "s.toml", "[team]\npositions = [4, 7]\nmin_separation = = 1\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert info.value.line == 3 and "line 3" in str(info.value)


def test_missing_scenario_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


def test_bad_csv_cell_names_the_csv_line(tmp_path: Path) -> None:
    p = lattice_scenario(tmp_path, np.zeros((10, 15)), positions=[3, 6])
    lines = (tmp_path / "field.csv").read_text().splitlines()
    lines[4] = lines[4].replace("0.0", "zero", 1)
    (tmp_path / "field.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert info.value.line == 5 and "field.csv line 5" in str(info.value)


def test_comm_range_reaching_the_closest_spacing_loads(tmp_path: Path) -> None:
    write_csv(tmp_path, "field.csv", np.zeros((8, 15)))
    tables = {**GOOD, "team": 'positions = [4, 7, 10]\nmin_separation = 1\nmax_separation = 5\ncomm_range = 2\n'}
    assert load_scenario(write(tmp_path, "s.toml", _render(tables))).team.comm_range == 2


@pytest.mark.parametrize("message, source, key, text", [
    ("f.toml: fault[0].p: must be a probability", "f.toml", None, "f.toml: fault[0].p: must be a probability"),
    ("link-down: needs two agents", "command line", "link-down", "command line: link-down: needs two agents"),
    ("fault: agent index 9 out of range", "command line", "fault", "command line: fault: agent index 9 out of range"),
    ("fault.p: must be a probability", "command line", "fault", "command line: fault.p: must be a probability"),
    ("team.positions must increase", "s.toml", "team", "s.toml: team: team.positions must increase"),
])
def test_an_error_names_its_file_and_key_once(message: str, source: str, key: str | None, text: str) -> None:
    assert str(ScenarioError(message, source=source, key=key)) == text
