"""Rerun recordings of runs: what the coordinator knows, stage by stage, and each agent's view.

:mod:`~coordinator.recording.target` (the flags, checked before a run; no rerun import),
:mod:`~coordinator.recording.session` (a run's recording from start to end),
:mod:`~coordinator.recording.lattice` and :mod:`~coordinator.recording.plane` (what each world
logs), :mod:`~coordinator.recording.layout` (entity paths, colours, the blueprint),
:mod:`~coordinator.recording.stream` (the rerun stream) and :mod:`~coordinator.recording.merge`
(the agents' files into one recording). The layout is in ``docs/formats.md``.
"""

from .target import RecordTarget, add_record_arguments, record_target

__all__ = ["RecordTarget", "add_record_arguments", "record_target"]
