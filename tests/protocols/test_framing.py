"""Serial framing: COBS, CRC-16, the incremental decoder's recovery and its rejection reasons."""

from __future__ import annotations

from typing import assert_type

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import framing
from protocols.crc import (
    CRC16_INIT,
    CRC16_RESIDUE,
    crc16_ccitt,
    crc16_ccitt_bitwise,
    crc16_update,
    detects_all_3_bit_errors,
)
from protocols.errors import FrameError
from protocols.framing import (
    FrameDecoder,
    KeyedFrame,
    PlainFrame,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode_frame,
)

CAN_FRAMES = st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))


def frame_from_body(body: bytes) -> bytes:
    """A frame with an arbitrary body (flags, id, data) and a correct CRC-16."""
    return b"\x00" + cobs_encode(body + crc16_ccitt(body).to_bytes(2, "little")) + b"\x00"


@given(st.binary(max_size=64))
def test_crc16_matches_the_bitwise_definition(data):
    assert crc16_ccitt(data) == crc16_ccitt_bitwise(data)


def test_the_frame_crc_catches_every_3_bit_error_up_to_the_longest_frame():
    for n in (3, 3 + 8, 3 + 8 + framing.SIGNATURE_LENGTH):  # empty, full unsigned, full signed frame
        assert detects_all_3_bit_errors(crc16_ccitt, n, 16), n


def test_the_residue_of_every_crc_stored_little_endian_depends_on_its_two_bytes_xor_only():
    """Every register c followed by c itself, little-endian, ends at CRC16_RESIDUE[lo ^ hi]: all 2^16."""
    for c in range(1 << 16):
        lo, hi = c & 0xFF, c >> 8
        assert crc16_update(bytes((lo, hi)), c) == CRC16_RESIDUE[lo ^ hi], c


@pytest.mark.parametrize("prefix", [b"", b"\x00", b"\x00\x20\x01", bytes(range(1, 12)), b"\xff" * 26])
def test_the_residue_check_accepts_exactly_the_true_crc(prefix):
    """Over every one of the 2^16 trailers a prefix can get, the residue check passes for one: its CRC."""
    true = crc16_ccitt_bitwise(prefix)
    passing = [
        s
        for s in range(1 << 16)
        if crc16_update(prefix + s.to_bytes(2, "little"), CRC16_INIT) == CRC16_RESIDUE[(s & 0xFF) ^ (s >> 8)]
    ]
    assert passing == [true]


@settings(max_examples=500)
@given(st.binary(max_size=40), st.integers(0, 0xFFFF))
def test_the_residue_check_is_the_crc_compare_over_random_frames(prefix, trailer):
    """Random bodies with their true trailer or a random one: residue check == compute, slice, compare."""
    for stored in (crc16_ccitt(prefix), trailer):
        body = prefix + stored.to_bytes(2, "little")
        residue_ok = crc16_update(body, CRC16_INIT) == CRC16_RESIDUE[body[-1] ^ body[-2]]
        assert residue_ok == (crc16_ccitt_bitwise(body[:-2]) == int.from_bytes(body[-2:], "little"))


def test_crc_check_values():
    assert crc16_ccitt(b"123456789") == crc16_ccitt_bitwise(b"123456789") == 0x29B1


@given(st.binary(max_size=600))
def test_cobs_round_trip_and_no_zero_bytes(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


@given(st.binary(max_size=40))
def test_cobs_decode_raises_only_frame_error(data):
    try:
        cobs_decode(data)
    except FrameError as err:
        assert err.reason == "cobs"


@given(CAN_FRAMES)
def test_frame_round_trip(frame):
    can_id, data = frame
    wire = encode_frame(can_id, data)
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]
    assert len(wire) <= framing.MAX_ENCODED_LENGTH + 2
    body = cobs_decode(wire[1:-1])
    assert body[0] == 0 and int.from_bytes(body[1:3], "little") == can_id and body[3:-2] == data
    assert int.from_bytes(body[-2:], "little") == crc16_ccitt_bitwise(body[:-2])
    d = FrameDecoder()
    assert d.feed(wire) == [(can_id, data)] and d.accepted == 1 and not d.rejected


@settings(max_examples=300)
@given(st.lists(st.tuples(CAN_FRAMES, st.binary(max_size=60)), min_size=1, max_size=30), st.data())
def test_garbage_between_frames_loses_no_valid_frame(items, data):
    """Random bytes between frames (any bytes, 0x00 included) cost no intact frame, and feeding the
    stream in arbitrary chunks changes nothing."""
    stream = b"".join(garbage + encode_frame(*frame) for frame, garbage in items)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=20)))
    d = FrameDecoder()
    got = []
    for a, b in zip([0] + cuts, cuts + [len(stream)]):
        got += d.feed(stream[a:b])
    sent = [frame for frame, _ in items]
    it = iter(got)
    assert all(any(g == s for g in it) for s in sent), "a valid frame was lost"
    assert d.accepted == len(got)


def test_one_damaged_frame_costs_only_itself():
    frames = [encode_frame(0x110, bytes([i] * 6)) for i in range(1, 6)]
    damaged = frames[2][:5] + frames[2][7:]  # bytes lost in the middle of frame 3
    d = FrameDecoder()
    got = d.feed(b"".join(frames[:2]) + damaged + b"".join(frames[3:]))
    assert [data[0] for _, data in got] == [1, 2, 4, 5]
    assert sum(d.rejected.values()) == 1


def test_truncated_frames_are_rejected_and_the_next_one_recovered():
    wire = encode_frame(0x120, bytes(range(1, 9)))
    for cut in range(2, len(wire) - 1):
        d = FrameDecoder()
        got = d.feed(wire[:cut] + b"\x00" + wire)
        assert got == [(0x120, bytes(range(1, 9)))], cut
        assert sum(d.rejected.values()) == 1, cut


def test_every_single_bit_error_on_the_wire_is_rejected():
    for can_id, data in [(0x20, bytes.fromhex("6b03f40106ff")), (0x130, bytes(7)), (0x10, b"\x01\x02\x03")]:
        wire = encode_frame(can_id, data)
        for bit in range(8, (len(wire) - 1) * 8):
            bad = bytearray(wire)
            bad[bit // 8] ^= 1 << (bit % 8)
            d = FrameDecoder()
            got = d.feed(bytes(bad))
            assert all(g == (can_id, data) for g in got), (can_id, bit)
            assert got or sum(d.rejected.values()) >= 1


@pytest.mark.parametrize(
    "body, reason",
    [
        (b"\x00\x20", "short"),  # shorter than flags + id + crc
        (b"\x02\x20\x00\x01", "flags"),  # reserved flag bit 1
        (b"\x00\x00\x08\x01", "can_id"),  # 0x800 is not an 11-bit id
        (b"\x00\x20\x00" + bytes(9), "length"),  # 9 data bytes
        (b"\x01\x20\x00" + bytes(6) + bytes(15), "signed"),  # signed frame, no key
    ],
)
def test_well_formed_but_invalid_frames_are_counted_by_reason(body, reason):
    if reason == "short":
        wire = b"\x00" + cobs_encode(body + b"\x00") + b"\x00"
    else:
        wire = frame_from_body(body)
    d = FrameDecoder()
    assert d.feed(wire) == []
    assert d.rejected == {reason: 1}


def test_bad_crc_and_bad_cobs_are_counted():
    good = encode_frame(0x20, b"\x01\x02")
    bad_crc = bytearray(good)
    bad_crc[-2] ^= 0xFF if bad_crc[-2] != 0xFF else 0x01
    d = FrameDecoder()
    d.feed(bytes(bad_crc) + b"\x00\x09\x01\x00")
    assert d.rejected == {"crc": 1, "cobs": 1}


def test_an_overlong_run_is_counted_once_then_the_decoder_recovers():
    d = FrameDecoder()
    for _ in range(100):  # 10 kB without a delimiter: memory stays bounded
        assert d.feed(b"\x55" * 100) == []
        assert len(d._buf) <= framing.MAX_ENCODED_LENGTH
    assert d.feed(encode_frame(0x30, b"\x07\x00\x05")) == [(0x30, b"\x07\x00\x05")]
    assert d.rejected == {"long": 1}


def test_empty_frames_between_delimiters_are_ignored():
    d = FrameDecoder()
    assert d.feed(b"\x00" * 10) == [] and not d.rejected


def test_decode_frame_and_encoder_argument_checks():
    assert decode_frame(encode_frame(0x7FF, b"")[1:-1]) == (0x7FF, b"")
    with pytest.raises(ValueError):
        encode_frame(0x800, b"")
    with pytest.raises(ValueError):
        encode_frame(0x20, bytes(9))
    with pytest.raises(FrameError) as err:
        decode_frame(b"\x01" * 40)
    assert err.value.reason == "long"


def test_encode_frame_takes_any_buffer_as_its_bytes():
    data = bytes.fromhex("6b03f40106ff")
    wire = encode_frame(0x20, data)
    assert wire.hex(" ") == "00 01 02 20 09 6b 03 f4 01 06 ff a8 c7 00"  # the worked example of SPEC.md
    for buffer in (bytearray(data), memoryview(data)):  # typed bytes; a buffer worked before, still does
        assert encode_frame(0x20, buffer) == wire  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        encode_frame(0x20, [1, 2])  # type: ignore[arg-type]


def test_the_decoder_type_says_what_feed_returns():
    """mypy checks the assert_type lines: a keyed decoder's frames are typed with their block."""
    wire = encode_frame(0x20, b"\x01\x02")
    plain, keyed = FrameDecoder(), FrameDecoder(keyed=True)
    either = FrameDecoder(keyed=bool(len(wire) % 2))
    assert_type(plain.feed(wire), list[PlainFrame])
    assert_type(keyed.feed(wire), list[KeyedFrame])
    assert_type(either.feed(wire), list[PlainFrame | KeyedFrame])
    assert FrameDecoder().feed(wire) == [(0x20, b"\x01\x02")]
    assert FrameDecoder(keyed=True).feed(wire) == [(0x20, b"\x01\x02", None)]
