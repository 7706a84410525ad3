"""Lattice mission figures of the radio and the returns.

``links``: a link x stage map of each adjacent link's state (up, down, dropped for range,
dropped for a fault; :func:`coordinator.mission.analysis.link_states`) above the return per
stage against the centralised run. ``returns``: return per stage and cumulative,
decentralised against centralised, diverging stages marked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch

from coordinator.mission.analysis import LinkState

from .palette import CENTRALISED, DECENTRALISED, LINK_COLOURS
from .report_data import Comparison, Flight, LinkMap
from .style import MARK_ALPHA, MARK_COLOUR, new_figure, save

__all__ = ["LINK_COLOURS", "draw_links", "draw_returns"]

_ORDER = tuple(LinkState)
_DECENTRALISED, _CENTRALISED = DECENTRALISED, CENTRALISED


def _returns_panel(ax: Axes, cmp: Comparison, *, cumulative: bool) -> None:
    """One flight's returns against the other's, by stage."""
    def values(f: Flight) -> np.ndarray:
        return f.cumulative if cumulative else f.stage_returns

    stages = np.arange(cmp.decentralised.stage_returns.shape[0])
    for k in cmp.diverging_stages:
        ax.axvspan(k - 0.5, k + 0.5, color=MARK_COLOUR, alpha=MARK_ALPHA, linewidth=0, zorder=0)
    ax.plot(np.arange(cmp.centralised.stage_returns.shape[0]), values(cmp.centralised), color=_CENTRALISED,
            linewidth=2.6, linestyle="--", marker="s", markersize=4, label="centralised", zorder=2)
    ax.plot(stages, values(cmp.decentralised), color=_DECENTRALISED, linewidth=1.8, marker="o", markersize=4,
            label="decentralised", zorder=3)
    ax.axhline(0.0, color="black", linewidth=0.6, zorder=1)
    ax.set_xlabel("stage")
    ax.set_ylabel("cumulative return" if cumulative else "return per stage")
    ax.set_xlim(-0.5, max(len(stages), 1) - 0.5)
    ax.legend(fontsize=8, frameon=False)


def draw_links(links: LinkMap, path_png: str | Path, title: str = "") -> Path:
    """The link x stage map (left) and the return per stage against centralised (right)."""
    states = links.states
    n_stages = len(states)
    n_links = len(states[0]) if states else 0
    codes = np.array([[_ORDER.index(s) for s in row] for row in states], dtype=float).reshape(n_stages, n_links)
    fig, (ax, ax_r) = new_figure(2, width=13.0, height=max(3.5, min(8.0, 0.35 * n_links + 2.5)))
    cmap = ListedColormap([LINK_COLOURS[s] for s in _ORDER])
    ax.imshow(codes.T, origin="lower", cmap=cmap, vmin=-0.5, vmax=len(_ORDER) - 0.5, aspect="auto",
              interpolation="nearest", extent=(-0.5, n_stages - 0.5, -0.5, n_links - 0.5))
    ax.set_yticks(range(n_links), [f"{a}-{a + 1}" for a in range(n_links)])
    ax.set_xlabel("stage")
    ax.set_ylabel("link (UAVs)")
    ax.set_title("link state per stage", fontsize=10)
    counts = {s: int(sum(row.count(s) for row in states)) for s in _ORDER}
    ax.legend(handles=[Patch(facecolor=LINK_COLOURS[s], edgecolor="black", label=f"{s} ({counts[s]})")
                       for s in _ORDER],
              loc="upper left", bbox_to_anchor=(0.0, -0.15), ncol=4, fontsize=8, frameon=False)
    _returns_panel(ax_r, links.comparison, cumulative=False)
    ax_r.set_title("return per stage", fontsize=10)
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path_png)


def draw_returns(cmp: Comparison, path_png: str | Path, title: str = "") -> Path:
    """Return per stage (left) and cumulative (right), decentralised against centralised."""
    fig, (ax, ax_c) = new_figure(2, width=12.0, height=4.5)
    _returns_panel(ax, cmp, cumulative=False)
    ax.set_title("return per stage", fontsize=10)
    _returns_panel(ax_c, cmp, cumulative=True)
    ratio = (float(np.sum(cmp.decentralised.stage_returns)), float(np.sum(cmp.centralised.stage_returns)))
    ax_c.set_title(f"cumulative: {ratio[0]:g} against {ratio[1]:g}", fontsize=10)
    if title:
        fig.suptitle(title, fontsize=10)
    return save(fig, path_png)
