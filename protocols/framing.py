"""Serial framing: one CAN frame per serial frame, COBS-encoded between 0x00 delimiters.

Layout before COBS (SPEC.md section 4; all integers little-endian)::

    offset  size  field
    0       1     flags      bit 0 SIGNED (a 15-byte signature block follows the data), bits 1..7 = 0
    1       2     can_id     11-bit CAN id (0x000..0x7FF)
    3       n     data       the CAN payload, n = 0..8 (implied by the frame length)
    3+n     15    signature  only when SIGNED: key_id u8, timestamp u48, tag 8 bytes (SPEC.md 4.3)
    end-2   2     crc16      CRC-16/CCITT-FALSE over every byte before it

On the wire: ``0x00 COBS(frame) 0x00`` (COBS by the ``cobs`` package's C functions). The leading
delimiter closes whatever line noise came before, so noise between frames never costs an intact
frame; back-to-back frames give an empty frame between the two delimiters, which receivers ignore.

:class:`FrameDecoder` never raises: every complete frame is either returned or counted in
``rejected`` under one reason: ``cobs`` (invalid COBS), ``short`` (< 5 bytes), ``long`` (longer than
the largest frame), ``crc``, ``flags`` (reserved flag bits set), ``can_id`` (> 0x7FF), ``length``
(more than 8 data bytes), ``signed`` (a signed frame and the receiver holds no key to verify it).
A receiver holding a key uses ``FrameDecoder(keyed=True)``: it returns ``(can_id, data, signature)``
per frame (the 15-byte block, or None for an unsigned frame) and leaves verification to
``protocols.signing``; ``encode_frame(..., signature=block)`` sends a signed frame.

>>> wire = encode_frame(0x020, bytes.fromhex("6b03f40106ff"))
>>> wire.hex(" ")
'00 01 02 20 09 6b 03 f4 01 06 ff a8 c7 00'
>>> d = FrameDecoder()
>>> [(hex(i), data.hex()) for i, data in d.feed(b"noise" + wire)], dict(d.rejected)
([('0x20', '6b03f40106ff')], {'cobs': 1})
"""

from __future__ import annotations

import collections
import struct
from collections.abc import Callable
from typing import Any, Generic, Literal, TypeVar, overload

from cobs import cobs as _cobs

from protocols.crc import CRC16_INIT, CRC16_RESIDUE, crc16_update
from protocols.errors import FrameError

DELIMITER = 0x00
FLAG_SIGNED = 0x01
FLAGS_RESERVED = 0xFE
HEADER_LENGTH = 3  # flags + can_id
CRC_LENGTH = 2
MAX_DATA_LENGTH = 8  # classic CAN
MAX_CAN_ID = 0x7FF  # 11-bit ids
SIGNATURE_LENGTH = 15  # key_id (1) + timestamp (6) + truncated HMAC-SHA256 tag (8)
MIN_FRAME_LENGTH = HEADER_LENGTH + CRC_LENGTH
MAX_FRAME_LENGTH = HEADER_LENGTH + MAX_DATA_LENGTH + SIGNATURE_LENGTH + CRC_LENGTH
MAX_ENCODED_LENGTH = MAX_FRAME_LENGTH + 1  # COBS adds one byte per 254 (frames are shorter)
_MAX_UNSIGNED_LENGTH = HEADER_LENGTH + MAX_DATA_LENGTH + CRC_LENGTH
assert MAX_CAN_ID >> 8 == 7  # FrameDecoder.feed checks an id's high byte against 8

REJECT_REASONS = ("cobs", "short", "long", "crc", "flags", "can_id", "length", "signed")


# C functions, looked up once (the package ships no type information: their types are stated here)
_cobs_encode: Callable[[bytes], bytes] = _cobs.encode
_cobs_decode: Callable[[bytes], bytes] = _cobs.decode
_U16 = struct.Struct("<H")  # the frame's CAN id and CRC-16, little-endian
_CRC16_AFTER_FLAGS = crc16_update(b"\x00", CRC16_INIT)  # the CRC-16 register after an unsigned frame's flags


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: ``data`` without any 0x00 byte, one byte longer per 254
    (the ``cobs`` package's C implementation)."""
    return _cobs_encode(data)


def cobs_decode(encoded: bytes) -> bytes:
    """The inverse of :func:`cobs_encode`; ``FrameError("cobs")`` when ``encoded`` is not valid COBS
    (a code byte running past the end, or a 0x00 byte anywhere: a delimiter is no COBS data)."""
    try:
        return _cobs_decode(encoded)
    except _cobs.DecodeError as err:
        raise FrameError("cobs", f"{err} ({len(encoded)} bytes)") from None


#: ``_BODY_PACK[n](can_id, data, crc16)``: an unsigned frame's body after its flags byte, for ``n``
#: data bytes (id, data, CRC-16, little-endian), in one C call
_BODY_PACK: tuple[Callable[[int, bytes, int], bytes], ...] = tuple(
    struct.Struct(f"<H{n}sH").pack for n in range(MAX_DATA_LENGTH + 1)
)
#: the CRC-16 register after an unsigned frame's flags and the id, for every 11-bit id: the frame's
#: CRC then runs over its data alone
_CRC16_AFTER_ID = tuple(crc16_update(_U16.pack(i), _CRC16_AFTER_FLAGS) for i in range(MAX_CAN_ID + 1))


#: what surrounds the COBS encoding of an unsigned frame's body after its flags byte on the wire
_UNSIGNED_AROUND = (b"\x00\x01", b"\x00")


def encode_frame(can_id: int, data: bytes, signature: bytes | None = None) -> bytes:
    """The complete serial frame of one CAN frame: ``0x00 COBS(flags id data crc16) 0x00``, or with
    the 15-byte ``signature`` block (SPEC.md 4.3) ``0x00 COBS(0x01 id data signature crc16) 0x00``."""
    if signature is not None:
        return _encode_signed(can_id, data, signature)
    if not 0 <= can_id <= MAX_CAN_ID:
        raise ValueError(f"CAN id 0x{can_id:X} is not an 11-bit id")
    n = len(data)
    if n > MAX_DATA_LENGTH:
        raise ValueError(f"CAN payload of {n} bytes exceeds {MAX_DATA_LENGTH}")
    try:  # the body after its flags byte
        rest = _BODY_PACK[n](can_id, data, crc16_update(data, _CRC16_AFTER_ID[can_id]))
    except struct.error:  # struct packs bytes and bytearray only: any other buffer as bytes
        rest = _BODY_PACK[n](can_id, bytes(data), crc16_update(data, _CRC16_AFTER_ID[can_id]))
    # the leading delimiter, then flags 0x00 (unsigned): an empty first COBS block, code 0x01. One
    # join of two constants allocates once where two concatenations allocate twice
    return _cobs_encode(rest).join(_UNSIGNED_AROUND)


def _encode_signed(can_id: int, data: bytes, signature: bytes) -> bytes:
    if not 0 <= can_id <= MAX_CAN_ID:
        raise ValueError(f"CAN id 0x{can_id:X} is not an 11-bit id")
    if len(data) > MAX_DATA_LENGTH:
        raise ValueError(f"CAN payload of {len(data)} bytes exceeds {MAX_DATA_LENGTH}")
    if len(signature) != SIGNATURE_LENGTH:
        raise ValueError(f"a signature block is {SIGNATURE_LENGTH} bytes, got {len(signature)}")
    body = bytes((FLAG_SIGNED,)) + _U16.pack(can_id) + bytes(data) + bytes(signature)
    return b"\x00" + cobs_encode(body + _U16.pack(crc16_update(body, CRC16_INIT))) + b"\x00"


def decode_frame(encoded: bytes) -> tuple[int, bytes]:
    """(can_id, data) of one COBS-encoded frame without its delimiters; ``FrameError`` otherwise."""
    if len(encoded) > MAX_ENCODED_LENGTH:
        raise FrameError("long", f"{len(encoded)} encoded bytes")
    try:
        body = _cobs_decode(encoded)
    except _cobs.DecodeError as err:
        raise FrameError("cobs", f"{err} ({len(encoded)} bytes)") from None
    n = len(body)
    if n < MIN_FRAME_LENGTH:
        raise FrameError("short", f"{n} bytes")
    if crc16_update(body, CRC16_INIT) != CRC16_RESIDUE[body[-1] ^ body[-2]]:  # its trailer's CRC-16
        raise FrameError("crc", "CRC-16 mismatch")
    can_id = body[1] | body[2] << 8
    if body[0] or can_id > MAX_CAN_ID or n > _MAX_UNSIGNED_LENGTH:
        _refuse_header(body[0], can_id, n)
    return can_id, body[HEADER_LENGTH:-CRC_LENGTH]


def _refuse_header(flags: int, can_id: int, n: int) -> None:
    """The FrameError of a frame with a good CRC and flags set, a too-large id or a too-long body."""
    if flags & FLAGS_RESERVED:
        raise FrameError("flags", f"reserved flag bits set (0x{flags:02X})")
    if can_id > MAX_CAN_ID:
        raise FrameError("can_id", f"0x{can_id:X} is not an 11-bit id")
    if flags & FLAG_SIGNED:
        raise FrameError("signed", "signed frame and no key to verify it")
    raise FrameError("length", f"{n - MIN_FRAME_LENGTH} data bytes")


def decode_signed_frame(encoded: bytes) -> tuple[int, bytes, bytes | None]:
    """(can_id, data, signature block or None) of one COBS-encoded frame, for a receiver holding a
    key: the checks of :func:`decode_frame` in the same order, a signed frame's block returned
    instead of refused (``length`` when its data is not 0..8 bytes); ``FrameError`` otherwise."""
    try:
        can_id, data = decode_frame(encoded)
        return can_id, data, None
    except FrameError as err:
        if err.reason != "signed":  # CRC, flags and id already checked: only the length is left
            raise
    body = cobs_decode(encoded)
    end = len(body) - CRC_LENGTH - SIGNATURE_LENGTH
    if not HEADER_LENGTH <= end <= HEADER_LENGTH + MAX_DATA_LENGTH:
        raise FrameError("length", f"signed frame of {len(body)} bytes: {end - HEADER_LENGTH} data bytes")
    return body[1] | body[2] << 8, body[HEADER_LENGTH:end], body[end : end + SIGNATURE_LENGTH]


#: a frame as :class:`FrameDecoder` returns it: ``(can_id, data)``
PlainFrame = tuple[int, bytes]
#: a frame as a keyed :class:`FrameDecoder` returns it: ``(can_id, data, signature block or None)``
KeyedFrame = tuple[int, bytes, bytes | None]
_Frame = TypeVar("_Frame", PlainFrame, KeyedFrame, PlainFrame | KeyedFrame)


class FrameDecoder(Generic[_Frame]):
    """Incremental receiver: feed it any bytes, get back every intact frame; never raises.

    ``accepted`` counts frames returned, ``rejected`` counts damaged frames by reason. Memory is
    bounded: a run of more than ``MAX_ENCODED_LENGTH`` bytes without a delimiter is counted once as
    ``long`` and skipped up to the next delimiter. ``keyed=True`` (a receiver holding a key):
    frames come as ``(can_id, data, signature or None)`` (:func:`decode_signed_frame`).

    The type says which: ``FrameDecoder()`` is a ``FrameDecoder[PlainFrame]``,
    ``FrameDecoder(keyed=True)`` a ``FrameDecoder[KeyedFrame]``, and with a ``bool`` known only at
    run time a decoder of either.
    """

    @overload
    def __init__(self: FrameDecoder[PlainFrame], keyed: Literal[False] = False) -> None: ...
    @overload
    def __init__(self: FrameDecoder[KeyedFrame], keyed: Literal[True]) -> None: ...
    @overload
    def __init__(self: FrameDecoder[PlainFrame | KeyedFrame], keyed: bool) -> None: ...
    def __init__(self, keyed: bool = False) -> None:
        self._keyed = keyed
        self._decode = decode_signed_frame if keyed else decode_frame
        self._buf = b""
        self._discarding = False
        self.accepted = 0
        self.rejected: collections.Counter[str] = collections.Counter()

    def feed(self, chunk: bytes) -> list[_Frame]:
        buf = self._buf
        if buf:
            buf += chunk
        elif type(chunk) is bytes:
            buf = chunk
        else:
            buf = bytes(chunk)
        parts = buf.split(b"\x00")
        rest = parts.pop()
        if self._discarding and parts:  # the tail of an overlong run
            self._discarding = False
            del parts[0]
        out: list[Any] = []  # (can_id, data), or (can_id, data, signature block or None) when keyed
        if self._keyed:
            decode = self._decode
            for part in parts:
                if part:  # empty between back-to-back delimiters
                    try:
                        out.append(decode(part))
                    except FrameError as err:
                        self.rejected[err.reason] += 1
        else:  # decode_frame, an intact frame's checks inline (no call per frame): a part that
            for part in parts:  # fails one goes through decode_frame for its reason
                if not part:  # empty between back-to-back delimiters
                    continue
                # flags 0, an 11-bit id (its high byte < 8), at most 8 data bytes, the CRC-16
                # (little-endian) of what precedes it: a body that fails any of these goes
                # through decode_frame for its reason
                try:
                    body = _cobs_decode(part)
                except _cobs.DecodeError:
                    body = b""
                if (
                    MIN_FRAME_LENGTH <= len(body) <= _MAX_UNSIGNED_LENGTH
                    and not body[0]
                    and body[2] < 8
                    and crc16_update(body, CRC16_INIT) == CRC16_RESIDUE[body[-1] ^ body[-2]]
                ):
                    out.append((body[1] | body[2] << 8, body[HEADER_LENGTH:-CRC_LENGTH]))
                    continue
                try:
                    out.append(decode_frame(part))  # (an intact unsigned frame never gets here)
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

    def reset(self) -> None:
        """Drop any partial frame (e.g. after reopening the port); counters are kept."""
        self._buf = b""
        self._discarding = False


__all__ = [
    "FLAG_SIGNED",
    "MAX_ENCODED_LENGTH",
    "MAX_FRAME_LENGTH",
    "REJECT_REASONS",
    "SIGNATURE_LENGTH",
    "FrameDecoder",
    "KeyedFrame",
    "PlainFrame",
    "cobs_decode",
    "cobs_encode",
    "decode_frame",
    "decode_signed_frame",
    "encode_frame",
]
