"""PlaneWorld validation (every error names its key) and the seeded scenario generator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.plane.world import PlaneWorld, PlaneWorldError, random_world, world_from_mapping

pytestmark = pytest.mark.unit


def base() -> dict:
    return dict(
        area=(0.0, 10.0, 0.0, 10.0),
        threats=[[2.0, 5.0], [5.0, 6.0], [8.0, 4.0]],
        targets=[[3.0, 3.0], [7.0, 7.0]],
        starts=[[4.0, 0.0], [5.0, 0.0], [6.0, 0.0]],
    )


BAD = [
    ("area", {"area": (0.0, 10.0, 0.0)}),
    ("area", {"area": (10.0, 0.0, 0.0, 10.0)}),
    ("area", {"area": (0.0, 10.0, 0.0, math.inf)}),
    ("area", {"area": (0.0, 10.0, 0.0, math.nan)}),
    ("threats", {"threats": [[2.0, 5.0]]}),
    ("threats", {"threats": []}),
    ("threats", {"threats": [[2.0, 5.0], [5.0, math.nan]]}),
    ("threats", {"threats": [[2.0, 5.0], [12.0, 5.0]]}),
    ("threats", {"threats": [[2.0, 5.0], [2.0, 5.0]]}),
    ("threats", {"threats": [1.0, 2.0, 3.0]}),
    ("threat_radii", {"threat_radii": [0.1, -0.1, 0.0]}),
    ("threat_radii", {"threat_radii": [0.1, 0.2]}),
    ("threat_radii", {"threat_radii": [0.1, math.inf, 0.0]}),
    ("targets", {"targets": [[3.0, 3.0], [11.0, 2.0]]}),
    ("targets", {"targets": [[3.0, -0.5]]}),
    ("targets", {"targets": [[3.0, math.inf]]}),
    ("targets", {"targets": [[0.5, 0.5]] * 200_000}),
    ("starts", {"starts": [[4.0, 0.0], [11.0, 0.0]]}),
    ("starts", {"starts": [[4.0, 0.5]]}),
    ("starts", {"starts": [[5.0, 0.0], [4.0, 0.0]]}),
    ("starts", {"starts": [[4.0, 0.0], [4.0, 0.0]]}),
    ("starts", {"starts": []}),
    ("starts", {"starts": [[math.nan, 0.0]]}),
    ("starts", {"threats": [[4.0, 0.3], [5.0, 6.0]], "threat_radii": [0.5, 0.0]}),
    ("goals", {"goals": [[4.0, 10.0]]}),
    ("goals", {"goals": [[4.0, 9.0], [5.0, 10.0], [6.0, 10.0]]}),
    ("goals", {"goals": [[4.0, 10.0], [5.0, 10.0], [16.0, 10.0]]}),
    ("goals", {"threats": [[4.0, 9.8], [5.0, 6.0]], "threat_radii": [0.5, 0.0]}),
    ("sensor_width", {"sensor_width": 0.0}),
    ("sensor_width", {"sensor_width": math.nan}),
    ("min_separation", {"min_separation": -0.1}),
    ("max_separation", {"max_separation": 0.1}),
    ("max_separation", {"max_separation": math.inf}),
    ("k", {"k": 0}),
    ("k", {"k": -3}),
    ("k", {"k": 2.5}),
    ("k", {"k": True}),
    ("threat_weight", {"threat_weight": 1.5}),
    ("threat_weight", {"threat_weight": -0.1}),
    ("samples", {"samples": 1}),
    ("samples", {"samples": "ten"}),
]


@pytest.mark.parametrize("key,change", BAD, ids=[f"{k}-{i}" for i, (k, _) in enumerate(BAD)])
def test_validation_names_the_key(key, change):
    with pytest.raises(PlaneWorldError, match=rf"^{key}: ") as info:
        PlaneWorld(**{**base(), **change})
    assert isinstance(info.value, ValueError)


def test_valid_world_defaults():
    w = PlaneWorld(**base())
    assert (w.n_vehicles, w.n_threats, w.n_targets) == (3, 3, 2)
    assert w.goals.tolist() == [[4.0, 10.0], [5.0, 10.0], [6.0, 10.0]]
    assert w.threat_radii.tolist() == [0.0, 0.0, 0.0]
    assert (w.sensor_width, w.min_separation, w.max_separation, w.k) == (1.0, 0.2, 2.0, 50)
    with pytest.raises(ValueError):
        w.threats[0, 0] = 1.0
    assert w == PlaneWorld(**base())
    assert w != PlaneWorld(**{**base(), "k": 5})


def test_no_targets_allowed():
    w = PlaneWorld(**{**base(), "targets": []})
    assert w.targets.shape == (0, 2)


def test_world_from_mapping():
    w = world_from_mapping({**base(), "k": 7})
    assert w.k == 7
    with pytest.raises(PlaneWorldError, match="^colour: "):
        world_from_mapping({**base(), "colour": "red"})
    d = base()
    del d["targets"]
    with pytest.raises(PlaneWorldError, match="^targets: "):
        world_from_mapping(d)


@pytest.mark.parametrize("seed", range(20))
def test_random_world_like_figure_3(seed):
    w = random_world(seed)
    assert w == random_world(seed)
    assert w != random_world(seed + 1)
    x0, x1, y0, y1 = w.area
    assert (x1 - x0, y1 - y0) == (10.0, 10.0)
    assert (w.n_vehicles, w.n_threats, w.n_targets) == (3, 20, 15)
    assert np.all(w.starts[:, 1] == y0) and np.all(w.goals[:, 1] == y1)
    gaps = np.diff(w.starts[:, 0])
    assert np.all((gaps > w.min_separation) & (gaps < w.max_separation))
    for p in np.vstack([w.threats, w.targets]):
        assert x0 < p[0] < x1 and y0 < p[1] < y1
    d = np.linalg.norm(w.threats[:, None] - np.vstack([w.starts, w.goals])[None], axis=2)
    assert d.min() > 0.5


def test_random_world_options():
    w = random_world(5, n_vehicles=5, n_threats=30, n_targets=3, threat_radius=0.3, k=9, samples=17)
    assert (w.n_vehicles, w.n_threats, w.n_targets, w.k, w.samples) == (5, 30, 3, 9, 17)
    assert np.all(w.threat_radii == 0.3)
    with pytest.raises(PlaneWorldError, match="^starts: "):
        random_world(0, n_vehicles=12, spacing=1.0)
    with pytest.raises(PlaneWorldError, match="^threats: "):
        random_world(0, n_threats=1)
    with pytest.raises(PlaneWorldError, match="^k: "):
        random_world(0, k=0)
