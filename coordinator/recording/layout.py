"""Where a recording puts things: entity paths, colours, coordinates and the blueprint.

One layout for every run, so a recording of ``simulate`` and one of ``mission`` open alike and
the tests read them back by the same names (``docs/formats.md``, "Recordings"):

* ``world/…`` — the map: the field (lattice) or threats, targets and the Voronoi graph (plane),
  the UAVs, their trails and committed plans, the centralised plans, links, markers (an entity
  holds the whole team: point or strip ``n`` is UAV ``n``'s);
* ``links/A-B/…`` — per adjacent pair: messages per stage (both directions);
* ``plots/…`` — scalar series: returns, latency, messages;
* ``log/…`` — text: faults applied, the coordinator's events, per-stage notes;
* ``agents/N/…`` — what agent N knows (``--record-agents``), written by the agent itself.

Lattice coordinates: the field is an image of one pixel per position and row, so lateral position
``x`` on row ``k`` is the point ``(x - x_min + 0.5, k + 0.5)``. Plane coordinates are the world's
own (km).
"""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from agent.recording import AGENTS_ROOT, field_image
from coordinator.figures.palette import LINK_COLOURS as FIGURE_LINK_COLOURS
from coordinator.figures.palette import rgb
from coordinator.figures.palette import uav_colour as figure_uav_colour
from coordinator.mission.analysis import LinkState

if TYPE_CHECKING:
    import rerun.blueprint as rrb

__all__ = [
    "APPLICATION_ID", "Timeline", "WORLD", "FIELD", "UAVS", "TRAILS", "PLANS", "CENTRAL", "REFERENCE", "LINKS_MAP",
    "CONTINGENCY", "VIOLATIONS", "LINKS", "PLOTS", "LOG_FAULTS", "LOG_EVENTS", "THREATS", "TARGETS", "GRAPH",
    "uav_colour", "LINK_COLOURS", "field_image", "lattice_points", "link_entity", "blueprint",
]

#: The rerun application every coopsearch recording belongs to.
APPLICATION_ID = "coopsearch"


class Timeline(StrEnum):
    """The recording's timelines."""

    STAGE = "stage"  # sequence: the stage number
    TIME = "time"  # duration since the first stage started, on the team's clock (missions)


WORLD = "world"
FIELD = "world/field"
UAVS = "world/uavs"
TRAILS = "world/trails"
PLANS = "world/plans"
CENTRAL = "world/central"
REFERENCE = "world/reference"
LINKS_MAP = "world/links"
CONTINGENCY = "world/contingency"
VIOLATIONS = "world/violations"
THREATS = "world/threats"
TARGETS = "world/targets"
GRAPH = "world/graph"
LINKS = "links"
PLOTS = "plots"
LOG_FAULTS = "log/faults"
LOG_EVENTS = "log/events"

#: Link colours on the map, by state (the figures' colours).
LINK_COLOURS: dict[LinkState, tuple[int, int, int]] = {state: rgb(c) for state, c in FIGURE_LINK_COLOURS.items()}


def uav_colour(n: int) -> tuple[int, int, int]:
    """UAV ``n``'s colour, as in every figure of a run."""
    return rgb(figure_uav_colour(n))


def lattice_points(xs: np.ndarray, rows: np.ndarray | int, x_min: int) -> np.ndarray:
    """Lateral positions ``xs`` on ``rows`` as points of the field image, ``(n, 2)``."""
    x = np.asarray(xs, dtype=np.float64).reshape(-1)
    y = np.broadcast_to(np.asarray(rows, dtype=np.float64), x.shape)
    return np.stack([x - x_min + 0.5, y + 0.5], axis=1)


def link_entity(a: int) -> str:
    """The entity of the link between UAVs ``a`` and ``a + 1``."""
    return f"{LINKS}/{a}-{a + 1}"


def blueprint(*, mission: bool, agents: int = 0) -> rrb.Blueprint:
    """The layout a recording opens on: the map, the plots beside it, the logs below.

    ``agents`` adds a tab per agent's own view (``--record-agents``).
    """
    import rerun.blueprint as rrb

    plots = [
        rrb.TimeSeriesView(origin=f"{PLOTS}/return", name="return per stage"),
        rrb.TimeSeriesView(origin=f"{PLOTS}/cumulative", name="cumulative return"),
    ]
    if mission:
        plots += [
            rrb.TimeSeriesView(origin=f"{PLOTS}/latency", name="stage latency (s)"),
            rrb.TimeSeriesView(origin=f"{PLOTS}/messages", name="messages per stage"),
        ]
    world = rrb.Spatial2DView(origin=WORLD, name="team")
    main: rrb.Container | rrb.Spatial2DView = world
    if agents:
        views = [rrb.Spatial2DView(origin=f"{AGENTS_ROOT}/{n}", name=f"agent {n}") for n in range(agents)]
        main = rrb.Tabs(world, *views, active_tab=0)
    logs = rrb.Horizontal(
        rrb.TextLogView(origin="log", name="faults and events"),
        rrb.TimeSeriesView(origin=LINKS, name="messages per link"),
    ) if mission else rrb.TextLogView(origin="log", name="log")
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(main, rrb.Vertical(*plots), column_shares=[3, 2]), logs, row_shares=[3, 1]),
        rrb.TimePanel(timeline=Timeline.STAGE.value),
        collapse_panels=True,
    )
