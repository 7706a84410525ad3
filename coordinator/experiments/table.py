"""A sweep's results on disk: a journal of finished rows, and the table made from it.

Each finished run is appended to ``DIR/runs.jsonl`` at once (one JSON object a line, flushed), so
an interrupted sweep keeps every row it finished and ``--resume`` knows which runs to skip (by
their key). :func:`write_table` writes ``DIR/runs.parquet`` and ``DIR/runs.csv``: the rows of one
experiment, in its order, with fixed column types.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

from scenario import ScenarioError

from .runs import ROW_COLUMNS

__all__ = ["JOURNAL", "PARQUET", "CSV", "Journal", "read_journal", "write_table", "read_table", "SCHEMA_TYPES"]

JOURNAL, PARQUET, CSV = "runs.jsonl", "runs.parquet", "runs.csv"

#: Column types (every column may be null in a failed run's row, but the axes and the key).
SCHEMA_TYPES: dict[str, str] = {
    "algorithm": "string", "seed": "int64", "comm_range": "float64", "loss": "float64", "n_vehicles": "int64",
    "lookahead": "int64", "stages": "int64", "crash_rate": "float64", "link_down_rate": "float64",
    "runtime": "string", "team_return": "float64", "centralised_return": "float64", "return_ratio": "float64",
    "matches_centralised": "bool", "violations": "int64", "vehicle_stages": "int64", "contingency_stages": "int64",
    "messages_sent": "int64", "messages_delivered": "int64", "messages_dropped": "int64", "bytes": "int64",
    "messages_per_stage": "float64", "latency_median_s": "float64", "latency_p95_s": "float64",
    "wall_s": "float64", "version": "string", "error": "string", "key": "string", "index": "int64",
}
assert tuple(SCHEMA_TYPES) == ROW_COLUMNS


def read_journal(directory: Path) -> dict[str, dict[str, Any]]:
    """The rows a sweep in ``directory`` finished, by key (a torn last line is ignored)."""
    path = directory / JOURNAL
    rows: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return rows
    with path.open(encoding="utf-8") as fh:
        for line in fh:
            try:
                row = json.loads(line)
            except ValueError:
                continue  # the line an interrupted write left half done
            if isinstance(row, dict) and isinstance(row.get("key"), str):
                rows[row["key"]] = row
    return rows


class Journal:
    """Append finished rows to ``directory``'s journal, each flushed to disk as it comes."""

    def __init__(self, directory: Path) -> None:
        self.path = directory / JOURNAL
        self._fh: IO[str] = self.path.open("a", encoding="utf-8")

    def append(self, row: dict[str, Any]) -> None:
        self._fh.write(json.dumps(row, sort_keys=True, allow_nan=False) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def _schema() -> Any:
    import pyarrow as pa

    types = {"string": pa.string(), "int64": pa.int64(), "float64": pa.float64(), "bool": pa.bool_()}
    return pa.schema([(name, types[t]) for name, t in SCHEMA_TYPES.items()])


def write_table(directory: Path, rows: Iterable[dict[str, Any]]) -> tuple[Path, Path]:
    """Write ``rows`` (in the order given) as ``runs.parquet`` and ``runs.csv``; returns both paths."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist([{c: r.get(c) for c in ROW_COLUMNS} for r in rows], schema=_schema())
    parquet, csv = directory / PARQUET, directory / CSV
    for path, write in ((parquet, lambda p: pq.write_table(table, p)), (csv, lambda p: pacsv.write_csv(table, p))):
        part = path.with_name(path.name + ".part")
        write(str(part))
        part.replace(path)
    return parquet, csv


def read_table(directory: str | Path) -> list[dict[str, Any]]:
    """A sweep's table (``DIR/runs.parquet``) as rows.

    Raises
    ------
    ScenarioError
        No table there, or not a sweep's.
    """
    import pyarrow.parquet as pq

    path = Path(directory) / PARQUET
    if not path.is_file():
        raise ScenarioError(f"no sweep table {path} (run coopsearch sweep EXPERIMENT --out {directory})",
                            source=str(directory))
    try:
        table = pq.read_table(path)
    except Exception as exc:  # noqa: BLE001 - pyarrow's many error types: all mean "not a table"
        raise ScenarioError(f"cannot read {path}: {exc}", source=str(directory)) from exc
    missing = [c for c in ROW_COLUMNS if c not in table.column_names]
    if missing:
        raise ScenarioError(f"{path} is not a sweep's table (no column {missing[0]!r})", source=str(directory))
    return table.to_pylist()
