"""The bit layout of a DBC message, as Python source: how to pack and unpack its signals.

The planning and source emitters behind ``protocols.compiled``. A layout is read from the cantools
signals (start bit, length, byte order, signedness) and becomes either

* one ``struct.Struct``, when every signal is a byte-aligned Intel 8/16/32/64-bit integer or lies
  within one byte (cut out of it with a shift and a mask), or
* shifts and masks on the payload read as one integer: little-endian for Intel signals, big-endian
  for Motorola ones (any layout cantools accepts);

plus the expression of the E2E CRC-8 of SPEC.md section 2.1 over the payload after its first byte,
one ``crc.CRC8_TABLE16`` lookup per 16-bit word, the words cut out of the values just packed or
unpacked. :func:`compile_layout` gives the raw pack/unpack of any cantools message; the tests hold
it to cantools' ``encode``/``decode(scaling=False)`` on random layouts of both byte orders.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cantools.database.can.signal import Signal

from protocols.crc import CRC8_TABLE, CRC8_TABLE16, CRC8_XOROUT
from protocols.errors import ProtocolError

_STRUCT_CODES = {8: "b", 16: "h", 32: "i", 64: "q"}
#: The CRC-8 tables as tuples for the compiled code: a tuple subscript by a non-negative int is a
#: specialised instruction, a bytes subscript is not (CPython 3.11+); same entries, same negative
#: indexing (a signed word's two's complement).
_CRC8_TUPLE = tuple(CRC8_TABLE)
_CRC8_TUPLE16 = tuple(CRC8_TABLE16)
_CRC8_TUPLE16_XOROUT = tuple(CRC8_TABLE16.translate(bytes(b ^ CRC8_XOROUT for b in range(256))))
#: The namespace name :func:`unpack_lines` binds when it reads the payload with one ``struct.unpack``
#: (which refuses a payload of another length by itself).
STRUCT_UNPACK = "UNPACK"


@dataclass(frozen=True, slots=True)
class BitField:
    """Where one raw signal value sits in a payload, as the DBC places it."""

    start: int  # DBC start bit: the LSB (Intel), or the MSB in sawtooth numbering (Motorola)
    length: int  # [bit]
    big_endian: bool
    signed: bool

    @classmethod
    def of(cls, signal: Any) -> BitField:
        """The bit field of a cantools signal."""
        if signal.is_float:
            raise ProtocolError(f"{signal.name}: IEEE float signals are not supported")
        return cls(signal.start, signal.length, signal.byte_order == "big_endian", bool(signal.is_signed))

    def int_shift(self, size: int) -> int:
        """Position of the field's LSB in the ``size``-byte payload read as one integer: little-endian
        for Intel fields, big-endian for Motorola fields."""
        if not self.big_endian:
            return self.start
        return 8 * (size - 1 - self.start // 8) + self.start % 8 - self.length + 1

    def fits(self, size: int) -> bool:
        shift = self.int_shift(size)
        return self.length >= 1 and shift >= 0 and shift + self.length <= 8 * size

    def raw_bounds(self) -> tuple[int, int]:
        """The raw values the field can hold."""
        if self.signed:
            return -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        return 0, (1 << self.length) - 1

    def struct_code(self) -> str | None:
        """The ``struct`` code when the field is a byte-aligned Intel 8/16/32/64-bit integer."""
        if self.big_endian or self.start % 8 or self.length not in _STRUCT_CODES:
            return None
        code = _STRUCT_CODES[self.length]
        return code if self.signed else code.upper()

    def in_one_byte(self) -> bool:
        return not self.big_endian and self.start // 8 == (self.start + self.length - 1) // 8


@dataclass(frozen=True)
class _Unit:
    """One item of a struct plan: bytes [first, first + size) as one ``struct`` code."""

    first: int
    code: str
    fields: tuple[int, ...]  # indices of the fields it holds (none: a byte no signal uses)

    @property
    def size(self) -> int:
        return struct.calcsize("<" + self.code)


def _struct_plan(fields: list[BitField], size: int, fill: bool) -> list[_Unit] | None:
    """The units of one ``struct`` format holding every field, by first byte: one unit per
    byte-aligned field, one ``B`` per byte of sub-byte fields; with ``fill``, one ``B`` for each byte
    no signal uses (so every byte is read, e.g. for the CRC). None when a field needs the integer
    plan: a Motorola field, or one that crosses a byte boundary unaligned."""
    units: dict[int, _Unit] = {}
    owner: list[int | None] = [None] * size
    for i, f in sorted(enumerate(fields), key=lambda item: item[1].struct_code() is None):
        code = f.struct_code() or ("B" if f.in_one_byte() else None)
        if code is None:
            return None
        first = f.start // 8
        if (
            code == "B"
            and first in units
            and units[first].code == "B"
            and not fields[units[first].fields[0]].struct_code()
        ):
            units[first] = _Unit(first, "B", units[first].fields + (i,))  # another field of this byte
            continue
        span = range(first, first + struct.calcsize("<" + code))
        if any(owner[b] is not None for b in span):
            return None
        for b in span:
            owner[b] = first
        units[first] = _Unit(first, code, (i,))
    if fill:
        for b in range(size):
            if owner[b] is None:
                units[b] = _Unit(b, "B", ())
    return [units[b] for b in sorted(units)]


def _struct_format(units: list[_Unit], size: int) -> str:
    fmt, b = "<", 0
    for u in units:
        fmt += "x" * (u.first - b) + u.code
        b = u.first + u.size
    return fmt + "x" * (size - b)


def _sign_extend(expr: str, f: BitField) -> str:
    half = 1 << (f.length - 1)
    return f"(({expr}) ^ {half}) - {half}" if f.signed else expr


def _bits(var: str, shift: int, length: int, top: bool = False) -> str:
    """Bits [shift, shift + length) of ``var``; ``top`` when they are its highest (no mask needed)."""
    v = f"({var} >> {shift})" if shift else var
    return v if top else f"{v} & {(1 << length) - 1}"


def _wrap(expr: str) -> str:
    """``expr`` in parentheses unless it is a name, a number or one parenthesised group already."""
    if " " not in expr:
        return expr
    depth = 0
    for k, ch in enumerate(expr):
        depth += (ch == "(") - (ch == ")")
        if depth == 0:
            return expr if k == len(expr) - 1 else f"({expr})"
    return f"({expr})"


def _crc_expr(byte_range: Callable[[int, int], str], size: int, register: int, ns: dict[str, Any]) -> str:
    """The CRC-8/AUTOSAR of payload bytes 1..size-1 continued from ``register`` (SPEC.md 2.1), one
    ``CRC8_TABLE16`` lookup per 16-bit word; ``byte_range(a, n)`` is the source expression of the
    little-endian integer in bytes [a, a + n), or of that integer less 2^(8n) (a signed field's top
    bytes): a table of 2^(8n) entries indexed by ``register ^ word`` gives the same entry for both.

    Two constants are folded into tables, one integer operation each less per frame: a first
    single-byte lookup from the fixed ``register`` reads ``T8R`` (``T8R[b] == T8[register ^ b]``),
    and the last lookup reads its table with the final XOR applied (``T16X``, or ``T8R`` itself
    when it is the only lookup)."""
    if size <= 1:
        return str(register ^ CRC8_XOROUT)
    words: list[tuple[int, str]] = []  # (width in bytes, word)
    a = 1
    if (size - 1) % 2:
        words.append((1, byte_range(1, 1)))
        a = 2
    words += [(2, byte_range(b, 2)) for b in range(a, size, 2)]
    expr = str(register)
    for k, (width, word) in enumerate(words):
        xorout = CRC8_XOROUT if k == len(words) - 1 else 0
        if width == 1:  # only ever the first
            ns["T8R"] = tuple(_CRC8_TUPLE[register ^ b] ^ xorout for b in range(256))
            expr = f"T8R[{word}]"
        elif xorout:
            ns["T16X"] = _CRC8_TUPLE16_XOROUT
            expr = f"T16X[{expr} ^ {word}]"
        else:
            ns["T16"] = _CRC8_TUPLE16
            expr = f"T16[{expr} ^ {word}]"
    return expr


def _units_range(
    units: list[_Unit], values: dict[int, str], signed: dict[int, bool]
) -> Callable[[int, int], str]:
    """``byte_range`` for a struct plan: bytes cut out of the units' values (``values[first]``)."""

    def byte_range(a: int, n: int) -> str:
        parts = []
        for u in units:
            lo, hi = max(a, u.first), min(a + n, u.first + u.size)
            if lo >= hi:
                continue
            # the unit's highest bytes need no mask; a signed unit's may stay negative where they are
            # also the word's highest: the CRC tables index a negative word by its two's complement
            top = hi == u.first + u.size and (not signed[u.first] or hi == a + n)
            part = _wrap(_bits(values[u.first], 8 * (lo - u.first), 8 * (hi - lo), top))
            parts.append(f"{part} << {8 * (lo - a)}" if lo > a else part)
        return "0" if not parts else parts[0] if len(parts) == 1 else f"({' | '.join(parts)})"

    return byte_range


def _int_range(size: int) -> Callable[[int, int], str]:
    """``byte_range`` for the integer plan: bytes cut out of ``x``, the payload as one integer."""
    return lambda a, n: _wrap(_bits("x", 8 * a, 8 * n, a + n == size))


def unpack_lines(
    fields: list[BitField], size: int, out: list[str], ns: dict[str, Any], crc_register: int | None = None
) -> tuple[list[str], str | None]:
    """Source lines that assign ``out[i]`` the raw value of ``fields[i]`` read from ``data``; with
    ``crc_register``, also the expression of the E2E CRC-8 of the bytes read (byte 0 excluded)."""
    units = _struct_plan(fields, size, fill=crc_register is not None)
    if units == []:
        return [], None
    if units is not None:
        ns[STRUCT_UNPACK] = struct.Struct(_struct_format(units, size)).unpack
        var = {
            u.first: out[u.fields[0]] if fields[u.fields[0]].struct_code() else f"u{u.first}"
            for u in units
            if u.fields
        }
        var.update({u.first: f"u{u.first}" for u in units if not u.fields})
        lines = [f"{', '.join(var[u.first] for u in units)}, = {STRUCT_UNPACK}(data)"]
        for u in units:
            for i in u.fields:
                if not fields[i].struct_code():
                    f = fields[i]
                    top = f.start % 8 + f.length == 8 and not f.signed
                    lines.append(
                        f"{out[i]} = {_sign_extend(_bits(var[u.first], f.start % 8, f.length, top), f)}"
                    )
        signed = {u.first: u.code.islower() for u in units}
        crc = (
            None
            if crc_register is None
            else _crc_expr(_units_range(units, var, signed), size, crc_register, ns)
        )
        return lines, crc
    lines = ["x = int.from_bytes(data, 'little')"]
    if any(f.big_endian for f in fields):
        lines.append("y = int.from_bytes(data, 'big')")
    for f, v in zip(fields, out):
        bits = _bits(
            "y" if f.big_endian else "x",
            f.int_shift(size),
            f.length,
            f.int_shift(size) + f.length == 8 * size,
        )
        lines.append(f"{v} = {_sign_extend(bits, f)}")
    return lines, None if crc_register is None else _crc_expr(_int_range(size), size, crc_register, ns)


def pack_lines(
    fields: list[BitField], size: int, raw: list[str], ns: dict[str, Any], crc_register: int | None = None
) -> tuple[list[str], str]:
    """Source lines and the expression of the ``size``-byte payload holding the raw values ``raw``
    (each within its field's :meth:`BitField.raw_bounds`). With ``crc_register``, byte 0 (no field
    may use it) is the E2E CRC-8 of the bytes after it."""

    def term(f: BitField, v: str, shift: int) -> str:
        v = f"({v} & {(1 << f.length) - 1})" if f.signed else v
        return f"{v} << {shift}" if shift else v

    units = _struct_plan(fields, size, fill=False)
    if units is not None:
        fmt = _struct_format(units, size)
        if crc_register is not None:  # byte 0, which no field uses, carries the CRC
            fmt = "<B" + fmt.removeprefix("<x")
        ns["PACK"] = struct.Struct(fmt).pack
        lines, values = [], {}
        for u in units:
            if fields[u.fields[0]].struct_code():
                values[u.first] = raw[u.fields[0]]
            else:
                expr = " | ".join(term(fields[i], raw[i], fields[i].start % 8) for i in u.fields)
                values[u.first] = raw[u.fields[0]] if expr == raw[u.fields[0]] else f"u{u.first}"
                if values[u.first] != expr:
                    lines.append(f"u{u.first} = {expr}")
        args = [values[u.first] for u in units]
        if crc_register is not None:
            signed = {u.first: u.code.islower() for u in units}
            args.insert(0, _crc_expr(_units_range(units, values, signed), size, crc_register, ns))
        return lines, f"PACK({', '.join(args)})"
    le = [term(f, v, f.int_shift(size)) for f, v in zip(fields, raw) if not f.big_endian]
    be = [term(f, v, f.int_shift(size)) for f, v in zip(fields, raw) if f.big_endian]
    x = " | ".join(le) or "0"
    if be:
        x = f"{x} | int.from_bytes(({' | '.join(be)}).to_bytes({size}, 'big'), 'little')"
    if crc_register is None:
        return [], f"({x}).to_bytes({size}, 'little')"
    return [
        f"x = {x}"
    ], f"(x | {_crc_expr(_int_range(size), size, crc_register, ns)}).to_bytes({size}, 'little')"


def exec_source(source: str, ns: dict[str, Any], filename: str) -> dict[str, Any]:
    exec(compile(source, filename, "exec"), ns)
    return ns


def check_fits(name: str, signals: Sequence[Signal], fields: list[BitField], size: int) -> None:
    for s, f in zip(signals, fields):
        if not f.fits(size):
            raise ProtocolError(f"{name}.{s.name}: bits outside the {size}-byte payload")


@dataclass(frozen=True)
class CompiledLayout:
    """Raw pack and unpack of one cantools message: ``pack(*raw) -> bytes``, ``unpack(bytes) -> tuple``,
    the raw values in the order of ``names``."""

    names: tuple[str, ...]
    pack: Callable[..., bytes]
    unpack: Callable[[bytes], tuple[int, ...]]
    source: str


def compile_layout(message: Any) -> CompiledLayout:
    """The raw codec of a cantools message: what its ``encode(scaling=False)`` and
    ``decode(scaling=False)`` do, on every signal, for raw values within each signal's bit width."""
    signals = list(message.signals)
    fields = [BitField.of(s) for s in signals]
    check_fits(message.name, signals, fields, message.length)
    raw = [f"r{i}" for i in range(len(fields))]
    ns: dict[str, Any] = {}
    unpack, _ = unpack_lines(fields, message.length, raw, ns)
    pack, payload = (
        pack_lines(fields, message.length, raw, ns) if fields else ([], repr(bytes(message.length)))
    )
    source = (
        "\n".join(
            [
                f"def pack({', '.join(raw)}):",
                *("    " + line for line in pack),
                f"    return {payload}",
                "def unpack(data):",
                *("    " + line for line in unpack),
                f"    return ({', '.join(raw)}{',' if len(raw) == 1 else ''})",
            ]
        )
        + "\n"
    )
    ns = exec_source(source, ns, f"<layout {message.name}>")
    return CompiledLayout(tuple(s.name for s in signals), ns["pack"], ns["unpack"], source)
