"""The figure of a sweep: its table of runs drawn as panels of one PNG (no missions are run).

Return ratio against each axis that varies; violations per 10,000 vehicle-stages; messages
per stage and the median stage latency against N (or the first varying axis when N is fixed).
Each line is one algorithm, in the same colour in every panel; error bars are 95 %
Student-t intervals over the runs pooled at each point. The statistics are
:func:`coordinator.figures.sweep_data.sweep_statistics`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from .palette import ALGORITHM_COLOURS
from .style import new_grid, save
from .sweep_data import Axis, Curve, Panel, SweepStatistics, ViolationRate, sweep_statistics

__all__ = ["ALGORITHM_COLOURS", "plot_sweep", "draw_sweep"]

#: Panels per row of the figure, by the number of panels.
_COLUMNS = {4: 2, 5: 3, 6: 3}
#: Neighbouring algorithms' points are set apart by this fraction of the axis span, so their bars stay visible.
_DODGE = 0.012


def _dodge(curves: tuple[Curve, ...], span: float) -> list[float]:
    """The x offset of each curve: centred on the true value."""
    k = len(curves)
    return [(i - (k - 1) / 2) * _DODGE * span for i in range(k)]


def _draw_panel(ax: Axes, panel: Panel, *, title: str, xlabel: str, scale: float = 1.0) -> None:
    """Each algorithm's means (line and markers) and their intervals (error bars); ``scale`` multiplies y."""
    xs = sorted({p.x for c in panel.curves for p in c.points})
    span = (xs[-1] - xs[0]) if len(xs) > 1 else 1.0
    for curve, dx in zip(panel.curves, _dodge(panel.curves, span)):
        if not curve.points:
            continue
        colour = ALGORITHM_COLOURS[curve.algorithm]
        x = [p.x + dx for p in curve.points]
        ax.plot(x, [p.estimate.mean * scale for p in curve.points], color=colour, linewidth=1.8, marker="o",
                markersize=5, zorder=3)
        bars = [(xi, p.estimate) for xi, p in zip(x, curve.points) if p.estimate.half_width is not None]
        if bars:
            ax.errorbar([b[0] for b in bars], [e.mean * scale for _, e in bars],
                        yerr=[(e.half_width or 0.0) * scale for _, e in bars], fmt="none", ecolor=colour,
                        elinewidth=1.2, capsize=3, zorder=2)
    if panel.empty:
        ax.text(0.5, 0.5, "not measured in any run", transform=ax.transAxes, ha="center", va="center",
                fontsize=9, color="0.4")
    if panel.axis.integer:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel(xlabel)
    ax.set_title(f"{title}\n{panel.pooled}, 95 % t-interval", fontsize=9)
    ax.grid(True, linewidth=0.4, alpha=0.5)


def _draw_violations(ax: Axes, rates: tuple[ViolationRate, ...]) -> None:
    """One bar per algorithm, labelled with its counts."""
    heights = [r.per_10k or 0.0 for r in rates]
    ax.bar(range(len(rates)), heights, color=[ALGORITHM_COLOURS[r.algorithm] for r in rates],
           edgecolor="black", linewidth=0.8, zorder=2)
    for i, r in enumerate(rates):
        text = "no stages" if r.per_10k is None else f"{r.per_10k:.3g}\n({r.violations} / {r.vehicle_stages:,})"
        ax.annotate(text, (i, heights[i]), xytext=(0, 3), textcoords="offset points", ha="center", va="bottom",
                    fontsize=8)
    ax.set_xticks(range(len(rates)), [r.algorithm.value for r in rates])
    ax.set_ylim(0, max(max(heights) * 1.35, 1.0))
    ax.set_ylabel("violations per 10,000 vehicle-stages")
    ax.set_title("separation violations\nsum over all runs / vehicle-stages flown", fontsize=9)
    ax.grid(True, axis="y", linewidth=0.4, alpha=0.5)


def _scale_label(stats: SweepStatistics) -> str:
    """The x label of the scale panels, saying which axis stands in when N is fixed."""
    axis = stats.scale_axis
    return axis.label if axis is Axis.N_VEHICLES else f"{axis.label} ({Axis.N_VEHICLES.value} does not vary)"


def draw_sweep(stats: SweepStatistics, path_png: str | Path, title: str = "") -> Path:
    """Draw ``stats`` as one PNG: ratio panels first, then violations, messages and latency."""
    n = len(stats.ratio) + 3
    fig, axes = new_grid(n, _COLUMNS.get(n, 4), width=4.6, height=3.7)
    for ax, panel in zip(axes, stats.ratio):
        _draw_panel(ax, panel, title=f"return ratio against {panel.axis.value}", xlabel=panel.axis.label)
        ax.set_ylabel(panel.outcome.label)
    ax_v, ax_m, ax_l = axes[len(stats.ratio):]
    _draw_violations(ax_v, stats.violations)
    _draw_panel(ax_m, stats.messages, title=f"messages per stage against {stats.scale_axis.value}",
                xlabel=_scale_label(stats))
    ax_m.set_ylabel(stats.messages.outcome.label)
    _draw_panel(ax_l, stats.latency, title=f"median stage latency against {stats.scale_axis.value}",
                xlabel=_scale_label(stats), scale=1e3)
    ax_l.set_ylabel("stage latency, median per run (ms)")
    fig.tight_layout()
    # Above the panels, sized in inches so the gap is the same whatever the number of rows.
    handles = [Line2D([], [], color=ALGORITHM_COLOURS[a], marker="o", linewidth=1.8, label=a.value)
               for a in stats.algorithms]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=len(handles), frameon=False,
               fontsize=9)
    heading = f"{title}\n{stats.summary()}" if title else stats.summary()
    fig.suptitle(heading, fontsize=10, y=1.0 + 0.4 / fig.get_figheight(), va="bottom")
    return save(fig, path_png)


def plot_sweep(rows: Any, path_png: str | Path, title: str = "", *, source: str = "runs") -> Path:
    """The figure of a sweep's table of runs (rows, or a pyarrow Table), written as a PNG.

    Raises
    ------
    ScenarioError
        The table cannot be drawn (see :func:`~coordinator.figures.sweep_data.sweep_statistics`;
        errors name ``source``), or the PNG cannot be written.
    """
    return draw_sweep(sweep_statistics(rows, source=source), path_png, title)
