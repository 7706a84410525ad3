"""Experiments: sweeps of decentralised against centralised over many missions.

:mod:`~coordinator.experiments.experiment` (the experiment file: a base scenario and axes),
:mod:`~coordinator.experiments.runs` (one run: a picklable :class:`RunSpec` and :func:`fly_run`,
which flies it into a row), :mod:`~coordinator.experiments.sweep` (engines — Dask distributed, or a
plain loop — and :func:`run_sweep`, resumable), :mod:`~coordinator.experiments.table` (the journal
and ``runs.parquet`` / ``runs.csv``). ``coopsearch sweep`` is the command; for what a TOML file
cannot express, script :func:`fly_run` (or :func:`coordinator.mission.run_mission` itself).
"""

from .experiment import Axis, Experiment, load_experiment
from .runs import ROW_COLUMNS, RunSpec, Runtime, fly_run
from .sweep import DaskEngine, LoopEngine, SweepError, SweepResult, run_sweep
from .table import read_table

__all__ = ["Axis", "Experiment", "load_experiment", "ROW_COLUMNS", "Runtime", "RunSpec", "fly_run", "DaskEngine",
           "LoopEngine", "SweepError", "SweepResult", "run_sweep", "read_table"]
