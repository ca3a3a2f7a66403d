"""The two CRCs of the wire protocol (both specified in SPEC.md, both mirrored in c/orchard_framing.c).

* ``crc8_autosar``: the end-to-end CRC-8 in byte 0 of every CAN payload. CRC-8/AUTOSAR, AUTOSAR's
  ``Crc_CalculateCRC8H2F`` (E2E profile 2): polynomial 0x2F, initial value 0xFF, no reflection, final
  XOR 0xFF; check value over ASCII "123456789" is 0xDF. Hamming distance 4 up to 119 data bits, so
  every error of up to 3 bits in our longest CRC input (72 bits) is caught; SAE J1850's 0x1D has
  Hamming distance 3 only at these lengths. Computed by ``fastcrc`` (C, ``fastcrc.crc8.autosar``);
  the 256-entry table below is what the compiled codec unrolls, checked against the bitwise
  definition.
* ``crc16_ccitt``: the serial frame CRC. CRC-16/CCITT-FALSE (CRC-16/IBM-3740): polynomial 0x1021,
  initial value 0xFFFF, no reflection, no final XOR; check value 0x29B1. Computed by the standard
  library's C implementation ``binascii.crc_hqx``. Hamming distance 4 up to 32751 bits.

>>> hex(crc8_autosar(b"123456789")), hex(crc16_ccitt(b"123456789"))
('0xdf', '0x29b1')
"""

from __future__ import annotations

import binascii
from collections.abc import Callable

import fastcrc

CRC8_POLY = 0x2F
CRC8_INIT = 0xFF
CRC8_XOROUT = 0xFF
CRC16_POLY = 0x1021
CRC16_INIT = 0xFFFF


def _crc8_table(poly: int) -> bytes:
    table = bytearray(256)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return bytes(table)


_CRC8_TABLE = _crc8_table(CRC8_POLY)

#: ``CRC8_TABLE[c ^ b]`` is the CRC-8/AUTOSAR register after byte ``b`` from register ``c``.
CRC8_TABLE: bytes = _CRC8_TABLE


def _crc8_table16(table: bytes) -> bytes:
    """Two bytes per lookup: entry ``b0 | b1 << 8`` is ``table[table[b0] ^ b1]``.

    So ``CRC8_TABLE16[c ^ (b0 | b1 << 8)]`` advances the register over bytes b0, b1 at once (the
    register is 8 bits wide: it only meets b0). 64 KiB, built with ``bytes.translate`` in ~2 ms.
    """
    return b"".join(table.translate(bytes(i ^ b1 for i in range(256))).translate(table) for b1 in range(256))


#: ``CRC8_TABLE16[c ^ w]``, ``w`` a little-endian 16-bit word: the register after both bytes of ``w``.
#: With exactly 2^16 entries, a signed word (-2^15 <= w < 0) indexes the entry of its two's complement
#: (``w + 2^16``), as ``CRC8_TABLE[c ^ b]`` does for a signed byte: no mask is needed.
CRC8_TABLE16: bytes = _crc8_table16(_CRC8_TABLE)


_crc8_autosar = fastcrc.crc8.autosar


def crc8_autosar(data: bytes | bytearray | memoryview, init: int = CRC8_INIT) -> int:
    """CRC-8/AUTOSAR of ``data`` (poly 0x2F, init 0xFF, xorout 0xFF).

    ``init`` continues a CRC: ``crc8_autosar(b, crc8_autosar(a) ^ CRC8_XOROUT) == crc8_autosar(a + b)``.
    """
    return _crc8_autosar(data, initial=init ^ CRC8_XOROUT)  # fastcrc's initial is a finished CRC


def crc16_ccitt(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF, no reflection, no xorout)."""
    return binascii.crc_hqx(data, CRC16_INIT)


#: ``crc16_update(data, register)``: CRC-16/CCITT-FALSE continued from ``register``;
#: ``crc16_update(data, CRC16_INIT) == crc16_ccitt(data)``. The C function itself, for the framing's
#: per-frame path, where a Python call around it costs more than the CRC.
crc16_update: Callable[[bytes | bytearray | memoryview, int], int] = binascii.crc_hqx


def _crc16_residues() -> tuple[int, ...]:
    """Entry ``x``: the CRC-16 register after a message followed by its own CRC ``c`` as two
    little-endian bytes, for any ``c`` with ``(c & 0xFF) ^ (c >> 8) == x``.

    Feeding 16 bits ``s`` (first byte high) into register ``r`` leaves ``M(r ^ s)``, with ``M``
    multiplication by x^16 modulo the generator: linear and invertible (the generator's constant term
    is 1). The CRC stored little-endian is fed as ``s = byteswap(stored)``, so the register over the
    whole frame is ``M(c ^ byteswap(stored))``, where ``c`` is the CRC of the bytes before it. That
    equals ``M(stored ^ byteswap(stored))`` exactly when ``c == stored`` (``M`` invertible), and
    ``stored ^ byteswap(stored)`` depends only on ``x = lo ^ hi`` (both its bytes are ``x``).
    """
    return tuple(binascii.crc_hqx(bytes((x, 0)), x) for x in range(256))


#: ``CRC16_RESIDUE[body[-1] ^ body[-2]] == crc16_update(body, CRC16_INIT)`` exactly when the last two
#: bytes of ``body`` are the CRC-16 of the bytes before them, little-endian (the serial frame's
#: trailer, SPEC.md 4): the check is one CRC over the frame as received, no slice, no unpack. Not a
#: constant residue, as with a CRC stored big-endian, but one of 256 (``_crc16_residues``).
CRC16_RESIDUE: tuple[int, ...] = _crc16_residues()


def crc8_autosar_bitwise(data: bytes) -> int:
    """CRC-8/AUTOSAR bit by bit, as the definition reads: the reference the table is checked against."""
    c = CRC8_INIT
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ CRC8_POLY) & 0xFF if c & 0x80 else (c << 1) & 0xFF
    return c ^ CRC8_XOROUT


def crc16_ccitt_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE bit by bit: the reference ``binascii.crc_hqx`` is checked against."""
    c = CRC16_INIT
    for b in data:
        c ^= b << 8
        for _ in range(8):
            c = ((c << 1) ^ CRC16_POLY) & 0xFFFF if c & 0x8000 else (c << 1) & 0xFFFF
    return c


def detects_all_3_bit_errors(crc: Callable[[bytes], int], data_length: int, width: int) -> bool:
    """True when ``crc`` over ``data_length`` bytes (codeword: data plus a ``width``-bit CRC) detects
    every error of 1, 2 or 3 bits, i.e. its Hamming distance is at least 4 (the claims of SPEC.md).

    CRCs are affine, so an error is missed exactly when the syndromes of its flipped bits XOR to 0.
    """
    zero = bytes(data_length)
    c0 = crc(zero)
    syndromes = []
    for bit in range(data_length * 8):
        e = bytearray(zero)
        e[bit // 8] ^= 1 << (bit % 8)
        syndromes.append(crc(bytes(e)) ^ c0)
    syndromes += [1 << i for i in range(width)]  # errors in the CRC field itself
    index = {s: i for i, s in enumerate(syndromes)}
    if 0 in index or len(index) < len(syndromes):  # a 1- or 2-bit error is missed
        return False
    for i, si in enumerate(syndromes):
        for j in range(i + 1, len(syndromes)):
            k = index.get(si ^ syndromes[j])
            if k is not None and k != i and k != j:
                return False
    return True


__all__ = [
    "CRC8_INIT",
    "CRC8_POLY",
    "CRC8_TABLE",
    "CRC8_TABLE16",
    "CRC8_XOROUT",
    "CRC16_INIT",
    "CRC16_POLY",
    "CRC16_RESIDUE",
    "crc8_autosar",
    "crc8_autosar_bitwise",
    "crc16_ccitt",
    "crc16_ccitt_bitwise",
    "crc16_update",
    "detects_all_3_bit_errors",
]
