"""The CAN codec: encode -> decode identity within resolution, saturation, rejection of bad frames,
the DBC fingerprint and the version check."""

from __future__ import annotations

import math
import re
from typing import cast

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import codec
from protocols.codec import CODEC, Codec, EncodeError, canonical_layout, fingerprint_of, round_half_away
from protocols.crc import crc8_autosar, crc8_autosar_bitwise, detects_all_3_bit_errors
from protocols.errors import FingerprintMismatch, FrameError, ProtocolError
from protocols.messages import (
    CHASSIS_TO_HOST,
    HOST_TO_CHASSIS,
    ChassisMode,
    Control,
    ControlAction,
    DriveCommand,
    FaultBits,
    Heartbeat,
    Imu,
    Message,
    Status,
    Version,
    WheelOdometry,
)


def field_strategy(f):
    if f.kind is float:
        span = f.maximum - f.minimum
        return st.floats(f.minimum - span, f.maximum + span, allow_nan=False)
    if f.kind is int:
        return st.integers(f.raw_min, f.raw_max)
    return st.sampled_from([f.kind(v) for v in range(f.raw_min, f.raw_max + 1)])


MESSAGE_STRATEGY = st.one_of(
    [st.builds(spec.cls, *[field_strategy(f) for f in spec.fields]) for spec in CODEC.by_type.values()]
)


def test_every_message_type_has_a_classic_can_layout():
    assert set(CODEC.by_type) == set(HOST_TO_CHASSIS + CHASSIS_TO_HOST)
    ids = [s.frame_id for s in CODEC.by_type.values()]
    assert len(set(ids)) == len(ids) and all(i <= 0x7FF for i in ids)
    assert all(1 <= s.length <= 8 for s in CODEC.by_type.values())
    # e-stop and commands win arbitration over telemetry
    assert (
        codec.can_id_of(Control)
        < codec.can_id_of(DriveCommand)
        < min(codec.can_id_of(c) for c in CHASSIS_TO_HOST)
    )


@settings(max_examples=400)
@given(MESSAGE_STRATEGY, st.integers(0, 1000))
def test_encode_decode_is_identity_within_resolution(message, counter):
    can_id, data = codec.encode(message, counter)
    spec = CODEC.by_type[type(message)]
    assert can_id == spec.frame_id and len(data) == spec.length
    decoded, got_counter = codec.decode(can_id, data)
    assert type(decoded) is type(message) and got_counter == counter % 16
    for f in spec.fields:
        sent, got = getattr(message, f.name), getattr(decoded, f.name)
        if f.kind is float:
            expected = min(max(sent, f.minimum), f.maximum)  # saturation at the limits
            assert abs(got - expected) <= f.scale / 2 * (1 + 1e-9), (f.name, sent, got)
            assert f.minimum <= got <= f.maximum
        else:
            assert got == sent and type(got) is type(sent)
    # re-encoding the decoded message gives the same bytes (quantisation is idempotent)
    assert codec.encode(decoded, counter) == (can_id, data)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_refused_on_encode(bad):
    with pytest.raises(EncodeError, match=r"DriveCommand\.v: not finite"):
        codec.encode(DriveCommand(v=bad, w=0.0), 0)


def test_integer_fields_out_of_range_are_refused_on_encode():
    with pytest.raises(EncodeError, match="last_command_counter"):
        codec.encode(Status(ChassisMode.IDLE, FaultBits.NONE, 24.0, 16), 0)
    with pytest.raises(EncodeError, match="host_state"):
        codec.encode(Heartbeat(256), 0)
    with pytest.raises(EncodeError, match="not a protocol message"):
        codec.encode(object(), 0)  # type: ignore[arg-type]


def test_saturation_and_rounding_at_the_limits():
    _, data = codec.encode(DriveCommand(v=123.0, w=-123.0), 0)
    assert codec.decode(0x20, data)[0] == DriveCommand(v=10.0, w=-10.0)
    # ties round away from zero, as C round() does in the firmware
    assert [round_half_away(q) for q in (0.5, 1.5, 2.5, -0.5, -2.5, 0.49999)] == [1, 2, 3, -1, -3, 0]


@given(st.binary(max_size=64))
def test_crc8_table_matches_the_bitwise_definition(data):
    assert crc8_autosar(data) == crc8_autosar_bitwise(data)


def test_the_e2e_crc_catches_every_3_bit_error_at_every_message_length():
    """Why CRC-8/AUTOSAR (0x2F) and not SAE J1850 (0x1D): distance 4 at our lengths (SPEC.md 2.1)."""
    for n in sorted({2 + s.length - 1 for s in CODEC.by_type.values()}):  # id bytes + payload bytes 1..n-1
        assert detects_all_3_bit_errors(crc8_autosar, n, 8), n

    def j1850(data: bytes) -> int:  # the profile-1 polynomial, for comparison
        c = 0xFF
        for byte in data:
            c ^= byte
            for _ in range(8):
                c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        return c ^ 0xFF

    assert not detects_all_3_bit_errors(j1850, 9, 8)


def test_e2e_crc_matches_an_independent_implementation_and_covers_the_id():
    messages: list[Message] = [DriveCommand(0.3, 0.1), Imu(0.01, 9.8, -0.1), Control(ControlAction.ESTOP)]
    for counter, message in enumerate(messages):
        can_id, data = codec.encode(message, counter)
        assert data[0] == crc8_autosar_bitwise(can_id.to_bytes(2, "little") + data[1:])
    # the same payload under another id of the same length fails: the id is part of the CRC
    _, data = codec.encode(WheelOdometry(1.0, 1.0), 0)
    assert CODEC.by_type[DriveCommand].length == len(data)
    with pytest.raises(FrameError) as err:
        codec.decode(codec.can_id_of(DriveCommand), data)
    assert err.value.reason == "e2e_crc"


def test_every_single_bit_error_is_detected():
    messages: list[Message] = [
        DriveCommand(0.5, -0.25),
        Status(ChassisMode.FAULT, FaultBits.MOTOR, 23.9, 4),
        codec.version_message(),
    ]
    for message in messages:
        can_id, data = codec.encode(message, 9)
        for bit in range(len(data) * 8):
            bad = bytearray(data)
            bad[bit // 8] ^= 1 << (bit % 8)
            with pytest.raises(FrameError) as err:
                codec.decode(can_id, bytes(bad))
            assert err.value.reason == "e2e_crc"


def with_crc(can_id: int, body: bytes) -> bytes:
    return bytes([crc8_autosar_bitwise(can_id.to_bytes(2, "little") + body)]) + body


@pytest.mark.parametrize(
    "can_id, data, reason",
    [
        (0x7FF, bytes(8), "unknown_id"),
        (0x20, bytes(5), "length"),
        (0x20, bytes(7), "length"),
        (0x20, bytes(6), "e2e_crc"),
        (0x10, with_crc(0x10, bytes([0x00, 6])), "range"),  # action 6 is not defined
        (0x20, with_crc(0x20, bytes([0x00, 0x11, 0x27, 0, 0])), "range"),  # v raw 10001 > 10 m/s
        (0x130, with_crc(0x130, bytes([0x00, 4, 0, 0, 0, 0])), "range"),  # mode 4
        (0x130, with_crc(0x130, bytes([0x00, 0, 0x80, 0, 0, 0])), "range"),  # reserved fault bit 7
    ],
)
def test_invalid_frames_are_rejected_with_their_reason(can_id, data, reason):
    with pytest.raises(FrameError) as err:
        codec.decode(can_id, data)
    assert err.value.reason == reason
    assert isinstance(err.value, ProtocolError)


def test_version_check_accepts_this_build_and_refuses_others():
    own = codec.version_message()
    assert own == Version(codec.PROTOCOL_MAJOR, codec.PROTOCOL_MINOR, codec.FINGERPRINT)
    codec.check_version(own)
    codec.check_version(Version(own.major, own.minor + 1, own.fingerprint))  # same layout, newer minor
    with pytest.raises(FingerprintMismatch, match=r"fingerprint 0x0000BEEF.*same orchard\.dbc"):
        codec.check_version(Version(own.major, own.minor, 0xBEEF))
    with pytest.raises(FingerprintMismatch):
        codec.check_version(Version(own.major + 1, 0, own.fingerprint))
    assert codec.decode(*codec.encode(own, 0))[0] == own


DBC_TEXT = codec.DBC_PATH.read_text()


def fingerprint_of_text(text: str) -> int:
    return fingerprint_of(cantools.database.load_string(text, database_format="dbc"))


def test_fingerprint_ignores_formatting_and_comments():
    assert fingerprint_of_text(DBC_TEXT) == codec.FINGERPRINT
    reformatted = re.sub(r" +", "  ", DBC_TEXT).replace("\n", "\n\n")
    assert fingerprint_of_text(reformatted) == codec.FINGERPRINT
    recommented = DBC_TEXT.replace("Resolution 1 mm/s; saturates at +-10 m/s.", "Reworded comment.")
    assert recommented != DBC_TEXT and fingerprint_of_text(recommented) == codec.FINGERPRINT
    regenerated = CODEC.db.as_dbc_string()  # cantools' own rendering, different order and spacing
    assert regenerated != DBC_TEXT and fingerprint_of_text(regenerated) == codec.FINGERPRINT


@pytest.mark.parametrize(
    "old, new",
    [
        ("SG_ v : 16|16@1- (0.001,0) [-10|10]", "SG_ v : 16|16@1- (0.002,0) [-10|10]"),  # scale
        ("SG_ v : 16|16@1- (0.001,0) [-10|10]", "SG_ v : 16|16@1- (0.001,0) [-10|12]"),  # limit
        ("SG_ w : 32|16@1- (0.001,0)", "SG_ w : 32|16@1+ (0.001,0)"),  # signedness
        ("BO_ 48 Heartbeat: 3 Host", "BO_ 49 Heartbeat: 3 Host"),  # id
        ("SG_ accel_y : 48|16@1-", "SG_ accel_z : 48|16@1-"),  # name
    ],
)
def test_fingerprint_changes_with_any_layout_change(old, new):
    assert old in DBC_TEXT
    text = DBC_TEXT.replace(old, new).replace("VAL_ 48 ", "VAL_ 49 ")
    assert fingerprint_of_text(text) != codec.FINGERPRINT


def test_canonical_layout_is_what_the_fingerprint_hashes():
    layout = canonical_layout(CODEC.db)
    assert '"DriveCommand"' in layout and "Resolution" not in layout


def test_numpy_scalars_encode_like_python_numbers():
    import numpy as np

    # the fields say float and int; numpy scalars from array maths reaching them must encode all the same
    assert codec.encode(DriveCommand(cast(float, np.float32(0.5)), np.float64(-0.25)), 1) == codec.encode(
        DriveCommand(0.5, -0.25), 1
    )
    assert codec.encode(Heartbeat(cast(int, np.int64(7))), 2) == codec.encode(Heartbeat(7), 2)


def test_a_dbc_range_wider_than_its_enum_is_refused():
    text = DBC_TEXT.replace("SG_ mode : 16|8@1+ (1,0) [0|3]", "SG_ mode : 16|8@1+ (1,0) [0|4]")
    with pytest.raises(ProtocolError, match=r"Status.mode: DBC range allows \[4\]"):
        Codec(cantools.database.load_string(text, database_format="dbc"))


def test_a_dbc_that_disagrees_with_the_dataclasses_is_refused():
    text = DBC_TEXT.replace("SG_ host_state :", "SG_ host_mode :").replace(
        "CM_ SG_ 48 host_state", "CM_ SG_ 48 host_mode"
    )
    with pytest.raises(ProtocolError, match="Heartbeat: dataclass fields"):
        Codec(cantools.database.load_string(text, database_format="dbc"))


def test_enum_fields_decode_to_their_enum_types():
    msg, _ = codec.decode(
        *codec.encode(Status(ChassisMode.ESTOP, FaultBits.ESTOP | FaultBits.WATCHDOG, 12.34, 3), 1)
    )
    assert isinstance(msg, Status)
    assert msg.mode is ChassisMode.ESTOP and msg.faults == FaultBits.ESTOP | FaultBits.WATCHDOG
    assert isinstance(msg.faults, FaultBits) and math.isclose(msg.battery_voltage, 12.34)


@pytest.mark.parametrize("module", ["protocols.codec", "protocols.crc", "protocols.e2e", "protocols.framing"])
def test_docstring_examples_hold(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module))
    assert result.attempted > 0 and result.failed == 0
