"""Field specifications: what a valid value of one message field is, and how it travels.

A :class:`Spec` validates a value when a message is built (:meth:`Spec.coerce`) and converts
it to and from its msgpack form (:meth:`Spec.to_wire`, :meth:`Spec.from_wire`). Scalars travel
as themselves; numpy arrays as ``{"dtype": "<f8", "shape": [..], "data": b".."}``, the raw
bytes of one of the little-endian dtypes ``<i2 <i4 <i8 <f8 |b1``, and decode as read-only
views of the received bytes (no copy). Kinds declare their fields with :func:`spec`.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field
from typing import Any

import numpy as np

from ..errors import MessageError

__all__ = [
    "MAX_SEQ",
    "MAX_ARRAY_ELEMENTS",
    "MAX_ARRAY_NDIM",
    "Spec",
    "Int",
    "Float",
    "Bool",
    "Str",
    "Array",
    "spec",
]

MAX_SEQ = 2**63 - 1  # the largest stage and sequence number (int64 on the wire)
MAX_ARRAY_ELEMENTS = 1 << 19
MAX_ARRAY_NDIM = 3

# Little-endian only, so the bytes mean the same on every host.
_WIRE_DTYPES: dict[str, np.dtype] = {
    s: np.dtype(s) for s in ("<i2", "<i4", "<i8", "<f8", "|b1")
}
_INT_DTYPES = {np.dtype("<i2"), np.dtype("<i4"), np.dtype("<i8")}
_F8 = np.dtype("<f8")
_I8 = np.dtype("<i8")


class Spec:
    """How one field is validated (:meth:`coerce`) and carried (:meth:`to_wire`,
    :meth:`from_wire`). Every method raises :class:`MessageError` on invalid input."""

    def coerce(self, value: Any, name: str) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def to_wire(self, value: Any) -> Any:
        return value

    def from_wire(self, obj: Any, name: str) -> Any:
        return self.coerce(obj, name)


def _is_int(v: object) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


@dataclass(frozen=True)
class Int(Spec):
    """An integer in ``[lo, hi]`` (optionally one of ``choices``); bools are rejected."""

    lo: int = 0
    hi: int = MAX_SEQ
    choices: tuple[int, ...] | None = None

    def coerce(self, value: Any, name: str) -> int:
        if not _is_int(value):
            raise MessageError(f"{name}: expected an int, got {type(value).__name__}")
        v = int(value)
        if not self.lo <= v <= self.hi or (self.choices is not None and v not in self.choices):
            allowed = self.choices if self.choices is not None else f"[{self.lo}, {self.hi}]"
            raise MessageError(f"{name}: {v} is not in {allowed}")
        return v


@dataclass(frozen=True)
class Float(Spec):
    """A float in ``[lo, hi]``; NaN always rejected, infinities unless ``allow_inf``."""

    lo: float = -np.inf
    hi: float = np.inf
    allow_inf: bool = False

    def coerce(self, value: Any, name: str) -> float:
        if not (_is_int(value) or isinstance(value, (float, np.floating))):
            raise MessageError(f"{name}: expected a float, got {type(value).__name__}")
        v = float(value)
        if v != v or (not self.allow_inf and v in (np.inf, -np.inf)):
            raise MessageError(f"{name}: {v} is not finite")
        if not self.lo <= v <= self.hi:
            raise MessageError(f"{name}: {v} is not in [{self.lo}, {self.hi}]")
        return v


@dataclass(frozen=True)
class Bool(Spec):
    """A bool (not an int)."""

    def coerce(self, value: Any, name: str) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            raise MessageError(f"{name}: expected a bool, got {type(value).__name__}")
        return bool(value)


@dataclass(frozen=True)
class Str(Spec):
    """A UTF-8 encodable string of at most ``max_len`` characters (optionally a choice)."""

    max_len: int = 256
    choices: tuple[str, ...] | None = None

    def coerce(self, value: Any, name: str) -> str:
        if not isinstance(value, str):
            raise MessageError(f"{name}: expected a str, got {type(value).__name__}")
        if len(value) > self.max_len:
            raise MessageError(f"{name}: longer than {self.max_len} characters")
        if self.choices is not None and value not in self.choices:
            raise MessageError(f"{name}: {value!r} is not one of {self.choices}")
        try:
            value.encode("utf-8")
        except UnicodeEncodeError as exc:
            raise MessageError(f"{name}: not encodable as UTF-8") from exc
        return value


@dataclass(frozen=True)
class Array(Spec):
    """A numpy array field.

    Parameters
    ----------
    kinds : {"f", "i", "n", "b"}
        float64 only; int16/32/64; numeric (int or float64); bool.
    shapes : tuple of shape patterns
        Allowed shapes, at most one per ndim. A dimension is an int (fixed), None (free) or a
        name: equal names must have equal sizes across the fields of one message.
    optional : bool
        Whether None is allowed.
    nonempty : bool
        Whether the array must have at least one element.
    allow_inf : bool
        Whether float infinities are allowed (NaN never is).
    lo, hi : float, optional
        Bounds on every element.
    """

    kinds: str
    shapes: tuple[tuple[str | int | None, ...], ...]
    optional: bool = False
    nonempty: bool = False
    allow_inf: bool = False
    lo: float | None = None
    hi: float | None = None

    def _target(self, dtype: np.dtype, name: str) -> np.dtype:
        k = dtype.kind
        if k == "b" and self.kinds == "b":
            return np.dtype("|b1")
        if k in "iu" and self.kinds in "in":
            le = dtype.newbyteorder("<")
            if le in _INT_DTYPES:
                return le
            if np.can_cast(dtype, _I8):
                return _I8
        if (k in "iu" and self.kinds == "f") or (k == "f" and self.kinds in "fn"):
            return _F8
        raise MessageError(f"{name}: dtype {dtype} not allowed (kinds {self.kinds!r})")

    def coerce(self, value: Any, name: str) -> np.ndarray | None:
        if value is None:
            if self.optional:
                return None
            raise MessageError(f"{name}: required array is None")
        try:
            arr = value if isinstance(value, np.ndarray) else np.asarray(value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise MessageError(f"{name}: not an array: {exc}") from exc
        target = self._target(arr.dtype, name)
        # Arrays are immutable like the message: copy unless already read-only and canonical
        # (the decode path builds read-only views over the received bytes; no second copy).
        if arr.dtype != target or arr.flags.writeable or not arr.flags.c_contiguous:
            try:
                arr = np.array(arr, dtype=target, order="C", copy=True)
            except (TypeError, ValueError, OverflowError) as exc:
                raise MessageError(f"{name}: cannot convert to {target}: {exc}") from exc
            arr.flags.writeable = False
        self._pattern(arr, name)
        if arr.size > MAX_ARRAY_ELEMENTS:
            raise MessageError(f"{name}: more than {MAX_ARRAY_ELEMENTS} elements")
        if self.nonempty and arr.size == 0:
            raise MessageError(f"{name}: must not be empty")
        if arr.size:
            if target.kind == "f" and not np.isfinite(arr).all():
                if not self.allow_inf or np.isnan(arr).any():
                    raise MessageError(f"{name}: contains NaN or infinity")
            if self.lo is not None and arr.min() < self.lo:
                raise MessageError(f"{name}: element below {self.lo}")
            if self.hi is not None and arr.max() > self.hi:
                raise MessageError(f"{name}: element above {self.hi}")
        return arr

    def _pattern(self, arr: np.ndarray, name: str) -> tuple[str | int | None, ...]:
        for pat in self.shapes:
            if len(pat) == arr.ndim:
                for sym, size in zip(pat, arr.shape):
                    if isinstance(sym, int) and size != sym:
                        raise MessageError(f"{name}: shape {arr.shape} does not match {pat}")
                return pat
        raise MessageError(f"{name}: shape {arr.shape} is not one of {self.shapes}")

    def check_dims(self, arr: np.ndarray | None, name: str, dims: dict[str, int]) -> None:
        """Check named dimensions of ``arr`` against (and record them in) ``dims``."""
        if arr is None:
            return
        for sym, size in zip(self._pattern(arr, name), arr.shape):
            if isinstance(sym, str):
                if dims.setdefault(sym, size) != size:
                    raise MessageError(f"{name}: dimension {sym}={size} does not match "
                                       f"{sym}={dims[sym]} of another field")

    def to_wire(self, value: np.ndarray | None) -> Any:
        if value is None:
            return None
        return {"dtype": value.dtype.str, "shape": list(value.shape), "data": value.tobytes()}

    def from_wire(self, obj: Any, name: str) -> np.ndarray | None:
        if obj is None:
            return self.coerce(None, name)
        if not isinstance(obj, dict) or set(obj) != {"dtype", "shape", "data"}:
            raise MessageError(f"{name}: expected a map with dtype, shape, data", "malformed")
        dtype = _WIRE_DTYPES.get(obj["dtype"]) if isinstance(obj["dtype"], str) else None
        shape, data = obj["shape"], obj["data"]
        if dtype is None:
            raise MessageError(f"{name}: dtype {obj['dtype']!r} not allowed")
        if (not isinstance(shape, list) or not 1 <= len(shape) <= MAX_ARRAY_NDIM
                or not all(type(d) is int and 0 <= d <= MAX_ARRAY_ELEMENTS for d in shape)):
            raise MessageError(f"{name}: invalid shape {shape!r}", "malformed")
        count = 1
        for d in shape:
            count *= d
        if count > MAX_ARRAY_ELEMENTS:
            raise MessageError(f"{name}: more than {MAX_ARRAY_ELEMENTS} elements")
        if not isinstance(data, bytes) or len(data) != count * dtype.itemsize:
            raise MessageError(f"{name}: data size does not match shape {shape} of {dtype}")
        if dtype.kind == "b" and data.translate(None, b"\x00\x01"):
            raise MessageError(f"{name}: bool data other than 0/1")
        if count == 0:
            arr = np.empty(shape, dtype)
            arr.flags.writeable = False
        else:
            arr = np.frombuffer(data, dtype).reshape(shape)  # read-only view
        return self.coerce(arr, name)


def spec(s: Spec, default: Any = MISSING) -> Any:
    """Declare a message body field validated by ``s`` (used as a dataclass field default)."""
    if default is MISSING:
        return field(metadata={"spec": s})
    return field(default=default, metadata={"spec": s})
