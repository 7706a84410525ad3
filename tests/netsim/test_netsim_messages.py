"""Wire messages: round trips, validation, authentication and decoder fuzzing."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from _netsim_strategies import messages
from _scale import examples
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from netsim import messages as m
from netsim.errors import MessageError

pytestmark = pytest.mark.unit

KEY = bytes(range(32))
FUZZ = settings(max_examples=examples(300), deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _commit(**kw):
    base = dict(mission="t", sender=1, recipient=m.COORDINATOR, stage=3, seq=4,
                plan=[[0.0, 1.0], [1.0, 2.0]], contingency=False)
    base.update(kw)
    return m.Commit(**base)


def test_every_kind_is_registered():
    assert set(m.MESSAGE_KINDS) == {
        "stage_start", "stage_positions", "telemetry", "commit", "chain_forward", "chain_backward",
        "leader_sweep", "leader_sums", "restart", "beacon", "contingency_update", "rejoin", "ack", "hello", "shutdown",
        "fault_command"}


@settings(max_examples=examples(400), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(messages())
def test_round_trip_every_kind(msg):
    data = m.encode(msg)
    assert m.decode(data) == msg
    assert m.peek_header(data) == msg.header
    signed = m.encode(msg, KEY)
    assert m.verify(signed, KEY) and not m.verify(data, KEY)
    assert m.decode(signed, KEY) == msg
    assert m.peek_header(signed).mac == signed[-32:]
    assert m.sign(signed, KEY) == signed  # re-signing is idempotent


def test_arrays_are_immutable_copies():
    plan = np.array([[0.0, 1.0]])
    c = _commit(plan=plan)
    plan[0, 0] = 9.0
    assert c.plan[0, 0] == 0.0
    with pytest.raises(ValueError):
        c.plan[0, 0] = 5.0
    d = m.decode(m.encode(c))
    assert not d.plan.flags.writeable


def test_dtype_coercion_and_whitelist():
    t = m.Telemetry(mission="t", sender=0, position=np.array([1, 2], dtype=np.int32))
    assert t.position.dtype == np.dtype("<f8")
    big = np.array([1.0, 2.0], dtype=">f8")
    assert m.Telemetry(mission="t", sender=0, position=big).position.dtype.str == "<f8"
    s = m.LeaderSweep(mission="t", sender=0, direction=1, origin=[0], leaders=np.array([0, 1], np.int16),
                      paths=np.zeros((2, 3), np.int32), sums=[0.0, -np.inf])
    assert s.leaders.dtype.str == "<i2" and s.paths.dtype.str == "<i4"
    with pytest.raises(MessageError):
        m.Telemetry(mission="t", sender=0, position=np.array(["a"]))
    with pytest.raises(MessageError):  # complex is not whitelisted
        m.Telemetry(mission="t", sender=0, position=np.array([1j]))
    with pytest.raises(MessageError):  # float into an int field
        m.LeaderSweep(mission="t", sender=0, direction=1, origin=[0], leaders=[0.5], paths=[[0]], sums=[0.0])


@pytest.mark.parametrize("kw, text", [
    (dict(mission="a/b"), "mission"),
    (dict(mission=""), "mission"),
    (dict(mission="x" * 65), "mission"),
    (dict(sender=-4), "sender"),
    (dict(sender=True), "sender"),
    (dict(recipient=-4), "recipient"),
    (dict(stage=-1), "stage"),
    (dict(seq=2**63), "seq"),
    (dict(plan=[[np.nan, 0.0]]), "plan"),
    (dict(plan=[[np.inf, 0.0]]), "plan"),
    (dict(plan=np.zeros((0, 2))), "plan"),
    (dict(plan=[1.0, 2.0]), "plan"),
    (dict(contingency=1), "contingency"),
    (dict(detail="x" * 257), "detail"),
    (dict(detail="\ud800"), "detail"),
])
def test_invalid_fields_name_the_field(kw, text):
    with pytest.raises(MessageError, match=text):
        _commit(**kw)


def test_cross_field_dimensions():
    with pytest.raises(MessageError, match="K"):
        m.ChainForward(mission="t", sender=0, samples=np.zeros((3, 2)), values=np.zeros(4))
    with pytest.raises(MessageError, match="origin, samples"):
        m.ChainForward(mission="t", sender=0, values=np.zeros(4))
    with pytest.raises(MessageError, match="shape"):  # (K, S, 3): last dim must be 2
        m.ChainForward(mission="t", sender=0, samples=np.zeros((3, 2, 3)), values=np.zeros(3))
    with pytest.raises(MessageError, match="direction"):
        m.LeaderSweep(mission="t", sender=0, direction=0, origin=[0], leaders=[0], paths=[[0]], sums=[0.0])
    m.ChainForward(mission="t", sender=0, origin=[0.0], values=[0.0, -np.inf])


def test_wrong_version_unknown_kind_and_structure():
    good = msgpack.unpackb(m.encode(_commit()))
    for i, value, reason in [(0, m.WIRE_VERSION + 1, "version"), (0, 1, "version"), (0, "1", "malformed"), (1, "nope", "kind"),
                             (3, 1.0, "invalid"), (7, -1, "invalid"), (9, b"short", "malformed")]:
        items = list(good)
        items[i] = value
        with pytest.raises(MessageError) as e:
            m.decode(msgpack.packb(items))
        assert e.value.reason == reason
        with pytest.raises(MessageError):
            m.peek_header(msgpack.packb(items))
    items = list(good)
    items[8] = dict(items[8], extra=1)
    with pytest.raises(MessageError, match="body fields"):
        m.decode(msgpack.packb(items))
    with pytest.raises(MessageError):
        m.decode(msgpack.packb(good[:9]))
    with pytest.raises(MessageError):
        m.decode(m.encode(_commit()) + b"\x00")  # trailing bytes
    with pytest.raises(MessageError):
        m.peek_header(m.encode(_commit()) + b"\x00")


def test_array_wire_checks():
    good = msgpack.unpackb(m.encode(_commit()))
    arr = good[8]["plan"]
    bad_arrays = [
        dict(arr, dtype=">f8"), dict(arr, dtype="<f4"), dict(arr, dtype="|O"),
        dict(arr, shape=[2, 3]), dict(arr, shape=[4]), dict(arr, shape=[1, 1, 1, 4]),
        dict(arr, shape=[-1, 2]), dict(arr, data=arr["data"][:-1]), dict(arr, data="x"),
        {"dtype": "<f8", "shape": [2, 2]}, [1, 2],
        dict(arr, shape=[2**19, 2**19], data=b""),
    ]
    for bad in bad_arrays:
        items = list(good)
        items[8] = dict(good[8], plan=bad)
        with pytest.raises(MessageError):
            m.decode(msgpack.packb(items))
    # bool bytes other than 0/1
    c = m.encode(m.Commit(mission="t", sender=0, plan=[[0.0]], contingency=True))
    items = msgpack.unpackb(c)
    assert items[8]["contingency"] is True
    items[8]["contingency"] = 1
    with pytest.raises(MessageError, match="bool"):
        m.decode(msgpack.packb(items))


def test_bool_array_bytes_checked():
    spec = m.Array("b", shapes=((None,),))
    with pytest.raises(MessageError, match="0/1"):
        spec.from_wire({"dtype": "|b1", "shape": [2], "data": b"\x00\x02"}, "x")
    assert spec.from_wire({"dtype": "|b1", "shape": [2], "data": b"\x00\x01"}, "x").tolist() \
        == [False, True]


def test_oversize():
    with pytest.raises(MessageError) as e:
        m.decode(b"\x00" * (m.MAX_MESSAGE_BYTES + 1))
    assert e.value.reason == "oversize"
    with pytest.raises(MessageError) as e:
        m.encode(_commit(plan=np.zeros((2**18, 2))))  # 4 MiB of data + header
    assert e.value.reason == "oversize"
    with pytest.raises(MessageError, match="elements"):
        _commit(plan=np.zeros((2**19 + 1, 1)))


def test_mac_rejections():
    data = m.encode(_commit(), KEY)
    with pytest.raises(MessageError) as e:
        m.decode(data, b"another key of 16+ bytes")
    assert e.value.reason == "mac"
    with pytest.raises(MessageError):
        m.decode(m.encode(_commit()), KEY)  # unauthenticated
    tampered = bytearray(data)
    tampered[10] ^= 1
    assert not m.verify(bytes(tampered), KEY)
    with pytest.raises(MessageError):
        m.sign(b"\x01\x02", KEY)
    with pytest.raises(MessageError):
        m.sign(m.encode(_commit()), b"")
    # a signed message decodes without a key too (mac ignored)
    assert m.decode(data) == _commit()


@FUZZ
@given(st.binary(max_size=300))
def test_fuzz_random_bytes(data):
    for fn in (m.decode, m.peek_header):
        try:
            out = fn(data)
        except MessageError:
            continue
        assert isinstance(out, (m.Message, m.Header))


@st.composite
def mutated(draw):
    data = bytearray(m.encode(draw(messages()), KEY if draw(st.booleans()) else None))
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "set", "cut", "insert", "delete"]))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and data:
            data[i] = draw(st.integers(0, 255))
        elif op == "cut":
            data = data[:i]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del data[i:i + draw(st.integers(1, 8))]
    return bytes(data)


@FUZZ
@given(mutated())
def test_fuzz_mutated_encodings(data):
    for key in (None, KEY):
        try:
            msg = m.decode(data, key)
        except MessageError:
            continue
        assert isinstance(msg, m.Message)
        assert m.decode(m.encode(msg)) == msg  # whatever decodes is valid and re-encodable
    try:
        m.peek_header(data)
    except MessageError:
        pass


_leaf = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(),
                  st.text(max_size=10), st.binary(max_size=16))
_obj = st.recursive(_leaf, lambda c: st.lists(c, max_size=5) | st.dictionaries(
    st.text(max_size=8), c, max_size=5), max_leaves=20)


_array_like = st.fixed_dictionaries({
    "dtype": st.sampled_from(["<f8", "<i8", "<i4", "<i2", "|b1", ">f8", "<f4"]),
    "shape": st.lists(st.integers(-1, 5), max_size=4),
    "data": st.binary(max_size=64)})


@FUZZ
@given(st.lists(_obj, min_size=10, max_size=10), st.sampled_from(sorted(m.MESSAGE_KINDS)),
       st.data())
def test_fuzz_structured(items, kind, data):
    items[0], items[1], items[2] = 1, kind, "t"  # get past the envelope, attack the body
    if data.draw(st.booleans()):  # the right field names with hostile values
        items[8] = {name: data.draw(_obj | _array_like) for name, _ in
                    m.MESSAGE_KINDS[kind]._BODY}
    raw = msgpack.packb(items, use_bin_type=True)
    try:
        msg = m.decode(raw)
    except MessageError:
        return
    assert isinstance(msg, m.Message)


def test_register_rejects_duplicates_and_plain_fields():
    from dataclasses import dataclass
    from typing import ClassVar

    with pytest.raises(TypeError):
        @m.register
        @dataclass(frozen=True, kw_only=True, eq=False)
        class Again(m.Message):
            KIND: ClassVar[str] = "ack"
            acked_seq: int = m.spec(m.Int())

    with pytest.raises(TypeError):
        @m.register
        @dataclass(frozen=True, kw_only=True, eq=False)
        class Plain(m.Message):
            KIND: ClassVar[str] = "plain_test_kind"
            x: int = 0

    with pytest.raises(MessageError):  # an unregistered subclass cannot be built
        @dataclass(frozen=True, kw_only=True, eq=False)
        class Unregistered(m.Message):
            KIND: ClassVar[str] = "unregistered"
        Unregistered(mission="t", sender=0)


@pytest.mark.parametrize("data", [
    b"\x91" * 1_000_000 + b"\xc0",          # deep nesting
    b"\x81\xa1a" * 100_000 + b"\xc0",
    b"\xdd\xff\xff\xff\xff",                 # array32 claiming 4 G elements
    b"\xdf\xff\xff\xff\xff",                 # map32 likewise
    b"\xc6\xff\xff\xff\xff",                 # bin32 of 4 GiB
    b"\xd4\x01\x00",                         # ext type
    b"",
])
def test_hostile_inputs_are_rejected_cheaply(data):
    for fn in (m.decode, m.peek_header):
        with pytest.raises(MessageError):
            fn(data)


# --------------------------------------------------------------------------- signed statistics


def test_sealed_statistics_open_only_with_the_key_and_mission_they_were_sealed_for() -> None:
    from netsim.messages import open_stats, seal_stats

    key, stats = b"k" * 32, {"mission": "m1", "totals": {"sent": 3}}
    sealed = seal_stats(stats, "m1", key)
    assert open_stats(sealed, "m1", key) == stats
    assert open_stats(sealed, "m1", None) == stats  # nothing to check it against
    assert open_stats(seal_stats(stats, "m1", None), "m1", None) == stats
    for payload, mission, k in ((sealed, "m2", key), (sealed, "m1", b"j" * 32),
                                (seal_stats(stats, "m1", None), "m1", key),
                                (sealed.replace(b"3", b"4"), "m1", key)):
        with pytest.raises(MessageError) as err:
            open_stats(payload, mission, k)
        assert err.value.reason == "bad_mac"
    with pytest.raises(MessageError):
        open_stats(b"not json", "m1", key)
