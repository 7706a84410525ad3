"""Reading a recording back with rerun's own reader, into plain rows per entity."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
from rerun.chunk import RrdReader

__all__ = ["Recorded", "read_recording"]


class Recorded:
    """A recording's temporal rows, by entity path (without the leading ``/``).

    ``rows(entity)`` is every logged row of that entity as a dict of column to value, in
    ``stage`` order (then logging order); ``static(entity)`` its static rows. The ``time``
    timeline is in nanoseconds.
    """

    def __init__(self, path: Path) -> None:
        reader = RrdReader(path)
        self.recordings = reader.recordings()
        self.blueprints = reader.blueprints()
        self._rows: dict[str, list[dict[str, Any]]] = {}
        self._static: dict[str, list[dict[str, Any]]] = {}
        for chunk in reader.stream():
            entity = str(chunk.entity_path).lstrip("/")
            batch = chunk.to_record_batch()
            table = {f.name: (col.cast(pa.int64()) if pa.types.is_duration(f.type) else col).to_pylist()
                     for f, col in zip(batch.schema, batch.columns, strict=True)}
            table.pop("rerun.controls.RowId", None)
            n = len(next(iter(table.values()))) if table else 0
            rows = [{k: v[i] for k, v in table.items()} for i in range(n)]
            (self._static if chunk.is_static else self._rows).setdefault(entity, []).extend(rows)
        for rows in self._rows.values():
            rows.sort(key=lambda r: r.get("stage", -1))

    @property
    def entities(self) -> set[str]:
        return set(self._rows) | set(self._static)

    def rows(self, entity: str) -> list[dict[str, Any]]:
        return self._rows.get(entity, [])

    def static(self, entity: str) -> list[dict[str, Any]]:
        return self._static.get(entity, [])

    def by_stage(self, entity: str, column: str) -> dict[int, Any]:
        """The last value of ``column`` logged at each stage."""
        return {int(r["stage"]): r[column] for r in self.rows(entity) if r.get(column) is not None}

    def texts(self, entity: str) -> list[tuple[int, str]]:
        return [(int(r["stage"]), r["TextLog:text"][0]) for r in self.rows(entity)]


def read_recording(path: str | Path) -> Recorded:
    return Recorded(Path(path))
