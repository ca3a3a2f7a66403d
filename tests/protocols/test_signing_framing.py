"""Signed serial frames (SPEC.md 4.1, 4.3): ``encode_frame(..., signature=)`` and the keyed
``FrameDecoder``, and that a receiver without a key still refuses every signed frame."""

from __future__ import annotations

import json
from typing import cast

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import generate, signing
from protocols.crc import crc16_ccitt
from protocols.framing import (
    SIGNATURE_LENGTH,
    FrameDecoder,
    cobs_decode,
    cobs_encode,
    decode_frame,
    decode_signed_frame,
    encode_frame,
)
from protocols.signing_vectors import DRIVE, TEST_KEY

BLOCK = signing.sign(TEST_KEY, 1, 123456789, *DRIVE)


def keyed_feed(decoder: FrameDecoder, chunk: bytes) -> list[tuple[int, bytes, bytes | None]]:
    """A keyed decoder's frames: FrameDecoder.feed is annotated with the keyless (can_id, data)
    shape; keyed, each frame also carries its signature block or None."""
    return cast(list[tuple[int, bytes, bytes | None]], decoder.feed(chunk))


#: the SPEC.md 4.3 worked example: DriveCommand (v 0.5, w -0.25, counter 3), test key, key id 1,
#: timestamp 123456789, on the wire
SPEC_WIRE = "00 03 01 20 0c 6b 03 f4 01 06 ff 01 15 cd 5b 07 01 0b b4 a3 63 e3 b2 2a 61 b7 e6 d8 00"


def test_signed_frame_layout():
    wire = encode_frame(*DRIVE, signature=BLOCK)
    body = cobs_decode(wire[1:-1])
    assert wire[0] == 0 and wire[-1] == 0 and 0 not in wire[1:-1]
    assert body[0] == 0x01 and body[1:3] == (0x020).to_bytes(2, "little") and body[3:9] == DRIVE[1]
    assert body[9:24] == BLOCK
    assert body[24:] == crc16_ccitt(body[:24]).to_bytes(2, "little")  # the CRC-16 covers the block
    assert len(wire) == 29  # 26 bytes, COBS + 1, 2 delimiters
    assert wire.hex(" ") == SPEC_WIRE


def test_largest_signed_frame_is_31_bytes_on_the_wire():
    block = signing.sign(TEST_KEY, 255, (1 << 48) - 1, 0x7FF, b"\xff" * 8)
    assert len(encode_frame(0x7FF, b"\xff" * 8, signature=block)) == 31


def test_keyed_decoder_returns_the_block_and_unsigned_frames():
    d = FrameDecoder(keyed=True)
    frames = d.feed(encode_frame(*DRIVE, signature=BLOCK) + encode_frame(*DRIVE))
    assert frames == [(0x020, DRIVE[1], BLOCK), (0x020, DRIVE[1], None)]
    assert d.accepted == 2 and not d.rejected


def test_receiver_without_key_refuses_signed_frames():
    d = FrameDecoder()
    assert d.feed(encode_frame(*DRIVE, signature=BLOCK) + encode_frame(*DRIVE)) == [DRIVE]
    assert d.rejected == {"signed": 1}


def test_vector_signed_frame_still_refused_without_key():
    vectors = json.loads((generate.VECTORS_DIR / "serial_invalid.json").read_text())
    case = next(c for c in vectors["cases"] if "signed" in c["rejected"])
    d = FrameDecoder()
    assert d.feed(bytes.fromhex(case["stream"])) == [] and d.rejected == {"signed": 1}
    keyed = FrameDecoder(keyed=True)
    [(can_id, data, block)] = keyed_feed(keyed, bytes.fromhex(case["stream"]))
    assert block is not None and (can_id, len(data), len(block)) == (0x020, 6, SIGNATURE_LENGTH)


def _wire(body: bytes) -> bytes:
    return b"\x00" + cobs_encode(body + crc16_ccitt(body).to_bytes(2, "little")) + b"\x00"


@pytest.mark.parametrize(
    "body, reason",
    [
        (b"\x01\x20\x00" + bytes(14), "length"),  # one byte short of a signature block
        (b"\x01\x20\x00" + bytes(9) + BLOCK, "long"),  # 9 data bytes: beyond the largest frame
        (b"\x03\x20\x00" + DRIVE[1] + BLOCK, "flags"),  # SIGNED and a reserved bit
        (b"\x01\x00\x08" + DRIVE[1] + BLOCK, "can_id"),
    ],
)
def test_keyed_decoder_rejections(body, reason):
    d = FrameDecoder(keyed=True)
    assert d.feed(_wire(body)) == [] and d.rejected == {reason: 1}


def test_signed_frame_with_a_damaged_byte_fails_the_crc():
    wire = bytearray(encode_frame(*DRIVE, signature=BLOCK))
    wire[20] ^= 0x04
    d = FrameDecoder(keyed=True)
    assert d.feed(bytes(wire)) == [] and d.rejected == {"crc": 1}


def test_encode_refuses_a_block_of_the_wrong_length():
    with pytest.raises(ValueError):
        encode_frame(*DRIVE, signature=BLOCK[:-1])


@settings(max_examples=300)
@given(st.binary(max_size=80))
def test_keyed_decoder_never_raises_and_agrees_on_unsigned_frames(stream):
    keyed, plain = FrameDecoder(keyed=True), FrameDecoder()
    got_keyed = keyed_feed(keyed, stream + b"\x00")
    got_plain = plain.feed(stream + b"\x00")
    assert [(i, d) for i, d, s in got_keyed if s is None] == got_plain
    # what the keyless receiver calls "signed" the keyed one returns or rejects as "length"
    signed = plain.rejected.get("signed", 0)
    assert sum(1 for *_, s in got_keyed if s is not None) + keyed.rejected.get(
        "length", 0
    ) == signed + plain.rejected.get("length", 0)


def test_random_signed_frames_round_trip():
    rng = np.random.default_rng(43)
    d = FrameDecoder(keyed=True)
    expected, stream = [], b""
    for _ in range(300):
        can_id, data = int(rng.integers(0, 0x800)), rng.bytes(int(rng.integers(0, 9)))
        block = signing.sign(TEST_KEY, int(rng.integers(0, 256)), int(rng.integers(0, 1 << 48)), can_id, data)
        stream += encode_frame(can_id, data, signature=block)
        expected.append((can_id, data, block))
        assert decode_signed_frame(encode_frame(can_id, data, signature=block)[1:-1]) == (can_id, data, block)
    assert d.feed(stream) == expected and not d.rejected
    with pytest.raises(Exception) as err:
        decode_frame(encode_frame(*DRIVE, signature=BLOCK)[1:-1])
    assert getattr(err.value, "reason", "") == "signed"
