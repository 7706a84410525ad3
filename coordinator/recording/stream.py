"""Open and close a run's rerun stream: to its file, and live to a viewer when asked.

The stream is the run's own (never rerun's global one), batched in the background by rerun's
SDK, so a log call costs the coordinator only the encoding of what it logs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from coordinator.errors import CoordinatorError

from .layout import APPLICATION_ID
from .target import RecordTarget

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

__all__ = ["RecordingError", "open_stream", "close_stream"]


class RecordingError(CoordinatorError):
    """The recording could not be written or merged (exit status 1; a bad ``--record`` path is
    refused before, as bad input)."""


def open_stream(target: RecordTarget, blueprint: rrb.Blueprint) -> rr.RecordingStream:
    """A stream writing ``target``'s file (and to a spawned viewer when ``target.live``)."""
    import rerun as rr

    stream = rr.RecordingStream(APPLICATION_ID, recording_id=target.recording_id,
                                batcher_config=rr.ChunkBatcherConfig(flush_tick=0.5))
    stream.set_log_time_enabled(False)
    try:
        if target.live:
            stream.spawn(connect=False)
            stream.set_sinks(rr.GrpcSink(), rr.FileSink(str(target.path)), default_blueprint=blueprint)
        else:
            stream.save(str(target.path), default_blueprint=blueprint)
    except (OSError, RuntimeError) as exc:
        raise RecordingError(f"cannot record to {target.path}: {exc}") from exc
    return stream


def close_stream(stream: rr.RecordingStream) -> None:
    """Flush everything logged and close the sinks (the file gets its footer)."""
    stream.flush()
    stream.disconnect()
