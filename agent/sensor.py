"""What a UAV can sense: the field inside its own look-ahead window, nothing more."""

from __future__ import annotations

import numpy as np

from planners import FieldWindow, LatticeSpec

__all__ = ["LatticeSensor"]


class LatticeSensor:
    """The onboard sensor of a lattice UAV.

    The agent process loads the scenario's field, but its protocol code only ever sees
    it through :meth:`window`: rows ``k+1 .. k+L`` and the columns the vehicle can
    reach within them (``position ± L max|u|``, clipped to the field).

    Parameters
    ----------
    field : ndarray of float64, shape (rows, W)
        The true field; row ``y`` is longitudinal step ``y``.
    x_min : int
        Lateral position of column 0.
    spec : LatticeSpec
    """

    def __init__(self, field: np.ndarray, x_min: int, spec: LatticeSpec) -> None:
        self._field = np.asarray(field, dtype=np.float64)
        self._x_min = int(x_min)
        self._spec = spec

    def window(self, stage: int, position: int) -> FieldWindow:
        """Returns of rows ``stage+1 .. stage+L`` around ``position`` (read-only copy)."""
        L, reach = self._spec.lookahead, self._spec.reach
        width = self._field.shape[1]
        lo = max(0, int(position) - self._x_min - reach)
        hi = min(width, int(position) - self._x_min + reach + 1)
        rows = self._field[stage + 1 : stage + 1 + L, lo:hi].copy()
        if rows.shape[0] != L:
            raise IndexError(f"stage {stage}: the field has no rows {stage + 1}..{stage + L}")
        rows.setflags(write=False)
        return FieldWindow(self._x_min + lo, rows)
