"""The centralised runs: the reference every decentralised mission is compared with.

:mod:`coordinator.central.lattice`
    The receding-horizon lattice run (``coopsearch simulate``) -> :class:`SimulationResult`.
:mod:`coordinator.central.plane`
    The plane world planned end to end (one decision a UAV) -> ``PlaneResult``; imported on
    its own, as it brings the plane's geometry stack (scipy, networkx) that lattice runs never need.
"""

from .lattice import PlannedStage, SimulationResult, collected_returns, simulate, sum_in_order

__all__ = ["PlannedStage", "SimulationResult", "simulate", "collected_returns", "sum_in_order"]
