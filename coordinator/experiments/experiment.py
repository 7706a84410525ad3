"""An experiment file: a base scenario and axes, every combination of which is one run.

::

    scenario = "scenario.toml"          # a lattice scenario, relative to this file; or a [generator]
    [axes]
    algorithm = ["optimal", "best-leader"]
    seed = [0, 1, 2]                    # replications
    loss = [0.0, 0.3]

:func:`load_experiment` checks everything before anything runs — unknown axes, empty or bad
values, and every scenario variant the axes make (a field too short for ``stages + lookahead``,
a team too wide for the field) — and :meth:`Experiment.runs` expands the axes into
:class:`~coordinator.experiments.runs.RunSpec` descriptions, in a fixed order (the axes in file
order, the last varying fastest), each keyed by a hash of what it flies. The format is in
``docs/formats.md``.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from netsim.messages import PROTOCOL_ALGORITHMS
from scenario import ScenarioError
from scenario.loader import parse_scenario

from .runs import RunSpec, Runtime

__all__ = ["Axis", "Experiment", "load_experiment", "generated_scenario"]


class Axis(StrEnum):
    """What an experiment can vary."""

    ALGORITHM = "algorithm"
    SEED = "seed"
    COMM_RANGE = "comm_range"
    LOSS = "loss"
    N_VEHICLES = "n_vehicles"
    LOOKAHEAD = "lookahead"
    STAGES = "stages"
    CRASH_RATE = "crash_rate"
    LINK_DOWN_RATE = "link_down_rate"
    RUNTIME = "runtime"


#: Axes that reshape the scenario itself (each distinct combination is checked up front).
SCENARIO_AXES = (Axis.N_VEHICLES, Axis.LOOKAHEAD, Axis.STAGES, Axis.COMM_RANGE)
_GENERATOR_KEYS = {"n_vehicles", "lookahead", "stages", "min_separation", "max_separation", "spacing", "margin",
                   "field_seed", "opportunity_density", "hazard_density"}


def _check_values(axis: Axis, values: Any, source: str) -> list[Any]:
    """An axis's values, checked (one line naming the axis on the first bad one)."""
    key = f"axes.{axis}"
    if not isinstance(values, list) or not values:
        raise ScenarioError("an axis is a non-empty list of values", source=source, key=key)
    if len(set(map(repr, values))) != len(values):
        raise ScenarioError("an axis lists each value once", source=source, key=key)
    for v in values:
        if axis is Axis.ALGORITHM:
            ok, want = v in PROTOCOL_ALGORITHMS, f"one of {', '.join(PROTOCOL_ALGORITHMS)}"
        elif axis is Axis.RUNTIME:
            ok, want = v in {str(r) for r in Runtime}, f"one of {', '.join(Runtime)}"
        elif axis in (Axis.SEED,):
            ok, want = isinstance(v, int) and not isinstance(v, bool) and v >= 0, "an integer >= 0"
        elif axis in (Axis.N_VEHICLES, Axis.LOOKAHEAD, Axis.STAGES):
            ok, want = isinstance(v, int) and not isinstance(v, bool) and v >= 1, "an integer >= 1"
        elif axis is Axis.COMM_RANGE:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
            want = "a number > 0"
        else:  # probabilities
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= float(v) <= 1.0
            want = "a probability in [0, 1]"
        if not ok:
            raise ScenarioError(f"{v!r} is not {want}", source=source, key=key)
    if axis is Axis.N_VEHICLES and min(values) < 2:
        raise ScenarioError("a team has at least 2 UAVs", source=source, key=key)
    return list(values)


def generated_scenario(gen: Mapping[str, Any], *, n_vehicles: int | None = None, lookahead: int | None = None,
                       stages: int | None = None, field_seed: int = 0) -> dict[str, Any]:
    """The scenario a ``[generator]`` table describes: ``n_vehicles`` UAVs ``spacing`` apart on a
    seeded random field wide enough for them (TOML data, as :func:`scenario.loader.parse_scenario` takes)."""
    n = int(n_vehicles or gen.get("n_vehicles", 7))
    lo, hi = int(gen.get("min_separation", 1)), int(gen.get("max_separation", 5))
    spacing = int(gen.get("spacing", (lo + hi) // 2))
    margin = int(gen.get("margin", 12))
    positions = [margin + spacing * i for i in range(n)]
    random = {"seed": int(gen.get("field_seed", field_seed)), "width": positions[-1] + margin + 1}
    for key in ("opportunity_density", "hazard_density"):
        if key in gen:
            random[key] = gen[key]
    return {
        "description": f"generated: N = {n}",
        "team": {"positions": positions, "min_separation": lo, "max_separation": hi},
        "lattice": {"lookahead": int(lookahead or gen.get("lookahead", 3)), "random": random},
        "mission": {"stages": int(stages or gen.get("stages", 20))},
    }


def _spread(data: dict[str, Any], n: int) -> list[int]:
    """``n`` positions for a lattice team: from the base team's first, at its first spacing."""
    team = data.get("team", {})
    positions = list(team.get("positions", [0, 3]))
    lo, hi = team.get("min_separation", 1), team.get("max_separation", 5)
    step = positions[1] - positions[0] if len(positions) > 1 else (lo + hi) // 2
    return [positions[0] + step * i for i in range(n)]


@dataclass(frozen=True)
class Experiment:
    """A parsed, checked experiment file.

    Attributes
    ----------
    source : str
        The file, for messages.
    base_dir : Path
        Where the base scenario's relative paths (its field) are found: its own directory.
    scenario : dict or None
        The base scenario's TOML data (a file), or None for a generator.
    generator : dict or None
        The ``[generator]`` table.
    axes : tuple of (Axis, list)
        In file order.
    """

    source: str
    base_dir: Path
    scenario: dict[str, Any] | None
    generator: dict[str, Any] | None
    axes: tuple[tuple[Axis, tuple[Any, ...]], ...]

    def axis(self, axis: Axis) -> tuple[Any, ...] | None:
        return next((v for a, v in self.axes if a is axis), None)

    def scenario_data(self, values: Mapping[Axis, Any], seed: int) -> dict[str, Any]:
        """The scenario one run flies, as TOML data with the axes that reshape it applied (a
        generator's field is seeded by the run's seed unless it names a ``field_seed``)."""
        if self.generator is not None:
            data = generated_scenario(self.generator, n_vehicles=values.get(Axis.N_VEHICLES),
                                      lookahead=values.get(Axis.LOOKAHEAD), stages=values.get(Axis.STAGES),
                                      field_seed=seed)
        else:
            assert self.scenario is not None
            data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in self.scenario.items()}
            if Axis.N_VEHICLES in values:
                data["team"] = {**data.get("team", {}), "positions": _spread(data, int(values[Axis.N_VEHICLES]))}
            if Axis.LOOKAHEAD in values:
                data["lattice"] = {**data.get("lattice", {}), "lookahead": int(values[Axis.LOOKAHEAD])}
            if Axis.STAGES in values:
                data["mission"] = {**data.get("mission", {}), "stages": int(values[Axis.STAGES])}
        if Axis.COMM_RANGE in values:
            data["team"] = {**data.get("team", {}), "comm_range": values[Axis.COMM_RANGE]}
        lattice = data.get("lattice", {})
        if isinstance(lattice.get("field"), str):  # the worker reads it from wherever it runs
            data["lattice"] = {**lattice, "field": str((self.base_dir / lattice["field"]).resolve())}
        return data

    def runs(self) -> list[RunSpec]:
        """Every combination of the axes, as picklable run descriptions, in a fixed order."""
        names = [a for a, _ in self.axes]
        out: list[RunSpec] = []
        for combo in itertools.product(*(v for _, v in self.axes)):
            values = dict(zip(names, combo, strict=True))
            seed = int(values.get(Axis.SEED, 0))
            data = self.scenario_data(values, seed)
            out.append(RunSpec.of(data, algorithm=str(values.get(Axis.ALGORITHM, "optimal")), seed=seed,
                                  loss=float(values.get(Axis.LOSS, 0.0)),
                                  crash_rate=float(values.get(Axis.CRASH_RATE, 0.0)),
                                  link_down_rate=float(values.get(Axis.LINK_DOWN_RATE, 0.0)),
                                  runtime=Runtime(values.get(Axis.RUNTIME, Runtime.MEMORY)), index=len(out)))
        return out


def load_experiment(path: str | Path) -> Experiment:
    """Read and check an experiment file, and every scenario its axes make.

    Raises
    ------
    ScenarioError
        Anything wrong, in one line naming the file and key (exit status 2).
    """
    p = Path(path)
    source = str(p)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"cannot read the experiment: {exc.strerror or exc}", source=source) from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"not valid TOML: {exc}", source=source) from exc
    unknown = sorted(set(data) - {"scenario", "generator", "axes", "description"})
    if unknown:
        raise ScenarioError(f"unknown key {unknown[0]!r} (an experiment has scenario or [generator], and [axes])",
                            source=source, key=unknown[0])
    if ("scenario" in data) == ("generator" in data):
        raise ScenarioError("name exactly one base: scenario = FILE or a [generator] table", source=source,
                            key="scenario")
    base_dir = p.resolve().parent
    scenario = generator = None
    scenario_name = source
    if "scenario" in data:
        if not isinstance(data["scenario"], str):
            raise ScenarioError("scenario is a file name", source=source, key="scenario")
        scenario_path = base_dir / data["scenario"]
        scenario_name = str(scenario_path)
        base_dir = scenario_path.resolve().parent
        try:
            scenario = tomllib.loads(scenario_path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ScenarioError(f"cannot read the scenario {scenario_path}: {exc.strerror or exc}", source=source,
                                key="scenario") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"the scenario {scenario_path} is not valid TOML: {exc}", source=source,
                                key="scenario") from exc
        if "plane" in scenario:
            raise ScenarioError("sweeps fly lattice scenarios", source=source, key="scenario")
    else:
        generator = data["generator"]
        if not isinstance(generator, dict):
            raise ScenarioError("[generator] is a table", source=source, key="generator")
        bad = sorted(set(generator) - _GENERATOR_KEYS)
        if bad:
            raise ScenarioError(f"unknown generator key {bad[0]!r} (known: {', '.join(sorted(_GENERATOR_KEYS))})",
                                source=source, key=f"generator.{bad[0]}")
    axes_data = data.get("axes")
    if not isinstance(axes_data, dict) or not axes_data:
        raise ScenarioError("an experiment has an [axes] table with at least one axis", source=source, key="axes")
    axes = []
    for name, values in axes_data.items():
        try:
            axis = Axis(name)
        except ValueError:
            raise ScenarioError(f"unknown axis {name!r} (axes: {', '.join(Axis)})", source=source,
                                key=f"axes.{name}") from None
        axes.append((axis, tuple(_check_values(axis, values, source))))
    experiment = Experiment(source, base_dir, scenario, generator, tuple(axes))
    _check_variants(experiment, scenario_name)
    return experiment


def _check_variants(experiment: Experiment, scenario_name: str) -> None:
    """Parse every distinct scenario the axes make, so a bad one stops the sweep before it starts."""
    varying = [(a, v) for a, v in experiment.axes if a in SCENARIO_AXES]
    # A generator's field follows the seed; its shape does not: one seed checks every shape.
    seed = int((experiment.axis(Axis.SEED) or (0,))[0])
    for combo in itertools.product(*(v for _, v in varying)):
        values = dict(zip([a for a, _ in varying], combo, strict=True))
        data = experiment.scenario_data(values, seed)
        where = ", ".join(f"{a} = {v}" for a, v in values.items()) or "the base scenario"
        try:
            parse_scenario(data, source=scenario_name, base_dir=experiment.base_dir)
        except ScenarioError as exc:
            raise ScenarioError(f"{where}: {exc}", source=experiment.source, key="axes") from exc
