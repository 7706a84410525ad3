"""A tiny recording written with rerun's SDK, as coopsearch's recorder would write one.

Three points on a ``stage`` sequence timeline (one pure red, one pure green, one pure blue, so
that a screenshot shows whether the viewer drew the recording), a scalar series, a text log
and a blueprint laying out a 2D view beside a time series. Importable from this directory
as ``_recording`` (its ``conftest.py`` makes the ``recording`` fixture of it).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["APPLICATION_ID", "POINT_COLOURS", "STAGES", "write_recording"]

APPLICATION_ID = "coopsearch"
#: The logged points' colours (RGB, 0..255), one point each.
POINT_COLOURS: tuple[tuple[int, int, int], ...] = ((255, 0, 0), (0, 255, 0), (0, 0, 255))
STAGES = 5


def write_recording(path: Path, recording_id: str = "viewer-test") -> Path:
    """Write the recording to ``path`` and return ``path``."""
    import rerun as rr
    import rerun.blueprint as rrb

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    rec.save(path)
    rec.send_blueprint(rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial2DView(origin="/world"), rrb.TimeSeriesView(origin="/metrics")),
        collapse_panels=True,
    ))
    for stage in range(STAGES):
        rec.set_time("stage", sequence=stage)
        rec.log("world/uavs", rr.Points2D([[stage, 0.0], [stage, 1.0], [stage + 1.0, 2.0]], radii=0.3,
                                          colors=list(POINT_COLOURS)))
        rec.log("metrics/reward", rr.Scalars([1.5 * stage]))
        rec.log("log", rr.TextLog(f"stage {stage}"))
    rec.flush()
    rec.disconnect()
    return path
