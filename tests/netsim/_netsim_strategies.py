"""Hypothesis strategies for netsim messages, derived from the field specs.

Deriving them from :attr:`Message._BODY` means a newly registered kind is covered by the
round-trip and fuzz tests without writing a strategy for it.
"""

from __future__ import annotations

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from netsim import messages as m

MISSIONS = st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}", fullmatch=True)
_DT = {"f": ["<f8"], "i": ["<i2", "<i4", "<i8"], "n": ["<i2", "<i4", "<i8", "<f8"], "b": ["|b1"]}


def _elements(dtype: np.dtype, s: m.Array):
    if dtype.kind == "b":
        return st.booleans()
    if dtype.kind == "i":
        info = np.iinfo(dtype)
        lo = int(max(info.min, s.lo)) if s.lo is not None else int(info.min)
        hi = int(min(info.max, s.hi)) if s.hi is not None else int(info.max)
        return st.integers(lo, hi)
    return st.floats(min_value=s.lo, max_value=s.hi, allow_nan=False,
                     allow_infinity=s.allow_inf, width=64)


@st.composite
def array_for(draw, s: m.Array, dims: dict[str, int]):
    if s.optional and draw(st.booleans()):
        return None
    pattern = draw(st.sampled_from(s.shapes))
    shape = []
    for sym in pattern:
        if isinstance(sym, int):
            shape.append(sym)
        elif isinstance(sym, str):
            shape.append(dims.setdefault(sym, draw(st.integers(1 if s.nonempty else 0, 4))))
        else:
            shape.append(draw(st.integers(1 if s.nonempty else 0, 4)))
    dtype = np.dtype(draw(st.sampled_from(_DT[s.kinds])))
    return draw(hnp.arrays(dtype, tuple(shape), elements=_elements(dtype, s)))


def value_for(draw, s: m.Spec, dims: dict[str, int]):
    if isinstance(s, m.Int):
        if s.choices is not None:
            return draw(st.sampled_from(s.choices))
        return draw(st.integers(s.lo, s.hi))
    if isinstance(s, m.Float):
        lo = None if s.lo == -np.inf else s.lo
        hi = None if s.hi == np.inf else s.hi
        return draw(st.floats(min_value=lo, max_value=hi, allow_nan=False,
                              allow_infinity=s.allow_inf))
    if isinstance(s, m.Bool):
        return draw(st.booleans())
    if isinstance(s, m.Str):
        if s.choices is not None:
            return draw(st.sampled_from(s.choices))
        return draw(st.text(max_size=min(s.max_len, 40)))
    if isinstance(s, m.Array):
        return draw(array_for(s, dims))
    raise TypeError(s)


@st.composite
def messages(draw, kinds=None):
    """Any valid message (of one of ``kinds``, default every registered kind)."""
    kind = draw(st.sampled_from(sorted(kinds or m.MESSAGE_KINDS)))
    cls = m.MESSAGE_KINDS[kind]
    dims: dict[str, int] = {}
    body = {name: value_for(draw, s, dims) for name, s in cls._BODY}
    header = dict(mission=draw(MISSIONS), sender=draw(st.integers(m.NETSIM, m.MAX_AGENT)),
                  recipient=draw(st.integers(m.BROADCAST, m.MAX_AGENT)),
                  stage=draw(st.integers(0, 2**63 - 1)), seq=draw(st.integers(0, 2**63 - 1)))
    try:
        return cls(**header, **body)
    except m.MessageError:
        assume(False)  # a cross-field rule (e.g. chain_forward needs origin or samples)
