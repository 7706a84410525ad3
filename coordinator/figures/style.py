"""What every figure shares: the headless backend, the colours, the lattice field image, saving.

Colours are chosen to stay apart: the field is a diverging red-white-blue map centred on 0
(hazards red, opportunities blue), so UAV paths use the qualitative colours that are
neither red nor blue, each outlined in black, and marks of divergence are gold.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.patheffects as pe  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.colors import TwoSlopeNorm  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.image import AxesImage  # noqa: E402

from scenario import ScenarioError  # noqa: E402

from .palette import MARK_COLOUR, UAV_COLOURS, uav_colour  # noqa: E402
from .report_data import Flight, LatticeWorld  # noqa: E402

__all__ = ["UAV_COLOURS", "MARK_COLOUR", "MARK_ALPHA", "FIELD_CMAP", "uav_colour", "outline", "draw_field", "draw_flight",
           "new_figure", "new_grid", "save"]

#: Bands of diverging stages are MARK_COLOUR at this opacity.
MARK_ALPHA = 0.35
#: Hazards (negative) red, opportunities (positive) blue, 0 white.
FIELD_CMAP = "RdBu"


def outline(width: float) -> list[pe.AbstractPathEffect]:
    """A black outline under a line of ``width`` points, so it reads on any field colour."""
    return [pe.Stroke(linewidth=width + 1.6, foreground="black"), pe.Normal()]


def draw_field(ax: Axes, world: LatticeWorld, rows: int) -> AxesImage:
    """The field's rows ``0 .. rows - 1`` as an image: x = lateral position, y = row (stage) upwards."""
    values = world.field[:rows]
    bound = float(np.max(np.abs(values))) if values.size else 1.0
    bound = bound if bound > 0 else 1.0
    x0 = world.x_min - 0.5
    img = ax.imshow(values, origin="lower", cmap=FIELD_CMAP, norm=TwoSlopeNorm(0.0, -bound, bound),
                    extent=(x0, x0 + values.shape[1], -0.5, values.shape[0] - 0.5), aspect="auto",
                    interpolation="nearest", zorder=0)
    ax.set_xlabel("lateral position x")
    ax.set_ylabel("row (stage)")
    return img


def draw_flight(ax: Axes, flight: Flight, *, width: float = 2.2, label: bool = True) -> None:
    """Every UAV's flown path (row = stage), its start a circle and its last position a triangle."""
    traj = flight.trajectory
    rows = np.arange(traj.shape[0])
    for n in range(traj.shape[1]):
        colour = uav_colour(n)
        ax.plot(traj[:, n], rows, color=colour, linewidth=width, path_effects=outline(width), zorder=3,
                label=f"UAV {n}" if label else None)
        ax.plot([traj[0, n]], [0], "o", color=colour, markeredgecolor="black", markersize=6, zorder=4)
        ax.plot([traj[-1, n]], [rows[-1]], "^", color=colour, markeredgecolor="black", markersize=8, zorder=4)


def new_figure(ncols: int, *, width: float, height: float) -> tuple[Figure, list[Axes]]:
    """A figure of ``ncols`` panels side by side."""
    fig, axes = plt.subplots(1, ncols, figsize=(width, height), squeeze=False)
    return fig, list(axes[0])


def new_grid(n: int, ncols: int, *, width: float, height: float) -> tuple[Figure, list[Axes]]:
    """A figure of ``n`` panels in rows of ``ncols`` (``width`` x ``height`` inches each); spare cells hidden."""
    nrows = -(-n // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, height * nrows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def save(fig: Figure, path: str | Path, *, dpi: int = 120) -> Path:
    """Write ``fig`` as a PNG and close it.

    Raises
    ------
    ScenarioError
        The file cannot be written (key ``-o``).
    """
    out = Path(path)
    try:
        fig.savefig(out, dpi=dpi, bbox_inches="tight", format="png")
    except OSError as exc:
        raise ScenarioError(f"cannot write the figure: {exc.strerror or exc}", source=str(out), key=None) from exc
    finally:
        plt.close(fig)
    return out
