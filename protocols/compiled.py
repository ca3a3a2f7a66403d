"""The wire codec compiled from the DBC: one straight-line encode and one decode function per message.

``protocols.codec`` hands each message of ``orchard.dbc`` to :func:`compile_message`, which reads
the signals' bit positions (start bit, length, byte order, signedness) from the cantools message and
the field mappings (scale, offset, limits) from the codec's ``MessageSpec``, and writes Python
source for that message alone:

* the payload packed and unpacked by one ``struct.Struct`` when every signal is a byte-aligned
  Intel 8/16/32/64-bit integer or lies within one byte (the 4-bit E2E counter is cut out of its
  byte with a shift and a mask); otherwise by shifts and masks on the payload read as one integer
  (little-endian for Intel signals, big-endian for Motorola ones);
* the E2E CRC-8 of SPEC.md section 2.1 unrolled over 16-bit words (``crc.CRC8_TABLE16``), from the
  register after the two id bytes, the words taken from the values just packed or unpacked;
* the saturation, rounding and range checks of SPEC.md section 3 with the DBC's numbers as literals.

The source is compiled with ``exec``, as ``dataclasses`` and ``collections.namedtuple`` build their
methods, and kept on the result (``CompiledMessage.source``; ``python3 -m protocols.compiled``
prints it). Nothing here knows a message: every layout comes from the DBC. Everything off the fast
path (a value to saturate, NaN, a numpy scalar, a wrong type) is handed to the reference
``FieldSpec.to_raw``, so saturation and encode errors have one implementation. The cantools path
(``codec.reference_encode``/``reference_decode``) is the reference the tests hold this one to, bit
for bit.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import sys
import types
from dataclasses import dataclass
from typing import Any, Callable

from protocols.crc import CRC8_TABLE, CRC8_TABLE16, CRC8_XOROUT
from protocols.errors import FrameError, ProtocolError

_STRUCT_CODES = {8: "b", 16: "h", 32: "i", 64: "q"}
#: Enum fields with at most this many raw values decode by a tuple lookup instead of an enum call.
ENUM_TABLE_LIMIT = 4096


@dataclass(frozen=True, slots=True)
class BitField:
    """Where one raw signal value sits in a payload, as the DBC places it."""

    start: int          # DBC start bit: the LSB (Intel), or the MSB in sawtooth numbering (Motorola)
    length: int         # [bit]
    big_endian: bool
    signed: bool

    @classmethod
    def of(cls, signal: Any) -> "BitField":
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
    fields: tuple[int, ...]     # indices of the fields it holds (none: a byte no signal uses)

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
        if code == "B" and first in units and units[first].code == "B" and not fields[units[first].fields[0]].struct_code():
            units[first] = _Unit(first, "B", units[first].fields + (i,))     # another field of this byte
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
    return f"({expr})" if " " in expr and not (expr.startswith("(") and expr.endswith(")")) else expr


def _crc_expr(byte_range: Callable[[int, int], str], size: int, register: int) -> str:
    """The CRC-8/AUTOSAR of payload bytes 1..size-1 continued from ``register`` (SPEC.md 2.1), one
    ``CRC8_TABLE16`` lookup per 16-bit word; ``byte_range(a, n)`` is the source expression of the
    little-endian integer in bytes [a, a + n), or of that integer less 2^(8n) (a signed field's top
    bytes): a table of 2^(8n) entries indexed by ``register ^ word`` gives the same entry for both."""
    expr, a = str(register), 1
    if (size - 1) % 2:
        expr, a = f"T8[{expr} ^ {byte_range(1, 1)}]", 2
    for b in range(a, size, 2):
        expr = f"T16[{expr} ^ {byte_range(b, 2)}]"
    return f"{expr} ^ {CRC8_XOROUT}"


def _units_range(units: list[_Unit], values: dict[int, str], signed: dict[int, bool]) -> Callable[[int, int], str]:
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


def unpack_lines(fields: list[BitField], size: int, out: list[str], ns: dict[str, Any],
                 crc_register: int | None = None) -> tuple[list[str], str | None]:
    """Source lines that assign ``out[i]`` the raw value of ``fields[i]`` read from ``data``; with
    ``crc_register``, also the expression of the E2E CRC-8 of the bytes read (byte 0 excluded)."""
    units = _struct_plan(fields, size, fill=crc_register is not None)
    if units == []:
        return [], None
    if units is not None:
        ns["UNPACK"] = struct.Struct(_struct_format(units, size)).unpack
        var = {u.first: out[u.fields[0]] if fields[u.fields[0]].struct_code() else f"u{u.first}"
               for u in units if u.fields}
        var.update({u.first: f"u{u.first}" for u in units if not u.fields})
        lines = [f"{', '.join(var[u.first] for u in units)}, = UNPACK(data)"]
        for u in units:
            for i in u.fields:
                if not fields[i].struct_code():
                    f = fields[i]
                    top = f.start % 8 + f.length == 8 and not f.signed
                    lines.append(f"{out[i]} = {_sign_extend(_bits(var[u.first], f.start % 8, f.length, top), f)}")
        signed = {u.first: u.code.islower() for u in units}
        crc = None if crc_register is None else _crc_expr(_units_range(units, var, signed), size, crc_register)
        return lines, crc
    lines = ["x = int.from_bytes(data, 'little')"]
    if any(f.big_endian for f in fields):
        lines.append("y = int.from_bytes(data, 'big')")
    for f, v in zip(fields, out):
        bits = _bits("y" if f.big_endian else "x", f.int_shift(size), f.length, f.int_shift(size) + f.length == 8 * size)
        lines.append(f"{v} = {_sign_extend(bits, f)}")
    return lines, None if crc_register is None else _crc_expr(_int_range(size), size, crc_register)


def pack_lines(fields: list[BitField], size: int, raw: list[str], ns: dict[str, Any],
               crc_register: int | None = None) -> tuple[list[str], str]:
    """Source lines and the expression of the ``size``-byte payload holding the raw values ``raw``
    (each within its field's :meth:`BitField.raw_bounds`). With ``crc_register``, byte 0 (no field
    may use it) is the E2E CRC-8 of the bytes after it."""

    def term(f: BitField, v: str, shift: int) -> str:
        v = f"({v} & {(1 << f.length) - 1})" if f.signed else v
        return f"{v} << {shift}" if shift else v

    units = _struct_plan(fields, size, fill=False)
    if units is not None:
        fmt = _struct_format(units, size)
        if crc_register is not None:        # byte 0, which no field uses, carries the CRC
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
            args.insert(0, _crc_expr(_units_range(units, values, signed), size, crc_register))
        return lines, f"PACK({', '.join(args)})"
    le = [term(f, v, f.int_shift(size)) for f, v in zip(fields, raw) if not f.big_endian]
    be = [term(f, v, f.int_shift(size)) for f, v in zip(fields, raw) if f.big_endian]
    x = " | ".join(le) or "0"
    if be:
        x = f"{x} | int.from_bytes(({' | '.join(be)}).to_bytes({size}, 'big'), 'little')"
    if crc_register is None:
        return [], f"({x}).to_bytes({size}, 'little')"
    return [f"x = {x}"], f"(x | {_crc_expr(_int_range(size), size, crc_register)}).to_bytes({size}, 'little')"


def _exec(source: str, ns: dict[str, Any], filename: str) -> dict[str, Any]:
    exec(compile(source, filename, "exec"), ns)     # noqa: S102 - source generated from the DBC above
    return ns


def _check_fits(name: str, signals: list, fields: list[BitField], size: int) -> None:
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
    _check_fits(message.name, signals, fields, message.length)
    raw = [f"r{i}" for i in range(len(fields))]
    ns: dict[str, Any] = {}
    unpack, _ = unpack_lines(fields, message.length, raw, ns)
    pack, payload = pack_lines(fields, message.length, raw, ns) if fields else ([], repr(bytes(message.length)))
    source = "\n".join([f"def pack({', '.join(raw)}):", *("    " + line for line in pack), f"    return {payload}",
                        "def unpack(data):", *("    " + line for line in unpack),
                        f"    return ({', '.join(raw)}{',' if len(raw) == 1 else ''})"]) + "\n"
    ns = _exec(source, ns, f"<layout {message.name}>")
    return CompiledLayout(tuple(s.name for s in signals), ns["pack"], ns["unpack"], source)


@dataclass(frozen=True)
class CompiledMessage:
    """The compiled codec of one message: ``encode(message, counter) -> (can_id, data)`` and
    ``decode(data) -> (message, counter)``, the contract of ``Codec.encode``/``Codec.decode``."""

    name: str
    encode: Callable[[Any, int], tuple[int, bytes]]
    decode: Callable[[bytes], tuple[Any, int]]
    source: str


def _encode_field(i: int, f: Any, msg: str, ns: dict[str, Any]) -> list[str]:
    """Lines that set ``r{i}`` to the raw value of field ``f`` of message ``m`` (SPEC.md 3)."""
    ns[f"TO_RAW_{i}"] = f.to_raw
    fallback = ["else:", f"    r{i} = TO_RAW_{i}(v, {msg!r})"]
    if f.kind is float:
        q = f"v / {f.scale!r}" if f.offset == 0.0 else f"(v - {f.offset!r}) / {f.scale!r}"
        if not f.scale > 0:
            return [f"v = m.{f.name}",
                    f"if type(v) is float and {f.minimum!r} <= v <= {f.maximum!r}:",
                    f"    q = {q}",
                    f"    r{i} = int(q + 0.5) if q >= 0 else -int(0.5 - q)", *fallback]
        # scale > 0: q >= 0 exactly when v >= offset (IEEE subtraction keeps the sign), so the
        # rounding's branch is the range's half: [offset, maximum] up, [minimum, offset) down. Both
        # floor a non-negative float, which is int() of it (math.floor is the cheaper call)
        ns["FLOOR"] = math.floor
        lines = [f"v = m.{f.name}", "if type(v) is float:"]
        branch = "if"
        if f.offset <= f.maximum:
            lines += [f"    if {max(f.minimum, f.offset)!r} <= v <= {f.maximum!r}:", f"        r{i} = FLOOR({q} + 0.5)"]
            branch = "elif"
        if f.minimum < f.offset:
            lines += [f"    {branch} {f.minimum!r} <= v < {min(f.maximum, f.offset)!r}:", f"        r{i} = -FLOOR(0.5 - {q})"]
        return lines + ["    else:", f"        r{i} = TO_RAW_{i}(v, {msg!r})", *fallback]
    if f.kind is int:
        return [f"v = m.{f.name}", f"if type(v) is int and {f.raw_min} <= v <= {f.raw_max}:", f"    r{i} = v",
                *fallback]
    ns[f"KIND_{i}"] = f.kind
    return [f"v = m.{f.name}", f"if (type(v) is KIND_{i} or type(v) is int) and {f.raw_min} <= v <= {f.raw_max}:",
            f"    r{i} = int(v)", *fallback]


def _decode_field(i: int, f: Any, bits: BitField, msg: str, ns: dict[str, Any]) -> tuple[list[str], str]:
    """Range-check lines for raw ``r{i}`` (SPEC.md 3) and the expression of the field's value."""
    lines = []
    if (f.raw_min, f.raw_max) != bits.raw_bounds():
        detail = (f"{msg}.{f.name}: raw ", f" outside [{f.raw_min}, {f.raw_max}]")
        lines = [f"if not {f.raw_min} <= r{i} <= {f.raw_max}:",
                 f"    raise FrameError('range', {detail[0]!r} + str(r{i}) + {detail[1]!r})"]
    if f.kind is float:
        value = f"r{i} * {f.scale!r}"
        if f.offset != 0.0 or not f.scale > 0:     # + 0.0 turns -0.0 into 0.0: keep it where it can matter
            value += f" + {f.offset!r}"
    elif f.kind is int:
        value = f"r{i}"
    elif f.raw_max - f.raw_min < ENUM_TABLE_LIMIT:
        ns[f"MEMBERS_{i}"] = tuple(f.kind(v) for v in range(f.raw_min, f.raw_max + 1))
        value = f"MEMBERS_{i}[r{i}]" if f.raw_min == 0 else f"MEMBERS_{i}[r{i} - {f.raw_min}]"
    else:
        ns[f"KIND_{i}"] = f.kind
        value = f"KIND_{i}(r{i})"
    return lines, value


def slot_setters(cls: type) -> list[Callable[[Any, Any], None]] | None:
    """The slot setters of a slots dataclass whose ``__init__`` only stores its fields in order (no
    ``__post_init__``, every field an ``__init__`` argument), else None.

    Storing through them what ``cls(*values)`` would store builds the same object without the frozen
    ``__init__``'s ``object.__setattr__`` calls: about half the cost of a decoded message.
    """
    if not dataclasses.is_dataclass(cls) or hasattr(cls, "__post_init__"):
        return None
    fields = dataclasses.fields(cls)
    names = tuple(f.name for f in fields)
    if cls.__dict__.get("__slots__") != names or not all(f.init for f in fields):
        return None
    slots = [cls.__dict__[n] for n in names]
    if not all(type(s) is types.MemberDescriptorType for s in slots):
        return None
    return [s.__set__ for s in slots]


def _length_checked(data: Any, size: int, name: str) -> bytes:
    """``data`` as bytes (as ``bytes(data)`` makes them), or ``FrameError("length")`` unless ``size`` long."""
    if type(data) is not bytes:
        data = bytes(data)
    if len(data) != size:
        raise FrameError("length", f"{name} is {size} bytes, got {len(data)}")
    return data


def compile_message(spec: Any, counter_modulo: int) -> CompiledMessage:
    """The compiled encode and decode of one ``codec.MessageSpec``: its cantools message gives the bit
    positions, its ``FieldSpec`` the scaling and limits. Signal ``crc`` must be byte 0, ``counter`` a
    field holding ``counter_modulo`` values."""
    signals = {s.name: s for s in spec.dbc.signals}
    names = ["counter"] + [f.name for f in spec.fields]
    fields = [BitField.of(signals[n]) for n in names]
    crc = BitField.of(signals["crc"])
    if (crc.start, crc.length, crc.big_endian) != (0, 8, False):
        raise ProtocolError(f"{spec.name}: the E2E CRC must be byte 0")
    _check_fits(spec.name, [signals[n] for n in names], fields, spec.length)
    if fields[0].raw_bounds()[1] + 1 < counter_modulo:
        raise ProtocolError(f"{spec.name}: counter too narrow for {counter_modulo} values")
    for f, bits in zip(spec.fields, fields[1:]):
        lo, hi = bits.raw_bounds()
        if not lo <= f.raw_min <= f.raw_max <= hi:
            raise ProtocolError(f"{spec.name}.{f.name}: range [{f.raw_min}, {f.raw_max}] does not fit "
                                f"{'a signed' if bits.signed else 'an unsigned'} {bits.length}-bit signal")
    size, msg = spec.length, spec.name
    raw = [f"r{i}" for i in range(len(fields))]        # r0 is the counter, r1.. the message fields
    enc_ns: dict[str, Any] = {"T8": CRC8_TABLE, "T16": CRC8_TABLE16}
    enc = ["def encode(m, counter):",
           f"    r0 = (counter if type(counter) is int else int(counter)) % {counter_modulo}"]
    for i, f in enumerate(spec.fields, 1):
        enc += ["    " + line for line in _encode_field(i, f, msg, enc_ns)]
    lines, payload = pack_lines(fields, size, raw, enc_ns, crc_register=spec.crc_init)
    enc += ["    " + line for line in lines] + [f"    return {spec.frame_id}, {payload}"]

    dec_ns: dict[str, Any] = {"T8": CRC8_TABLE, "T16": CRC8_TABLE16, "FrameError": FrameError, "CLS": spec.cls}
    dec = ["def decode(data):"]
    lines, crc_expr = unpack_lines([crc] + fields, size, ["e2e"] + raw, dec_ns, crc_register=spec.crc_init)
    if "UNPACK" in dec_ns:      # struct.unpack refuses any other length or type: check only then
        dec_ns.update(StructError=struct.error, CHECKED=_length_checked)
        dec += ["    try:", "        " + lines[0], "    except (StructError, TypeError):",
                f"        return decode(CHECKED(data, {size}, {msg!r}))", *("    " + line for line in lines[1:])]
    else:
        dec_ns["CHECKED"] = _length_checked
        dec += [f"    data = CHECKED(data, {size}, {msg!r})", *("    " + line for line in lines)]
    dec += [f"    if {crc_expr} != e2e:", f"        raise FrameError('e2e_crc', {f'{msg}: E2E CRC-8 mismatch'!r})"]
    values = []
    for i, (f, bits) in enumerate(zip(spec.fields, fields[1:]), 1):
        lines, value = _decode_field(i, f, bits, msg, dec_ns)
        dec += ["    " + line for line in lines]
        values.append(value)
    setters = slot_setters(spec.cls)
    if setters is None:
        dec.append(f"    return CLS({', '.join(values)}), r0")
    else:
        dec_ns["NEW"] = object.__new__
        dec_ns.update({f"SET_{i}": s for i, s in enumerate(setters)})
        dec += ["    m = NEW(CLS)", *(f"    SET_{i}(m, {v})" for i, v in enumerate(values)), "    return m, r0"]
    enc_ns = _exec("\n".join(enc) + "\n", enc_ns, f"<compiled {msg} encode>")
    dec_ns = _exec("\n".join(dec) + "\n", dec_ns, f"<compiled {msg} decode>")
    return CompiledMessage(msg, enc_ns["encode"], dec_ns["decode"], "\n".join(enc + dec) + "\n")


def main() -> None:
    """Print the generated source of every message of this build's DBC."""
    from protocols.codec import CODEC
    for spec in sorted(CODEC.by_id.values(), key=lambda s: s.frame_id):
        print(f"# {spec.name} (0x{spec.frame_id:03X}, {spec.length} bytes)")
        print(CODEC.compiled[spec.frame_id].source)


if __name__ == "__main__":
    sys.exit(main())
