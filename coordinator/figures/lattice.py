"""Lattice figures (paper Example 1): the flown paths over the field, and the mission against centralised.

``paths`` is Figures 8 and 10 without the planned look-ahead: the field as an image (row =
stage, upwards), each UAV's flown path over it, the rows still ahead above the last stage.
``compare`` draws the decentralised and the centralised flights side by side over the same
field and colour scale, with the stages where they parted marked in gold.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes

from .report_data import Comparison, Flight, LatticeWorld
from .style import MARK_ALPHA, MARK_COLOUR, draw_field, draw_flight, new_figure, save

__all__ = ["draw_paths", "draw_compare"]


def _rows(world: LatticeWorld, flight: Flight) -> int:
    """Rows drawn: those flown, and the look-ahead the last stage saw (as far as the field goes)."""
    return min(world.field.shape[0], flight.trajectory.shape[0] + world.lookahead)


def _finish(ax: Axes, world: LatticeWorld, flight: Flight, title: str) -> None:
    stages = flight.trajectory.shape[0] - 1
    ax.axhline(stages, color="black", linewidth=0.8, linestyle=":", zorder=2)  # where the team is now
    ax.set_title(f"{title}: return {float(np.sum(flight.stage_returns)):g}", fontsize=10)


def draw_paths(world: LatticeWorld, flight: Flight, path_png: str | Path, title: str = "flown paths") -> Path:
    """The field and each UAV's flown path; returns the PNG written."""
    rows = _rows(world, flight)
    fig, (ax,) = new_figure(1, width=7.0, height=max(4.0, min(10.0, 0.22 * rows + 1.5)))
    img = draw_field(ax, world, rows)
    draw_flight(ax, flight)
    _finish(ax, world, flight, title)
    fig.colorbar(img, ax=ax, label="return (hazards < 0 < opportunities)", shrink=0.8)
    ax.legend(loc="upper left", fontsize=7, frameon=True, framealpha=0.8)
    return save(fig, path_png)


def _mark_divergence(ax: Axes, cmp: Comparison, flown: Flight | None) -> None:
    """Gold bands at the rows a diverging stage stepped onto; on the flown side, the differing steps."""
    for k in cmp.diverging_stages:
        ax.axhspan(k + 0.5, k + 1.5, color=MARK_COLOUR, alpha=MARK_ALPHA, linewidth=0, zorder=1)
    if flown is None:
        return
    for k, agents in cmp.differences:
        if agents and k + 1 < flown.trajectory.shape[0]:
            xs = flown.trajectory[k + 1, list(agents)]
            ax.plot(xs, [k + 1] * len(xs), "X", color=MARK_COLOUR, markeredgecolor="black", markersize=9, zorder=5)


def draw_compare(cmp: Comparison, path_png: str | Path, title: str = "") -> Path:
    """Decentralised (left) and centralised (right) over the same field; returns the PNG written."""
    rows = max(_rows(cmp.world, cmp.decentralised), _rows(cmp.world, cmp.centralised))
    fig, axes = new_figure(2, width=12.0, height=max(4.0, min(10.0, 0.22 * rows + 1.5)))
    img = None
    for ax, flight, name in ((axes[0], cmp.decentralised, "decentralised"), (axes[1], cmp.centralised, "centralised")):
        img = draw_field(ax, cmp.world, rows)
        draw_flight(ax, flight, label=ax is axes[0])
        _mark_divergence(ax, cmp, flight if flight is cmp.decentralised else None)
        _finish(ax, cmp.world, flight, name)
    axes[1].sharey(axes[0])
    if cmp.first_divergence is None and not cmp.differences:
        note = "the same flight"
    else:
        note = f"first divergence at stage {cmp.first_divergence}; differing stages {list(cmp.diverging_stages)}"
    fig.suptitle(f"{title}  [{note}]" if title else note, fontsize=10)
    assert img is not None
    fig.colorbar(img, ax=axes, label="return", shrink=0.8)
    axes[0].legend(loc="upper left", fontsize=7, frameon=True, framealpha=0.8)
    return save(fig, path_png)
