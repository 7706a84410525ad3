"""A mission's recording written by a process of its own.

The run hands each event (the setup, each finished stage, the report) to a spawned child, which
imports rerun, logs and writes the file (and streams it to a live viewer). So the run pays
neither rerun's import (about half a second of CPU) nor its log calls on its own thread: the
child does both on the other core while the run goes on, and a stage's end is never held up by
the recorder. :meth:`RecordingProcess.close` waits for the child to finish the file.

Events go through a :class:`multiprocessing.Queue` (a put never blocks the run); the child
answers once, at the end, with ``None`` or the one-line error that stopped it.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import queue
from typing import Any

from .stream import RecordingError
from .target import RecordTarget

__all__ = ["RecordingProcess", "MissionRecordingProcess"]

#: How long the child may take, after the run, to finish the file (and merge the agents').
CLOSE_TIMEOUT_S = 300.0
_CLOSE = "close"


def _serve(args: tuple[Any, ...], events: Any, answers: Any) -> None:
    """The child: build the recording, apply every event, close, answer."""
    from coordinator.errors import CoordinatorError

    from .session import MissionRecording

    def why(exc: Exception) -> str:
        text = " ".join(str(exc).split())
        return text if isinstance(exc, CoordinatorError) and text else f"{type(exc).__name__}: {text}"

    recording: Any = None
    error: str | None = None
    try:
        recording = MissionRecording(*args)
        while True:
            method, payload = events.get()
            if method == _CLOSE:
                break
            getattr(recording, method)(*pickle.loads(payload))
    except Exception as exc:  # noqa: BLE001 - the run hears it, in one line
        error = why(exc)
    finally:
        if recording is not None:
            try:
                recording.close()
            except Exception as exc:  # noqa: BLE001
                error = error or why(exc)
        answers.put(error)


class RecordingProcess:
    """A mission's recording in a spawned child."""

    def __init__(self, target: RecordTarget, *args: Any) -> None:
        self.target = target
        context = mp.get_context("spawn")  # never fork: the run may hold Zenoh sessions
        self._events = context.Queue()
        self._answers = context.Queue()
        self._child = context.Process(target=_serve, args=((target, *args), self._events, self._answers),
                                      name="coopsearch-recorder", daemon=True)
        self._child.start()
        self._closed = False

    def send(self, method: str, *args: Any) -> None:
        """Hand one event to the child (never blocks the run). Pickled here, so an event that
        cannot travel fails in the run, not unseen in the queue's thread."""
        if not self._closed:
            self._events.put((method, pickle.dumps(args, protocol=pickle.HIGHEST_PROTOCOL)))

    def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> None:
        """Wait until the child has written the file; idempotent.

        Raises
        ------
        RecordingError
            The child could not record, or did not finish within ``timeout_s``.
        """
        if self._closed:
            return
        self._closed = True
        self._events.put((_CLOSE, b""))
        try:
            error = self._answers.get(timeout=timeout_s)
        except queue.Empty:
            self._child.kill()
            error = (f"the recorder exited with status {self._child.exitcode}" if self._child.exitcode is not None
                     else f"the recorder did not finish within {timeout_s:.0f} s")
        self._child.join(timeout=10)
        self._events.close()
        self._answers.close()
        if error is None and not self.target.path.is_file():
            error = "the recorder wrote no file"
        if error is not None:
            raise RecordingError(f"cannot record to {self.target.path}: {error}")


class MissionRecordingProcess(RecordingProcess):
    """:class:`~coordinator.recording.session.MissionRecording` in a child: a
    :class:`~coordinator.mission.run.MissionRecorder`."""

    def __init__(self, target: RecordTarget, algorithm: str) -> None:
        super().__init__(target, algorithm)

    def agent_records(self) -> Any:
        from .session import agent_records

        return agent_records(self.target)

    def start(self, setup: Any) -> None:
        self.send("start", setup)

    def stage(self, rec: Any) -> None:
        self.send("stage", rec)

    def finish(self, report: Any, setup: Any) -> None:
        self.send("finish", report, setup)
        self.close()
