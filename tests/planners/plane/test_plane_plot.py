"""The plane figure is written as a valid PNG, with and without a chosen plan."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from coordinator.figures.plane import footprint_path, plot_plane
from planners.plane.candidates import team_candidates
from planners.plane.world import random_world

pytestmark = pytest.mark.unit


def test_plot_plane_writes_png(tmp_path):
    w = random_world(4, threat_radius=0.2)
    team = team_candidates(w)
    best = [int(np.argmax(vc.returns)) for vc in team]
    for name, choices in (("plan.png", best), ("cands.png", None)):
        out = plot_plane(w, team, choices, tmp_path / name, "seed 4")
        data = out.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_footprint_path_is_the_w_over_2_buffer():
    line = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    path = footprint_path(line, 1.0, arc_points=64)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.0, 2.5, size=(4000, 2))
    # distance to the L-shaped polyline, computed directly
    d1 = np.hypot(np.clip(pts[:, 0], 0, 1) - pts[:, 0], pts[:, 1])
    d2 = np.hypot(pts[:, 0] - 1.0, np.clip(pts[:, 1], 0, 2) - pts[:, 1])
    d = np.minimum(d1, d2)
    inside = np.zeros(len(pts), dtype=bool)
    for poly in path.to_polygons():
        inside |= MplPath(poly).contains_points(pts)
    clear = np.abs(d - 0.5) > 0.01  # away from the polygonal approximation of the discs
    assert np.array_equal(inside[clear], (d <= 0.5)[clear])
