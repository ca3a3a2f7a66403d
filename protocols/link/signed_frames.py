"""Serial frames with a signature block (SPEC.md 4.1, 4.3), for links that sign or verify.

``encode_signed_frame`` writes ``0x00 COBS(0x01 can_id data signature crc16) 0x00``;
``decode_signed_frame`` returns ``(can_id, data, signature)`` for a signed frame and
``(can_id, data, None)`` for an unsigned one, checking everything ``framing.decode_frame`` checks
in the same order; :class:`KeyedFrameDecoder` is the incremental receiver of a keyed link.
``protocols.framing`` itself keeps rejecting signed frames (``signed``): a receiver without a key
never sees a signature block.
"""

from __future__ import annotations

from protocols.crc import CRC16_INIT, crc16_update
from protocols.errors import FrameError
from protocols.framing import (
    FLAG_SIGNED,
    MAX_CAN_ID,
    MAX_ENCODED_LENGTH,
    SIGNATURE_LENGTH,
    FrameDecoder,
    cobs_decode,
    cobs_encode,
    decode_frame,
)

_HEADER = 3
_MAX_DATA = 8
_MIN_FRAME = _HEADER + 2


def encode_signed_frame(can_id: int, data: bytes, signature: bytes) -> bytes:
    """The complete serial frame of one signed CAN frame (``signature``: the 15-byte block)."""
    if not 0 <= can_id <= MAX_CAN_ID:
        raise ValueError(f"CAN id 0x{can_id:X} is not an 11-bit id")
    if len(data) > _MAX_DATA:
        raise ValueError(f"CAN payload of {len(data)} bytes exceeds {_MAX_DATA}")
    if len(signature) != SIGNATURE_LENGTH:
        raise ValueError(f"a signature block is {SIGNATURE_LENGTH} bytes, got {len(signature)}")
    body = bytes((FLAG_SIGNED, can_id & 0xFF, can_id >> 8)) + bytes(data) + bytes(signature)
    crc = crc16_update(body, CRC16_INIT)
    return b"\x00" + cobs_encode(body + bytes((crc & 0xFF, crc >> 8))) + b"\x00"


def decode_signed_frame(encoded: bytes) -> tuple[int, bytes, bytes | None]:
    """(can_id, data, signature block or None) of one COBS-encoded frame; ``FrameError`` otherwise."""
    if len(encoded) > MAX_ENCODED_LENGTH:
        raise FrameError("long", f"{len(encoded)} encoded bytes")
    body = cobs_decode(encoded)
    if len(body) < _MIN_FRAME or not body[0] & FLAG_SIGNED:
        can_id, data = decode_frame(encoded)   # an unsigned frame: every check as without a key
        return can_id, data, None
    crc = crc16_update(body[:-2], CRC16_INIT)
    if body[-2] != crc & 0xFF or body[-1] != crc >> 8:
        raise FrameError("crc", "CRC-16 mismatch")
    if body[0] & ~FLAG_SIGNED & 0xFF:
        raise FrameError("flags", f"reserved flag bits set (0x{body[0]:02X})")
    can_id = body[1] | body[2] << 8
    if can_id > MAX_CAN_ID:
        raise FrameError("can_id", f"0x{can_id:X} is not an 11-bit id")
    n_data = len(body) - _MIN_FRAME - SIGNATURE_LENGTH
    if not 0 <= n_data <= _MAX_DATA:    # too short for its signature block, or too long
        raise FrameError("length", f"signed frame of {len(body)} bytes: {n_data} data bytes")
    end = _HEADER + n_data
    return can_id, body[_HEADER:end], body[end:end + SIGNATURE_LENGTH]


class KeyedFrameDecoder(FrameDecoder):
    """:class:`~protocols.framing.FrameDecoder` for a receiver holding a key: ``feed`` returns
    ``(can_id, data, signature or None)`` per intact frame; the rejections are counted as there."""

    def feed(self, chunk: bytes) -> list[tuple[int, bytes, bytes | None]]:  # type: ignore[override]
        buf = self._buf + bytes(chunk)
        parts = buf.split(b"\x00")
        rest = parts.pop()
        if self._discarding and parts:
            self._discarding = False
            del parts[0]
        out: list[tuple[int, bytes, bytes | None]] = []
        for part in parts:
            if part:
                try:
                    out.append(decode_signed_frame(part))
                except FrameError as err:
                    self.rejected[err.reason] += 1
        if len(rest) > MAX_ENCODED_LENGTH:
            if not self._discarding:
                self.rejected["long"] += 1
            self._discarding = True
            rest = b""
        self._buf = rest
        self.accepted += len(out)
        return out


__all__ = ["encode_signed_frame", "decode_signed_frame", "KeyedFrameDecoder"]
