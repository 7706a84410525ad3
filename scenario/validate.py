"""Typed, key-naming access to parsed TOML/JSON tables.

Every loader (scenario TOML, problem JSON, and later the plane, faults and agent tables)
reads its input through :class:`Table`, so every bad value produces the same kind of
one-line :class:`~scenario.errors.ScenarioError` naming the file and the dotted key
(``team.positions``, ``vehicles[1].candidates[0].return``). Booleans are never accepted
as numbers (in Python ``True`` is an ``int``), and numbers must be finite.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from .errors import ScenarioError

__all__ = ["MISSING", "Table", "is_number", "is_integer"]


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


#: Sentinel default meaning "the key is required".
MISSING: Any = _Missing()


def is_integer(value: Any) -> bool:
    """Whether ``value`` is an integer and not a boolean."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """Whether ``value`` is a finite int or float and not a boolean."""
    return (is_integer(value) or isinstance(value, float)) and math.isfinite(value)


def _type_name(value: Any) -> str:
    names = {bool: "a boolean", str: "a string", list: "a list", dict: "a table", float: "a number"}
    if is_integer(value):
        return "an integer"
    return names.get(type(value), type(value).__name__)


class Table:
    """A mapping read key by key, with errors that name ``prefix.key`` in ``source``.

    Parameters
    ----------
    data : Mapping
        The parsed table.
    source : str
        File name used in error messages.
    prefix : str, optional
        Dotted path of this table inside the file (``""`` for the top level).
    """

    def __init__(self, data: Mapping[str, Any], source: str, prefix: str = "") -> None:
        self.data = data
        self.source = source
        self.prefix = prefix

    def key(self, name: str) -> str:
        """The dotted name of ``name`` in this table."""
        if not self.prefix:
            return name
        return f"{self.prefix}{name}" if name.startswith("[") else f"{self.prefix}.{name}"

    def error(self, name: str | None, message: str) -> ScenarioError:
        """A :class:`ScenarioError` about key ``name`` (``None``: the table itself)."""
        key = self.key(name) if name is not None else (self.prefix or None)
        return ScenarioError(message, source=self.source, key=key)

    def __contains__(self, name: str) -> bool:
        return name in self.data

    def reject_unknown(self, allowed: Iterable[str]) -> None:
        """Raise naming the first key not in ``allowed`` (typos must not pass silently)."""
        allowed = tuple(allowed)
        unknown = [k for k in self.data if k not in allowed]
        if unknown:
            raise self.error(unknown[0], f"unknown key (expected one of: {', '.join(allowed)})")

    def get(self, name: str, default: Any = MISSING) -> Any:
        """The raw value of ``name``; raise if it is missing and has no default."""
        if name in self.data:
            return self.data[name]
        if default is MISSING:
            raise self.error(name, "missing required key")
        return default

    def _checked(self, name: str, default: Any, ok: bool, want: str) -> Any:
        value = self.get(name, default)
        if value is default and name not in self.data:
            return value
        if not ok(value):  # type: ignore[operator]
            raise self.error(name, f"expected {want}, got {_type_name(value)} {value!r}")
        return value

    def integer(self, name: str, default: Any = MISSING, *, minimum: int | None = None) -> int:
        """An integer, at least ``minimum`` if given."""
        if name not in self.data:
            return self.get(name, default)
        value = self._checked(name, default, is_integer, "an integer")  # type: ignore[arg-type]
        if minimum is not None and value < minimum:
            raise self.error(name, f"must be at least {minimum}, got {value}")
        return value

    def number(
        self,
        name: str,
        default: Any = MISSING,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
    ) -> float:
        """A finite number (int or float, not bool) in ``[minimum, maximum]``, ``> 0`` if ``positive``."""
        if name not in self.data:
            return self.get(name, default)
        value = self._checked(name, default, is_number, "a finite number")  # type: ignore[arg-type]
        if positive and not value > 0:
            raise self.error(name, f"must be positive, got {value}")
        if minimum is not None and value < minimum:
            raise self.error(name, f"must be at least {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.error(name, f"must be at most {maximum}, got {value}")
        return value

    def string(self, name: str, default: Any = MISSING) -> str:
        """A string."""
        return self._checked(name, default, lambda v: isinstance(v, str), "a string")  # type: ignore[arg-type]

    def integers(self, name: str, default: Any = MISSING) -> tuple[int, ...]:
        """A non-empty list of integers, as a tuple."""
        value = self.get(name, default)
        if value is default and name not in self.data:
            return value
        if not isinstance(value, list) or not all(is_integer(v) for v in value):
            raise self.error(name, f"expected a list of integers, got {value!r}")
        if not value:
            raise self.error(name, "must not be empty")
        return tuple(value)

    def list(self, name: str, default: Any = MISSING) -> list[Any]:
        """A list (of anything)."""
        return self._checked(name, default, lambda v: isinstance(v, list), "a list")  # type: ignore[arg-type]

    def table(self, name: str, default: Any = MISSING) -> Table:
        """A sub-table as a :class:`Table` (``default`` is returned as is when absent)."""
        value = self._checked(name, default, lambda v: isinstance(v, Mapping), "a table")  # type: ignore[arg-type]
        if value is default and name not in self.data:
            return value
        return Table(value, self.source, self.key(name))

    def item(self, name: str, index: int) -> Table:
        """Element ``index`` of the list ``name``, which must be a table."""
        value = self.data[name][index]
        key = f"{self.key(name)}[{index}]"
        if not isinstance(value, Mapping):
            raise ScenarioError(f"expected a table, got {_type_name(value)}", source=self.source, key=key)
        return Table(value, self.source, key)
