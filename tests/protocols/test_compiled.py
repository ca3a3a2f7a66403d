"""The compiled codec against cantools, its reference: bit for bit on every vector, on hypothesis
values over each signal's whole range and beyond (saturation, ties rounded away from zero), on the
rejection reasons of random payloads, and on random bit layouts of both byte orders."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import cast

import cantools
import numpy as np
import pytest
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import codec, generate
from protocols.bitlayout import BitField, compile_layout
from protocols.codec import CODEC, Codec
from protocols.compiled import slot_builder, slot_setters
from protocols.crc import crc8_autosar_bitwise
from protocols.errors import ProtocolError

SPECS = sorted(CODEC.by_type.values(), key=lambda s: s.frame_id)
VECTORS = generate.VECTORS_DIR
DBC_TEXT = codec.DBC_PATH.read_text()


def outcome(fn, *args):
    """What a call returns, or the type, text and reason of what it raises: two codecs agree when
    their outcomes are equal."""
    try:
        result = fn(*args)
    except (ProtocolError, ValueError, TypeError) as err:
        return ("raised", type(err).__name__, str(err), getattr(err, "reason", None))
    if isinstance(result[0], int):
        return ("ok", result)  # (can_id, data) from encode
    message, counter = result  # (message, counter) from decode
    return (
        "ok",
        type(message),
        [(getattr(message, f.name), type(getattr(message, f.name))) for f in dataclasses.fields(message)],
        counter,
    )


def assert_same_encode(c: Codec, message, counter) -> None:
    reference = outcome(c.reference_encode, message, counter)
    assert outcome(c.encode, message, counter) == reference
    if c is CODEC:  # the module's encode (its own dispatch over the compiled functions)
        assert outcome(codec.encode, message, counter) == reference


def assert_same_decode(c: Codec, can_id: int, data: bytes) -> None:
    reference = outcome(c.reference_decode, can_id, data)
    assert outcome(c.decode, can_id, data) == reference
    if c is CODEC:  # the module's decode (its own dispatch over the compiled functions)
        assert outcome(codec.decode, can_id, data) == reference


def float_values(f) -> st.SearchStrategy:
    """A float field's values: its whole range and beyond it (saturation), the exact limits, values a
    half step from a raw value (rounded away from zero) and one ulp either side of them."""
    span = f.maximum - f.minimum
    tie = st.integers(f.raw_min - 2, f.raw_max + 1).map(lambda k: (k + 0.5) * f.scale + f.offset)
    near_tie = st.tuples(tie, st.sampled_from([-math.inf, math.inf])).map(lambda t: math.nextafter(*t))
    limits = st.sampled_from(
        [
            f.minimum,
            f.maximum,
            math.nextafter(f.minimum, -math.inf),
            math.nextafter(f.maximum, math.inf),
            0.0,
            -0.0,
        ]
    )
    return st.one_of(
        st.floats(f.minimum - span, f.maximum + span, allow_nan=False),
        tie,
        near_tie,
        limits,
        st.floats(allow_nan=False, allow_infinity=False, width=32),
    )


def int_values(f) -> st.SearchStrategy:
    inside = st.integers(f.raw_min, f.raw_max)
    return st.one_of(
        inside.map(f.kind) if f.kind is not int else inside, st.integers(f.raw_min - 3, f.raw_max + 3)
    )


def field_values(f) -> st.SearchStrategy:
    return float_values(f) if f.kind is float else int_values(f)


def with_crc(can_id: int, body: bytes) -> bytes:
    return bytes([crc8_autosar_bitwise(can_id.to_bytes(2, "little") + body)]) + body


# ---- the shipped DBC ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "case",
    json.loads((VECTORS / "messages.json").read_text())["cases"],
    ids=lambda c: f"{c['message']}-{c['note']}",
)
def test_every_message_vector_both_ways(case):
    spec = next(s for s in SPECS if s.name == case["message"])
    message = spec.cls(
        **{
            f.name: (f.kind(case["fields"][f.name]) if f.kind is not float else case["fields"][f.name])
            for f in spec.fields
        }
    )
    data = bytes.fromhex(case["data"])
    assert (
        codec.encode(message, case["counter"])
        == codec.reference_encode(message, case["counter"])
        == (case["can_id"], data)
    )
    assert_same_decode(CODEC, case["can_id"], data)


@pytest.mark.parametrize(
    "case", json.loads((VECTORS / "can_invalid.json").read_text())["cases"], ids=lambda c: c["name"]
)
def test_every_invalid_vector_is_refused_alike(case):
    data = bytes.fromhex(case["data"])
    assert_same_decode(CODEC, case["can_id"], data)
    assert outcome(codec.decode, case["can_id"], data)[3] == case["reason"]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
@settings(max_examples=300)
@given(data=st.data())
def test_encode_matches_cantools_over_each_field_range(spec, data):
    values = [data.draw(field_values(f), label=f.name) for f in spec.fields]
    counter = data.draw(st.integers(-40, 40), label="counter")
    message = spec.cls(*values)
    assert_same_encode(CODEC, message, counter)
    result = outcome(codec.encode, message, counter)
    if result[0] == "ok":
        assert_same_decode(CODEC, *result[1])


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
@settings(max_examples=300)
@given(body=st.data())
def test_decode_matches_cantools_on_random_payloads_with_a_valid_crc(spec, body):
    """Every raw value of every signal, in range or not: the same message or the same 'range' refusal."""
    tail = body.draw(st.binary(min_size=spec.length - 1, max_size=spec.length - 1))
    assert_same_decode(CODEC, spec.frame_id, with_crc(spec.frame_id, tail))


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
def test_raw_values_at_and_past_each_limit_are_refused_alike(spec):
    """Each field at raw_min - 1, raw_min, raw_max, raw_max + 1 (where its bits can hold them), the
    others mid-range: the same message, or 'range' with the same text, from both decoders."""
    mid = {f.name: (f.raw_min + f.raw_max) // 2 for f in spec.fields}
    for f in spec.fields:
        lo, hi = BitField.of(spec.dbc.get_signal_by_name(f.name)).raw_bounds()
        for raw in (f.raw_min - 1, f.raw_min, f.raw_max, f.raw_max + 1):
            if not lo <= raw <= hi:
                continue
            payload = spec.dbc.encode(
                {"crc": 0, "counter": 7, **mid, f.name: raw}, scaling=False, padding=False, strict=False
            )
            data = with_crc(spec.frame_id, payload[1:])
            assert_same_decode(CODEC, spec.frame_id, data)
            refused = not f.raw_min <= raw <= f.raw_max
            assert (outcome(codec.decode, spec.frame_id, data)[3] == "range") is refused, (f.name, raw)


@given(st.sampled_from([s.frame_id for s in SPECS] + [0x7FF, 0x000, 0x121]), st.binary(max_size=9))
def test_decode_matches_cantools_on_any_bytes(can_id, data):
    assert_same_decode(CODEC, can_id, data)
    # the link hands decode a bytearray at times: bytes-like, the same result
    assert_same_decode(CODEC, can_id, cast(bytes, bytearray(data)))


@pytest.mark.parametrize(
    "data",
    [list(range(8)), memoryview(bytes(8)), np.zeros(8, np.uint8), 8, None, "abcdefgh", b"", bytearray(9)],
    ids=repr,
)
def test_decode_takes_what_bytes_takes_like_the_reference(data):
    for spec in SPECS:
        assert_same_decode(CODEC, spec.frame_id, data)


@pytest.mark.parametrize(
    "value", [np.float64(0.25), np.float32(-1.5), 3, True, None, "1", math.nan, -math.inf, 1e300]
)
def test_odd_field_values_get_the_reference_treatment(value):
    from protocols.messages import DriveCommand, Heartbeat

    assert_same_encode(CODEC, DriveCommand(value, 0.0), 1)
    assert_same_encode(CODEC, Heartbeat(value), np.int64(17))


@pytest.mark.parametrize(
    "counter",
    [
        0,
        15,
        16,
        -1,
        -17,
        2**70,
        -(2**70),
        True,
        np.int64(-3),
        np.uint8(200),
        3.0,
        3.7,
        -0.5,
        np.float64(9.9),
        "3",
    ]
    + [None, math.nan, b"\x01", object()],
    ids=repr,
)
def test_odd_counters_get_the_reference_treatment(counter):
    """The rolling counter of any kind: masked where it is an int, int() of it first otherwise."""
    for spec in SPECS:
        low = [f.minimum if f.kind is float else f.kind(f.raw_min) for f in spec.fields]
        assert_same_encode(CODEC, spec.cls(*low), counter)


def test_an_infinite_counter_overflows_like_the_reference():
    message = SPECS[0].cls(*[f.minimum if f.kind is float else f.kind(f.raw_min) for f in SPECS[0].fields])
    for encode in (CODEC.reference_encode, CODEC.encode, codec.encode):
        with pytest.raises(OverflowError):
            encode(message, math.inf)  # type: ignore[arg-type]


def test_encode_refuses_what_is_not_a_message_like_the_reference():
    assert_same_encode(CODEC, object(), 0)


def test_the_shipped_layouts_compile_to_one_struct_each():
    for spec in SPECS:
        source = CODEC.compiled[spec.frame_id].source
        assert "UNPACK(data)" in source and "PACK(" in source and "int.from_bytes" not in source, spec.name


# ---- other layouts: the same DBC with signals moved -----------------------------------------------

MOVED = {
    "unaligned v (shifts and masks)": [
        ("SG_ v : 16|16@1- (0.001,0) [-10|10]", "SG_ v : 12|15@1- (0.001,0) [-10|10]")
    ],
    "Motorola w": [("SG_ w : 32|16@1- (0.001,0)", "SG_ w : 39|16@0- (0.001,0)")],
    "signed fields off the CRC's word grid": [
        ("SG_ v : 16|16@1- (0.001,0) [-10|10]", "SG_ v : 24|16@1- (0.001,0) [-10|10]"),
        ("SG_ w : 32|16@1- (0.001,0) [-10|10]", "SG_ w : 40|8@1- (0.1,0) [-10|10]"),
    ],
    "offsets and sub-byte mode": [
        (
            "SG_ battery_voltage : 32|16@1+ (0.01,0) [0|60]",
            "SG_ battery_voltage : 32|16@1+ (0.01,-5) [-5|55]",
        ),
        ("SG_ v : 16|16@1- (0.001,0) [-10|10]", "SG_ v : 16|16@1- (0.001,2) [-8|10]"),
        ("SG_ yaw_rate : 16|16@1- (0.0002,0) [-6.5|6.5]", "SG_ yaw_rate : 16|16@1- (0.0002,7) [0.5|6.5]"),
        ("SG_ mode : 16|8@1+ (1,0) [0|3]", "SG_ mode : 18|3@1+ (1,0) [0|3]"),
    ],
}


@pytest.fixture(scope="module", params=sorted(MOVED))
def moved(request):
    text = DBC_TEXT
    for old, new in MOVED[request.param]:
        assert old in text
        text = text.replace(old, new)
    return Codec(cantools.database.load_string(text, database_format="dbc", strict=True))


@settings(max_examples=200)
@given(data=st.data())
def test_a_moved_layout_compiles_and_agrees_with_cantools(moved, data):
    spec = data.draw(st.sampled_from(sorted(moved.by_type.values(), key=lambda s: s.frame_id)))
    message = spec.cls(*[data.draw(field_values(f)) for f in spec.fields])
    assert_same_encode(moved, message, 5)
    tail = data.draw(st.binary(min_size=spec.length - 1, max_size=spec.length - 1))
    assert_same_decode(moved, spec.frame_id, with_crc(spec.frame_id, tail))


def test_a_range_the_signal_cannot_hold_is_refused():
    text = DBC_TEXT.replace(
        "SG_ host_state : 16|8@1+ (1,0) [0|255]", "SG_ host_state : 16|8@1+ (1,0) [0|300]"
    )
    with pytest.raises(
        ProtocolError, match=r"Heartbeat.host_state: range \[0, 300\] does not fit an unsigned 8-bit"
    ):
        Codec(cantools.database.load_string(text, database_format="dbc"))


# ---- raw layouts: random signals of both byte orders ----------------------------------------------


@st.composite
def layouts(draw):
    """A cantools message of 1..8 bytes cut into byte segments, each Intel or Motorola, filled with
    signals at random or byte-aligned positions (so both the struct and the integer plan are built)."""
    n = draw(st.integers(1, 8))
    cuts = sorted(draw(st.sets(st.integers(1, n - 1), max_size=3))) if n > 1 else []
    signals: list[DbcSignal] = []
    for a, b in zip([0] + cuts, cuts + [n]):
        big = draw(st.booleans())
        pos, top = 0, 8 * (b - a)  # bit offsets inside the segment, in that byte order's integer
        while pos < top and draw(st.integers(0, 3)):
            if draw(st.booleans()):  # byte-aligned 8/16/32/64-bit
                pos = -(-pos // 8) * 8
                choices = [w for w in (8, 16, 32, 64) if pos + w <= top]
                if not choices:
                    break
                length = draw(st.sampled_from(choices))
            else:
                pos += draw(st.integers(0, 3))
                if pos >= top:
                    break
                length = draw(st.integers(1, min(64, top - pos)))
            if big:  # position in the big-endian payload integer -> DBC start (MSB)
                msb = 8 * (n - b) + pos + length - 1
                start = 8 * (n - 1 - msb // 8) + msb % 8
            else:
                start = 8 * a + pos
            signals.append(
                DbcSignal(
                    name=f"s{len(signals)}",
                    start=start,
                    length=length,
                    byte_order="big_endian" if big else "little_endian",
                    is_signed=draw(st.booleans()),
                )
            )
            pos += length
    return DbcMessage(frame_id=1, name="M", length=n, signals=signals, strict=True)


@settings(max_examples=400)
@given(layouts(), st.data())
def test_raw_pack_and_unpack_match_cantools_on_random_layouts(message, data):
    layout = compile_layout(message)
    bounds = [BitField.of(s).raw_bounds() for s in message.signals]
    raw = [data.draw(st.integers(lo, hi)) for lo, hi in bounds]
    expected = message.encode(dict(zip(layout.names, raw)), scaling=False, padding=False, strict=False)
    assert layout.pack(*raw) == expected
    assert layout.unpack(expected) == tuple(raw)
    payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
    decoded = message.decode(payload, decode_choices=False, scaling=False)
    assert layout.unpack(payload) == tuple(decoded[name] for name in layout.names)


def test_random_layouts_reach_both_plans():
    aligned = DbcMessage(
        frame_id=1,
        name="A",
        length=4,
        signals=[DbcSignal("a", 0, 16, is_signed=True), DbcSignal("b", 16, 3), DbcSignal("c", 20, 4)],
        strict=True,
    )
    unaligned = DbcMessage(frame_id=2, name="U", length=4, signals=[DbcSignal("a", 4, 16)], strict=True)
    assert "int.from_bytes" not in compile_layout(aligned).source
    assert "int.from_bytes" in compile_layout(unaligned).source


def test_decoded_messages_skip_init_only_where_it_only_stores():
    from protocols.messages import Imu

    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        x: float

        def __post_init__(self) -> None:
            if not math.isfinite(self.x):
                raise ValueError("x must be finite")

    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        x: float

    assert slot_setters(Imu) is not None
    assert slot_setters(Checked) is None and slot_setters(NoSlots) is None
    assert slot_builder(Checked) is None and slot_builder(NoSlots) is None

    @dataclasses.dataclass(frozen=True, slots=True)
    class Base:
        x: float

    @dataclasses.dataclass(frozen=True, slots=True)
    class Derived(Base):  # its slots extend its base's: another layout than one plain class
        y: float

    assert slot_builder(Derived) is None
    # what the decoder builds through the plain class is the message the constructor builds
    from protocols import codec

    decoded, counter = codec.decode(*codec.encode(Imu(yaw_rate=0.1, accel_x=-0.5, accel_y=2.0), 9))
    assert type(decoded) is Imu and counter == 9
    assert decoded == Imu(yaw_rate=0.1, accel_x=-0.5, accel_y=2.0)
    assert hash(decoded) == hash(Imu(yaw_rate=0.1, accel_x=-0.5, accel_y=2.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        decoded.yaw_rate = 1.0  # type: ignore[misc]
    assert "m.__class__ = CLS" in codec.CODEC.compiled[0x120].source


@given(
    st.one_of(
        st.sampled_from([s.frame_id for s in SPECS]),
        st.integers(-(2**40), 2**40),
        st.sampled_from([0x120 + 0.0, True, np.int64(0x20), None, "0x120", 0x120 + 0.5]),
    ),
    st.binary(max_size=9),
)
def test_the_module_decode_dispatches_any_id_as_the_codec_does(can_id, data):
    """Ids of every kind, in and out of the DBC (ints, a float, numpy, None, a str): the module's decode
    gives what Codec.decode gives, errors included."""
    try:
        expected = outcome(CODEC.decode, can_id, data)
    except Exception as err:  # e.g. formatting a str id as hex: the same must escape the module's
        with pytest.raises(type(err)):
            codec.decode(can_id, data)
        return
    assert outcome(codec.decode, can_id, data) == expected


def test_the_module_encode_refuses_what_is_not_a_message_as_the_codec_does():
    for thing in (object(), None, 3, (0.5, 0.25), Codec):
        assert outcome(codec.encode, thing, 0) == outcome(CODEC.encode, thing, 0)
    drive = next(s.cls for s in SPECS if s.name == "DriveCommand")
    sub: type = dataclasses.dataclass(frozen=True)(type("Sub", (drive,), {"__annotations__": {}}))
    message = sub(v=0.5, w=0.25)  # a subclass is not the message: the exact type is looked up
    assert outcome(codec.encode, message, 0) == outcome(CODEC.encode, message, 0)
    assert outcome(codec.encode, message, 0)[:2] == ("raised", "EncodeError")
