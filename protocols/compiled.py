"""The wire codec compiled from the DBC: one straight-line encode and one decode function per message.

``protocols.codec`` hands each message of ``orchard.dbc`` to :func:`compile_message`, which reads
the signals' bit positions (start bit, length, byte order, signedness) from the cantools message and
the field mappings (scale, offset, limits) from the codec's ``MessageSpec``, and writes Python
source for that message alone:

* the payload packed and unpacked by one ``struct.Struct`` when every signal is byte-aligned or
  lies within one byte (the 4-bit E2E counter is cut out of its byte with a shift and a mask),
  otherwise by shifts and masks (``protocols.bitlayout`` plans both);
* the E2E CRC-8 of SPEC.md section 2.1 unrolled over 16-bit words (``crc.CRC8_TABLE16``), from the
  register after the two id bytes, the words taken from the values just packed or unpacked;
* the saturation, rounding and range checks of SPEC.md section 3 with the DBC's numbers as literals.

The source is compiled with ``exec``, as ``dataclasses`` and ``collections.namedtuple`` build their
methods, and kept on the result (``CompiledMessage.source``; ``python3 -m protocols.generate
--compiled`` prints it). Nothing here knows a message: every layout comes from the DBC. Everything
off the fast path (a value to saturate, NaN, a numpy scalar, a wrong type) is handed to the reference
``FieldSpec.to_raw``, so saturation and encode errors have one implementation. The cantools path
(``codec.reference_encode``/``reference_decode``) is the reference the tests hold this one to, bit
for bit.
"""

from __future__ import annotations

import dataclasses
import keyword
import math
import struct
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from protocols import compat
from protocols.bitlayout import STRUCT_UNPACK, BitField, check_fits, exec_source, pack_lines, unpack_lines
from protocols.crc import crc8_autosar
from protocols.errors import FrameError, ProtocolError

if TYPE_CHECKING:  # codec.py imports this module to build its codec: no import back at run time
    from protocols.codec import FieldSpec, MessageSpec

#: Enum fields with at most this many raw values decode by a tuple lookup instead of an enum call.
ENUM_TABLE_LIMIT = 4096


@dataclass(frozen=True)
class CompiledMessage:
    """The compiled codec of one message: ``encode(message, counter) -> (can_id, data)`` and
    ``decode(data) -> (message, counter)``, the contract of ``Codec.encode``/``Codec.decode``."""

    name: str
    encode: Callable[[Any, int], tuple[int, bytes]]
    decode: Callable[[bytes], tuple[Any, int]]
    source: str


def _encode_field(i: int, f: FieldSpec, msg: str, ns: dict[str, Any]) -> list[str]:
    """Lines that set ``r{i}`` to the raw value of field ``f`` of message ``m`` (SPEC.md 3)."""
    ns[f"TO_RAW_{i}"] = f.to_raw
    fallback = ["else:", f"    r{i} = TO_RAW_{i}(v, {msg!r})"]
    if f.kind is float:
        q = f"v / {f.scale!r}" if f.offset == 0.0 else f"(v - {f.offset!r}) / {f.scale!r}"
        if not f.scale > 0:
            return [
                f"v = m.{f.name}",
                f"if type(v) is float and {f.minimum!r} <= v <= {f.maximum!r}:",
                f"    q = {q}",
                f"    r{i} = int(q + 0.5) if q >= 0 else -int(0.5 - q)",
                *fallback,
            ]
        # scale > 0: q >= 0 exactly when v >= offset (IEEE subtraction keeps the sign), so the
        # rounding's branch is the range's half: [offset, maximum] up, [minimum, offset) down. Both
        # floor a non-negative float, which is int() of it (math.floor is the cheaper call)
        ns["FLOOR"] = math.floor
        lines = [f"v = m.{f.name}", "if type(v) is float:"]
        branch = "if"
        if f.offset <= f.maximum:
            lines += [
                f"    if {max(f.minimum, f.offset)!r} <= v <= {f.maximum!r}:",
                f"        r{i} = FLOOR({q} + 0.5)",
            ]
            branch = "elif"
        if f.minimum < f.offset:
            lines += [
                f"    {branch} {f.minimum!r} <= v < {min(f.maximum, f.offset)!r}:",
                f"        r{i} = -FLOOR(0.5 - {q})",
            ]
        return lines + ["    else:", f"        r{i} = TO_RAW_{i}(v, {msg!r})", *fallback]
    if f.kind is int:
        return [
            f"v = m.{f.name}",
            f"if type(v) is int and {f.raw_min} <= v <= {f.raw_max}:",
            f"    r{i} = v",
            *fallback,
        ]
    ns[f"KIND_{i}"] = f.kind
    return [
        f"v = m.{f.name}",
        f"if (type(v) is KIND_{i} or type(v) is int) and {f.raw_min} <= v <= {f.raw_max}:",
        f"    r{i} = int(v)",
        *fallback,
    ]


def _decode_field(
    i: int, f: FieldSpec, bits: BitField, msg: str, ns: dict[str, Any]
) -> tuple[list[str], str]:
    """Range-check lines for raw ``r{i}`` (SPEC.md 3) and the expression of the field's value."""
    lines = []
    if (f.raw_min, f.raw_max) != bits.raw_bounds():
        detail = (f"{msg}.{f.name}: raw ", f" outside [{f.raw_min}, {f.raw_max}]")
        lines = [
            f"if not {f.raw_min} <= r{i} <= {f.raw_max}:",
            f"    raise FrameError('range', {detail[0]!r} + str(r{i}) + {detail[1]!r})",
        ]
    if f.kind is float:
        value = f"r{i} * {f.scale!r}"
        if f.offset != 0.0 or not f.scale > 0:  # + 0.0 turns -0.0 into 0.0: keep it where it can matter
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
    ``__init__``'s ``object.__setattr__`` calls, in about half the time.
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


def slot_builder(cls: type) -> type | None:
    """A plain class with the slots of ``cls`` (a :func:`slot_setters` class), else None.

    A decoder stores the fields into an instance of it (plain attribute stores: no frozen
    ``__setattr__``, no setter call) and then assigns ``__class__ = cls``, which CPython allows
    between classes of the same layout: the object is then exactly what ``cls(*values)`` builds, in
    about half the time of the setters (``benchmarks/bench_protocol.py``). Checked here once by
    doing it; None when the layouts differ (e.g. ``cls`` inherits slots) or a field name is no
    attribute name.
    """
    if slot_setters(cls) is None:
        return None
    names = tuple(f.name for f in dataclasses.fields(cls))
    if not all(n.isidentifier() and not keyword.iskeyword(n) for n in names):
        return None
    builder = type(f"_{cls.__name__}Fields", (), {"__slots__": names, "__module__": __name__})
    probe: object = object.__new__(builder)
    try:
        probe.__class__ = cls
    except TypeError:
        return None
    return builder


def _length_checked(data: Any, size: int, name: str) -> bytes:
    """``data`` as bytes (as ``bytes(data)`` makes them), or ``FrameError("length")`` unless ``size`` long."""
    raw = data if type(data) is bytes else bytes(data)
    if len(raw) != size:
        raise FrameError("length", f"{name} is {size} bytes, got {len(raw)}")
    return raw


def _short_or_checked(spec: MessageSpec) -> Callable[[Any, int, str], bytes]:
    """:func:`_length_checked` for a message with a ``MinLength`` (``protocols.compat``): a payload
    of that length passes its E2E check as it is, then comes back full length, the appended signals
    at their start values and the CRC recomputed, so the full decoder reads it (SPEC.md 8.4)."""
    short = compat.short_length(spec.dbc)
    if short is None:
        return _length_checked
    fill, crc_init = compat.fill_bytes(spec.dbc), spec.crc_init

    def checked(data: Any, size: int, name: str) -> bytes:
        raw = data if type(data) is bytes else bytes(data)
        if len(raw) == short:
            if crc8_autosar(raw[1:], crc_init) != raw[0]:
                raise FrameError("e2e_crc", f"{name}: E2E CRC-8 mismatch")
            tail = raw[1:] + fill
            return bytes((crc8_autosar(tail, crc_init),)) + tail
        if len(raw) != size:
            raise FrameError("length", f"{name} is {size} bytes, got {len(raw)}")
        return raw

    return checked


def compile_message(spec: MessageSpec, counter_modulo: int) -> CompiledMessage:
    """The compiled encode and decode of one ``codec.MessageSpec``: its cantools message gives the bit
    positions, its ``FieldSpec`` the scaling and limits. Signal ``crc`` must be byte 0, ``counter`` a
    field holding ``counter_modulo`` values."""
    signals = {s.name: s for s in spec.dbc.signals}
    names = ["counter"] + [f.name for f in spec.fields]
    fields = [BitField.of(signals[n]) for n in names]
    crc = BitField.of(signals["crc"])
    if (crc.start, crc.length, crc.big_endian) != (0, 8, False):
        raise ProtocolError(f"{spec.name}: the E2E CRC must be byte 0")
    check_fits(spec.name, [signals[n] for n in names], fields, spec.length)
    if fields[0].raw_bounds()[1] + 1 < counter_modulo:
        raise ProtocolError(f"{spec.name}: counter too narrow for {counter_modulo} values")
    for f, bits in zip(spec.fields, fields[1:]):
        lo, hi = bits.raw_bounds()
        if not lo <= f.raw_min <= f.raw_max <= hi:
            raise ProtocolError(
                f"{spec.name}.{f.name}: range [{f.raw_min}, {f.raw_max}] does not fit "
                f"{'a signed' if bits.signed else 'an unsigned'} {bits.length}-bit signal"
            )
    size, msg = spec.length, spec.name
    raw = [f"r{i}" for i in range(len(fields))]  # r0 is the counter, r1.. the message fields
    enc_ns: dict[str, Any] = {}
    enc = ["def encode(m, counter):"]
    if counter_modulo & (counter_modulo - 1):
        enc.append(f"    r0 = (counter if type(counter) is int else int(counter)) % {counter_modulo}")
    else:  # a power of two: a mask is the modulo of an int (of a negative one too); else int() first
        enc += [
            "    try:",
            f"        r0 = counter & {counter_modulo - 1}",
            "    except TypeError:",
            f"        r0 = int(counter) % {counter_modulo}",
        ]
    for i, f in enumerate(spec.fields, 1):
        enc += ["    " + line for line in _encode_field(i, f, msg, enc_ns)]
    lines, payload = pack_lines(fields, size, raw, enc_ns, crc_register=spec.crc_init)
    enc += ["    " + line for line in lines] + [f"    return {spec.frame_id}, {payload}"]

    dec_ns: dict[str, Any] = {"FrameError": FrameError, "CLS": spec.cls}
    dec = ["def decode(data):"]
    lines, crc_expr = unpack_lines([crc] + fields, size, ["e2e"] + raw, dec_ns, crc_register=spec.crc_init)
    if STRUCT_UNPACK in dec_ns:  # struct.unpack refuses any other length or type: check only then
        dec_ns.update(StructError=struct.error, CHECKED=_short_or_checked(spec))
        dec += [
            "    try:",
            "        " + lines[0],
            "    except (StructError, TypeError):",
            f"        return decode(CHECKED(data, {size}, {msg!r}))",
            *("    " + line for line in lines[1:]),
        ]
    else:
        dec_ns["CHECKED"] = _short_or_checked(spec)
        dec += [f"    data = CHECKED(data, {size}, {msg!r})", *("    " + line for line in lines)]
    dec += [
        f"    if {crc_expr} != e2e:",
        f"        raise FrameError('e2e_crc', {f'{msg}: E2E CRC-8 mismatch'!r})",
    ]
    values = []
    for i, (f, bits) in enumerate(zip(spec.fields, fields[1:]), 1):
        lines, value = _decode_field(i, f, bits, msg, dec_ns)
        dec += ["    " + line for line in lines]
        values.append(value)
    builder = slot_builder(spec.cls)
    setters = slot_setters(spec.cls)
    if builder is not None:
        dec_ns["FIELDS"] = builder  # no __init__ of its own: calling it is object.__new__, cheaper
        dec += [
            "    m = FIELDS()",
            *(f"    m.{f.name} = {v}" for f, v in zip(spec.fields, values)),
            "    m.__class__ = CLS",
            "    return m, r0",
        ]
    elif setters is None:
        dec.append(f"    return CLS({', '.join(values)}), r0")
    else:
        dec_ns["NEW"] = object.__new__
        dec_ns.update({f"SET_{i}": s for i, s in enumerate(setters)})
        dec += [
            "    m = NEW(CLS)",
            *(f"    SET_{i}(m, {v})" for i, v in enumerate(values)),
            "    return m, r0",
        ]
    enc_ns = exec_source("\n".join(enc) + "\n", enc_ns, f"<compiled {msg} encode>")
    dec_ns = exec_source("\n".join(dec) + "\n", dec_ns, f"<compiled {msg} decode>")
    return CompiledMessage(msg, enc_ns["encode"], dec_ns["decode"], "\n".join(enc + dec) + "\n")
