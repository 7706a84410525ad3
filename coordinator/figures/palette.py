"""The colours every picture of a run shares: figures and recordings (no matplotlib here).

UAV ``n`` has one colour everywhere; the field is a diverging red-white-blue map centred on 0
(hazards red, opportunities blue), so the UAV colours are tab10's without its red and blue;
link states, marks of divergence and the algorithms of a sweep have their own.
"""

from __future__ import annotations

from coordinator.mission.analysis import LinkState

from .sweep_data import Algorithm

__all__ = ["UAV_COLOURS", "LINK_COLOURS", "MARK_COLOUR", "DECENTRALISED", "CENTRALISED", "ALGORITHM_COLOURS",
           "uav_colour", "rgb"]

#: Path colours, cycled: tab10 without its red and blue (the field's ends) and grey.
UAV_COLOURS: tuple[str, ...] = ("#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")
#: Colour of each link state.
LINK_COLOURS: dict[LinkState, str] = {
    LinkState.UP: "#d9f0d3",
    LinkState.DOWN: "#4d4d4d",
    LinkState.RANGE: "#fdb863",
    LinkState.FAULT: "#b2182b",
}
#: Diverging stages and differing steps.
MARK_COLOUR = "#ffd700"
#: The two runs in plots of return.
DECENTRALISED, CENTRALISED = "#1f77b4", "#7f7f7f"
#: Each algorithm in every panel of a sweep's figure.
ALGORITHM_COLOURS: dict[Algorithm, str] = {
    Algorithm.OPTIMAL: "#1f77b4",
    Algorithm.BEST_LEADER: "#ff7f0e",
    Algorithm.BEST_PATHS: "#2ca02c",
}


def uav_colour(n: int) -> str:
    """Colour of UAV ``n`` (0-based)."""
    return UAV_COLOURS[n % len(UAV_COLOURS)]


def rgb(colour: str) -> tuple[int, int, int]:
    """``"#rrggbb"`` as an RGB triple of 0..255."""
    value = colour.lstrip("#")
    return int(value[0:2], 16), int(value[2:4], 16), int(value[4:6], 16)
