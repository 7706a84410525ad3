"""Figures of the plane world in the style of the paper's Figures 3-5 and 9.

Threats are dots (with their keep-out circle if the radius is positive), targets diamonds,
the Voronoi graph thin grey, every candidate path faint, the chosen paths bold with their
sensor footprint (a translucent band of width w in data units: one compound path of
segment rectangles and waypoint discs, filled once), starts and goals marked.
:func:`draw_plane` draws a :class:`~coordinator.figures.report_data.PlaneScene` (what a plane
report's ``world`` holds); :func:`plot_plane` draws a world and candidate sets as planned.
Uses matplotlib's Agg backend; the only side effect is the PNG written.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from matplotlib.collections import LineCollection
from matplotlib.patches import Circle, PathPatch
from matplotlib.path import Path as MplPath

from .report_data import PlaneScene, plane_scene
from .style import new_figure, save

if TYPE_CHECKING:
    from planners.plane.candidates import VehicleCandidates
    from planners.plane.voronoi import VoronoiGraph
    from planners.plane.world import PlaneWorld

__all__ = ["PLANE_COLOURS", "footprint_path", "draw_plane", "plot_plane"]

#: Colour of UAV n's candidates and chosen path, cycled.
PLANE_COLOURS: tuple[str, ...] = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink",
                                  "tab:cyan")


def footprint_path(polyline: npt.ArrayLike, width: float, *, arc_points: int = 48) -> MplPath:
    """A compound path whose filled area is the set of points within ``width / 2`` of a polyline.

    Parameters
    ----------
    polyline : array_like, shape (m, 2)
    width : float
        Sensor footprint width w (km).
    arc_points : int
        Vertices of the polygon approximating each end disc.

    Returns
    -------
    matplotlib.path.Path
        One disc per waypoint and one rectangle per non-degenerate segment, all
        counter-clockwise, so that a single fill (non-zero winding) paints the union once
        and a translucent footprint has uniform shade.

    Notes
    -----
    O(m * arc_points).  The footprint of paper Section 2, Example 2 (a target within w/2
    is sensed).
    """
    line = np.asarray(polyline, dtype=np.float64).reshape(-1, 2)
    r = width / 2.0
    ang = np.linspace(0.0, 2.0 * np.pi, arc_points, endpoint=False)
    circle = np.column_stack([np.cos(ang), np.sin(ang)]) * r
    polys = [circle + p for p in line]
    for a, b in zip(line[:-1], line[1:]):
        d = b - a
        n = float(np.hypot(*d))
        if n == 0.0:
            continue
        off = np.array([-d[1], d[0]]) / n * r  # left normal: a-off, b-off, b+off, a+off is CCW
        polys.append(np.array([a - off, b - off, b + off, a + off]))
    verts, codes = [], []
    for poly in polys:
        verts.extend(poly.tolist() + [poly[0].tolist()])
        codes.extend([MplPath.MOVETO] + [MplPath.LINETO] * (len(poly) - 1) + [MplPath.CLOSEPOLY])
    return MplPath(np.array(verts), np.array(codes, dtype=np.uint8))


def draw_plane(
    scene: PlaneScene,
    choices: Sequence[int | None] | None,
    path_png: str | Path,
    title: str = "",
    *,
    dpi: int = 120,
) -> Path:
    """Draw a plane scene, its candidates and a chosen team plan to a PNG.

    Parameters
    ----------
    scene : PlaneScene
    choices : sequence of int or None
        Chosen candidate index per UAV; None (or a negative entry) draws no chosen path
        for that UAV (Figure 3/4 style).
    path_png : str or Path
        Output file (its directory must exist).
    title : str
        Figure title; the legend also gives the targets sensed and length per UAV.
    dpi : int

    Returns
    -------
    Path
        The PNG written.

    Notes
    -----
    O(V + E + sum of candidate waypoints).  Paper Figures 3-5 and 9 (Example 2).
    """
    x0, x1, y0, y1 = scene.area
    fig, (ax,) = new_figure(1, width=7.0, height=7.0 * (y1 - y0) / (x1 - x0) + 0.6)
    pos = scene.nodes
    if scene.edges.size:
        segs = np.stack([pos[scene.edges[:, 0]], pos[scene.edges[:, 1]]], axis=1)
        ax.add_collection(LineCollection(list(segs[~scene.blocked]), colors="0.7", linewidths=0.6, zorder=1))
        if np.any(scene.blocked):
            ax.add_collection(
                LineCollection(list(segs[scene.blocked]), colors="0.8", linewidths=0.5, linestyles=":", zorder=1)
            )
    for n, cands in enumerate(scene.candidates):
        colour = PLANE_COLOURS[n % len(PLANE_COLOURS)]
        if cands:
            ax.add_collection(LineCollection([c.waypoints for c in cands], colors=colour, linewidths=0.6,
                                             alpha=0.18, zorder=2))
    chosen = list(choices) if choices is not None else [-1] * len(scene.candidates)
    team_t, team_l = 0, 0.0
    for n, (cands, i) in enumerate(zip(scene.candidates, chosen)):
        if i is None or i < 0 or i >= len(cands):
            continue
        colour = PLANE_COLOURS[n % len(PLANE_COLOURS)]
        cand = cands[i]
        line = cand.waypoints
        ax.add_patch(PathPatch(footprint_path(line, scene.sensor_width), facecolor=colour, edgecolor="none",
                               alpha=0.18, zorder=3))
        team_t += len(cand.targets)
        team_l += cand.length_km
        # earlier UAVs drawn wider, so that shared corridors show every colour
        ax.plot(line[:, 0], line[:, 1], color=colour, linewidth=max(1.2, 3.4 - 0.8 * n), zorder=5,
                label=f"UAV {n}: path {i}, {len(cand.targets)} targets, {cand.length_km:.2f} km")
        hit = list(cand.targets)
        ax.scatter(scene.targets[hit, 0], scene.targets[hit, 1], marker="D", s=46, facecolor="none",
                   edgecolor=colour, linewidth=1.4, zorder=7)
    if len(scene.targets):
        ax.scatter(scene.targets[:, 0], scene.targets[:, 1], marker="D", s=22, color="tab:red", zorder=6,
                   label=f"targets ({len(scene.targets)})")
    ax.scatter(scene.threats[:, 0], scene.threats[:, 1], marker="o", s=18, color="black", zorder=6,
               label=f"threats ({len(scene.threats)})")
    for (x, y), r in zip(scene.threats, scene.threat_radii):
        if r > 0:
            ax.add_patch(Circle((x, y), r, facecolor="black", alpha=0.08, edgecolor="black", linewidth=0.6, zorder=4))
    ax.scatter(scene.starts[:, 0], scene.starts[:, 1], marker="^", s=60, color="tab:blue", edgecolor="black", zorder=8)
    ax.scatter(scene.goals[:, 0], scene.goals[:, 1], marker="s", s=30, color="white", edgecolor="black", zorder=8)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")
    if any(i is not None and i >= 0 for i in chosen):
        title = f"{title}  [team: {team_t} targets, {team_l:.2f} km]" if title else f"team: {team_t} targets"
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return save(fig, path_png, dpi=dpi)


def plot_plane(
    world: PlaneWorld,
    candidates: Sequence[VehicleCandidates],
    choices: Sequence[int] | None,
    path_png: str | Path,
    title: str = "",
    *,
    graph: VoronoiGraph | None = None,
    dpi: int = 120,
) -> Path:
    """Draw a plane world, its candidate sets and a chosen team plan to a PNG (:func:`draw_plane`).

    ``graph`` is reused if given, else rebuilt from ``world``. The scene drawn is exactly what a
    plane report's ``world`` object holds (:func:`coordinator.central.plane.plane_world_json`).
    """
    from coordinator.central.plane import plane_world_json

    return draw_plane(plane_scene(plane_world_json(world, candidates, graph)), choices, path_png, title, dpi=dpi)
