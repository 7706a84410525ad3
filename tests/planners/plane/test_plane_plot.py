"""The plane figure is written as a valid PNG, with and without a chosen plan."""

from __future__ import annotations

import numpy as np

from coordinator.plane_plot import footprint_patches, plot_plane
from planners.plane.candidates import team_candidates
from planners.plane.world import random_world


def test_plot_plane_writes_png(tmp_path):
    w = random_world(4, threat_radius=0.2)
    team = team_candidates(w)
    best = [int(np.argmax(vc.returns)) for vc in team]
    for name, choices in (("plan.png", best), ("cands.png", None)):
        out = plot_plane(w, team, choices, tmp_path / "sub" / name, "seed 4")
        data = out.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_footprint_patch_count():
    line = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    patches = footprint_patches(line, 1.0)
    assert len(patches) == 4 + 2  # one disc per waypoint, one band per non-degenerate segment
