"""The two CRCs of the wire protocol (both specified in SPEC.md, both mirrored in c/orchard_framing.c).

* ``crc8_j1850``: the end-to-end CRC-8 in byte 0 of every CAN payload. CRC-8/SAE-J1850 as AUTOSAR's
  ``Crc_CalculateCRC8``: polynomial 0x1D, initial value 0xFF, no reflection, final XOR 0xFF;
  check value over ASCII "123456789" is 0x4B. Hamming distance 4 for payloads up to 119 bits.
* ``crc16_ccitt``: the serial frame CRC. CRC-16/CCITT-FALSE (CRC-16/IBM-3740): polynomial 0x1021,
  initial value 0xFFFF, no reflection, no final XOR; check value 0x29B1. Computed by the standard
  library's C implementation ``binascii.crc_hqx``. Hamming distance 4 up to 32751 bits.

>>> hex(crc8_j1850(b"123456789")), hex(crc16_ccitt(b"123456789"))
('0x4b', '0x29b1')
"""

from __future__ import annotations

import binascii

CRC8_POLY = 0x1D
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


def crc8_j1850(data: bytes | bytearray | memoryview, init: int = CRC8_INIT) -> int:
    """CRC-8/SAE-J1850 of ``data`` (poly 0x1D, init 0xFF, xorout 0xFF).

    ``init`` continues a CRC: ``crc8_j1850(b, crc8_j1850(a) ^ CRC8_XOROUT) == crc8_j1850(a + b)``.
    """
    table = _CRC8_TABLE
    c = init
    for b in data:
        c = table[c ^ b]
    return c ^ CRC8_XOROUT


def crc16_ccitt(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF, no reflection, no xorout)."""
    return binascii.crc_hqx(data, CRC16_INIT)


def crc8_j1850_bitwise(data: bytes) -> int:
    """CRC-8/SAE-J1850 bit by bit, as the definition reads: the reference the table is checked against."""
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


__all__ = ["crc8_j1850_bitwise", "crc16_ccitt_bitwise", "crc8_j1850", "crc16_ccitt", "CRC8_POLY", "CRC8_INIT", "CRC8_XOROUT", "CRC16_POLY", "CRC16_INIT"]
