"""Messages <-> CAN frames, driven by ``orchard.dbc``.

``encode``/``decode`` run per-message functions compiled from the DBC (``protocols.compiled``: one
``struct`` or shifts and masks per message, the E2E CRC-8 over 16-bit words, the limits as
literals); ``reference_encode``/``reference_decode`` do the same through cantools'
``Message.encode``/``decode`` and are what the tests hold the compiled codec to, bit for bit,
errors included.

The codec of this build's ``orchard.dbc`` (:func:`default_codec`, also ``CODEC`` and the
module-level ``encode``, ``decode``, ``PROTOCOL_MAJOR``, ...) is built on first use, once, not at
import: importing cantools and parsing the DBC is most of the cost, and a process that never
touches a frame (``replay``, ``config``, the tests of the maths) should not pay for it.

Every payload carries the end-to-end fields of SPEC.md section 2: byte 0 is a CRC-8/AUTOSAR
(``protocols.crc.crc8_autosar``) over the CAN id as two little-endian bytes followed by payload
bytes 1..n-1, and bits 8..11 are a 4-bit rolling counter. The rest of the layout (ids, lengths,
signal positions, scaling, limits) is read from the DBC; nothing here repeats it.

Scaling rules (SPEC.md section 3), the same in the generated C code:

* encode: a physical value is saturated to the signal's [minimum, maximum], then quantised as
  ``raw = round_half_away_from_zero((value - offset) / scale)``; NaN or infinity raises
  :class:`EncodeError` (a non-finite command must never reach a motor); an integer or enum field
  outside its range raises :class:`EncodeError` too (that is a bug in the caller, not a measurement).
* decode: a raw value outside [minimum, maximum] is rejected with ``FrameError("range")``;
  otherwise ``value = raw * scale + offset``.

>>> from protocols.codec import decode, encode  # (the first lookup builds the codec)
>>> from protocols.messages import DriveCommand
>>> can_id, data = encode(DriveCommand(v=0.5, w=-0.25), counter=3)
>>> hex(can_id), data.hex(" ")
('0x20', '6b 03 f4 01 06 ff')
>>> decode(can_id, data)
(DriveCommand(v=0.5, w=-0.25), 3)
"""

from __future__ import annotations

import enum
import hashlib
import json
import math
import numbers
import threading
import typing
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from protocols import compat
from protocols.compiled import CompiledMessage, compile_message
from protocols.crc import CRC8_XOROUT, crc8_autosar
from protocols.e2e import COUNTER_MODULO
from protocols.errors import FingerprintMismatch, FrameError, ProtocolError
from protocols.messages import Message, Version

DBC_PATH = Path(__file__).with_name("orchard.dbc")

#: Signals every payload carries for end-to-end protection (SPEC.md section 2).
E2E_SIGNALS = ("crc", "counter")


class EncodeError(ProtocolError, ValueError):
    """A message cannot be encoded: a non-finite value, an integer field out of its range, or an
    object that is not a protocol message."""


def round_half_away(q: float) -> int:
    """Round to the nearest integer, ties away from zero (C ``round()``, used by the firmware)."""
    return int(q + 0.5) if q >= 0 else -int(0.5 - q)


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """How one dataclass field maps to its DBC signal."""

    name: str
    scale: float
    offset: float
    minimum: float  # physical, from the DBC
    maximum: float
    raw_min: int
    raw_max: int
    kind: type  # float, int, or an IntEnum/IntFlag class

    def to_raw(self, value: Any, message_name: str) -> int:
        """The raw signal value of ``value``: saturated, then rounded half away from zero."""
        if self.kind is float:
            if type(value) is not float:
                if isinstance(value, bool) or not isinstance(value, numbers.Real):
                    raise EncodeError(f"{message_name}.{self.name}: expected a number, got {value!r}")
                value = float(value)
            if not self.minimum <= value <= self.maximum:
                if not math.isfinite(value):
                    raise EncodeError(f"{message_name}.{self.name}: not finite ({value})")
                value = self.minimum if value < self.minimum else self.maximum
            q = (value - self.offset) / self.scale
            return int(q + 0.5) if q >= 0 else -int(0.5 - q)  # monotonic: stays in [raw_min, raw_max]
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise EncodeError(f"{message_name}.{self.name}: expected an integer, got {value!r}")
        raw = int(value)
        if not self.raw_min <= raw <= self.raw_max:
            raise EncodeError(f"{message_name}.{self.name}: {raw} outside [{self.raw_min}, {self.raw_max}]")
        return raw


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """One message type: its dataclass, its cantools message and its field mappings."""

    cls: type
    name: str
    frame_id: int
    length: int
    id_bytes: bytes  # the CAN id as the E2E data id: 2 bytes, little-endian
    crc_init: int  # CRC-8 register after the id bytes (the CRC then runs over bytes 1..n-1)
    fields: tuple[FieldSpec, ...]
    dbc: Any  # cantools.database.can.Message


def _field_kind(hint: Any) -> type:
    if hint is float:
        return float
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return hint
    if hint is int:
        return int
    raise ProtocolError(f"unsupported message field type {hint!r}")


def canonical_layout(db: Any) -> str:
    """The DBC's layout in a canonical text form: what the fingerprint hashes (SPEC.md section 5).

    Messages sorted by id; per message: id, extended flag, name, length, senders, and its signals
    sorted by start bit with name, start, length, byte order, signedness, float flag, scale,
    offset, minimum, maximum, unit and value names. Comments, receivers, attributes, node lists
    and formatting are left out, so rewording a comment or re-indenting the file keeps the
    fingerprint while any change a decoder would notice alters it.
    """
    out = []
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        sigs = []
        for s in sorted(m.signals, key=lambda s: (s.start, s.name)):
            choices = sorted((int(k), str(v)) for k, v in (s.choices or {}).items())
            sigs.append(
                [
                    s.name,
                    s.start,
                    s.length,
                    s.byte_order,
                    bool(s.is_signed),
                    bool(s.is_float),
                    repr(float(s.scale)),
                    repr(float(s.offset)),
                    repr(None if s.minimum is None else float(s.minimum)),
                    repr(None if s.maximum is None else float(s.maximum)),
                    s.unit or "",
                    choices,
                ]
            )
        out.append([m.frame_id, bool(m.is_extended_frame), m.name, m.length, sorted(m.senders), sigs])
    return json.dumps(out, separators=(",", ":"))


def fingerprint_of(db: Any) -> int:
    """32-bit fingerprint: the first 4 bytes (big-endian) of SHA-256 over ``canonical_layout(db)``."""
    return int.from_bytes(hashlib.sha256(canonical_layout(db).encode("utf-8")).digest()[:4], "big")


class Codec:
    """Encoder/decoder for one DBC database and the message dataclasses of ``protocols.messages``."""

    def __init__(self, db: Any) -> None:
        self.db = db
        attrs = db.dbc.attributes if db.dbc is not None else {}
        try:
            self.major = int(attrs["ProtocolMajor"].value)
            self.minor = int(attrs["ProtocolMinor"].value)
        except KeyError as err:
            raise ProtocolError(f"DBC lacks the database attribute {err.args[0]}") from err
        self.fingerprint = fingerprint_of(db)
        #: the fingerprint of the previous minor version, whose chassis is read too (SPEC.md 8.4)
        self.previous_fingerprint = compat.previous_fingerprint(db)
        by_type: dict[type, MessageSpec] = {}
        by_id: dict[int, MessageSpec] = {}
        for cls in typing.get_args(Message):
            spec = self._spec_for(cls)
            by_type[cls] = spec
            by_id[spec.frame_id] = spec
        extra = sorted(m.name for m in db.messages if m.frame_id not in by_id)
        if extra:
            raise ProtocolError(f"DBC messages without a dataclass in protocols.messages: {', '.join(extra)}")
        self.by_type = by_type
        self.by_id = by_id
        #: CAN id -> the message's compiled codec (``protocols.compiled``), what encode/decode run.
        self.compiled: dict[int, CompiledMessage] = {
            i: compile_message(s, COUNTER_MODULO) for i, s in by_id.items()
        }
        self._encoders = {s.cls: self.compiled[i].encode for i, s in by_id.items()}
        self._decoders = {i: c.decode for i, c in self.compiled.items()}

    @classmethod
    def from_file(cls, path: str | Path = DBC_PATH) -> Codec:
        import cantools  # here, not at import: see the module docstring

        return cls(cantools.database.load_file(str(path), strict=True))

    def _spec_for(self, cls: type) -> MessageSpec:
        try:
            m = self.db.get_message_by_name(cls.__name__)
        except KeyError as err:
            raise ProtocolError(f"DBC has no message {cls.__name__}") from err
        if m.is_extended_frame or m.frame_id > 0x7FF or m.length > 8:
            raise ProtocolError(f"{m.name}: must be a classic CAN frame (11-bit id, <= 8 bytes)")
        crc, counter = (m.get_signal_by_name(n) for n in E2E_SIGNALS)
        if (crc.start, crc.length, counter.start, counter.length) != (0, 8, 8, 4):
            raise ProtocolError(f"{m.name}: E2E signals must be crc at bits 0..7 and counter at 8..11")
        hints = typing.get_type_hints(cls)
        names = [f.name for f in fields(cls)]
        signals = {s.name for s in m.signals} - set(E2E_SIGNALS)
        if set(names) != signals:
            raise ProtocolError(
                f"{m.name}: dataclass fields {sorted(names)} differ from DBC signals {sorted(signals)}"
            )
        specs = []
        for name in names:
            s = m.get_signal_by_name(name)
            scale, offset = float(s.scale), float(s.offset)
            lo, hi = float(s.minimum), float(s.maximum)
            f = FieldSpec(
                name=name,
                scale=scale,
                offset=offset,
                minimum=lo,
                maximum=hi,
                raw_min=round_half_away((lo - offset) / scale),
                raw_max=round_half_away((hi - offset) / scale),
                kind=_field_kind(hints[name]),
            )
            if f.kind is not float and (scale, offset) != (1.0, 0.0):
                raise ProtocolError(f"{m.name}.{name}: an integer field needs scale 1 and offset 0")
            if isinstance(f.kind, type) and issubclass(f.kind, enum.IntEnum):
                missing = sorted(set(range(f.raw_min, f.raw_max + 1)) - {int(v) for v in f.kind})
                if missing:
                    raise ProtocolError(
                        f"{m.name}.{name}: DBC range allows {missing}, not in {f.kind.__name__}"
                    )
            specs.append(f)
        return MessageSpec(
            cls=cls,
            name=m.name,
            frame_id=m.frame_id,
            length=m.length,
            id_bytes=m.frame_id.to_bytes(2, "little"),
            crc_init=crc8_autosar(m.frame_id.to_bytes(2, "little")) ^ CRC8_XOROUT,
            fields=tuple(specs),
            dbc=m,
        )

    def encode(self, message: Message, counter: int) -> tuple[int, bytes]:
        """The CAN id and payload of ``message``, with ``counter`` (taken modulo 16) and the E2E CRC.

        Runs the message's compiled encoder; the same bytes as :meth:`reference_encode`.
        """
        fn = self._encoders.get(type(message))
        if fn is None:
            raise EncodeError(f"not a protocol message: {type(message).__name__}")
        return fn(message, counter)

    def decode(self, can_id: int, data: bytes) -> tuple[Message, int]:
        """The message and rolling counter in a CAN frame; ``FrameError`` for anything invalid.

        Reasons: ``unknown_id``, ``length``, ``e2e_crc``, ``range``. Runs the message's compiled
        decoder; the same result, or the same error, as :meth:`reference_decode`.
        """
        fn = self._decoders.get(can_id)
        if fn is None:
            raise FrameError("unknown_id", f"CAN id 0x{can_id:X}")
        return fn(data)

    def reference_encode(self, message: Message, counter: int) -> tuple[int, bytes]:
        """:meth:`encode` through cantools' ``Message.encode``: the reference the compiled codec is tested
        against."""
        spec = self.by_type.get(type(message))
        if spec is None:
            raise EncodeError(f"not a protocol message: {type(message).__name__}")
        raw = {"crc": 0, "counter": int(counter) % COUNTER_MODULO}
        for f in spec.fields:
            raw[f.name] = f.to_raw(getattr(message, f.name), spec.name)
        data = spec.dbc.encode(raw, scaling=False, padding=False, strict=False)
        tail = data[1:]
        return spec.frame_id, bytes((crc8_autosar(tail, spec.crc_init),)) + tail

    def reference_decode(self, can_id: int, data: bytes) -> tuple[Message, int]:
        """:meth:`decode` through cantools' ``Message.decode``: the reference the compiled codec is tested
        against."""
        spec = self.by_id.get(can_id)
        if spec is None:
            raise FrameError("unknown_id", f"CAN id 0x{can_id:X}")
        if type(data) is not bytes:
            data = bytes(data)
        short = len(data) == compat.short_length(spec.dbc)  # a previous minor's sender (SPEC.md 8.4)
        if len(data) != spec.length and not short:
            raise FrameError("length", f"{spec.name} is {spec.length} bytes, got {len(data)}")
        if crc8_autosar(data[1:], spec.crc_init) != data[0]:
            raise FrameError("e2e_crc", f"{spec.name}: E2E CRC-8 mismatch")
        raw = spec.dbc.decode(data, decode_choices=False, scaling=False, allow_truncated=short)
        for s in compat.appended_signals(spec.dbc) if short else ():
            raw[s.name] = s.raw_initial
        values = []
        for f in spec.fields:
            r = raw[f.name]
            if not f.raw_min <= r <= f.raw_max:
                raise FrameError("range", f"{spec.name}.{f.name}: raw {r} outside [{f.raw_min}, {f.raw_max}]")
            values.append(r * f.scale + f.offset if f.kind is float else f.kind(r))
        return spec.cls(*values), raw["counter"]

    def version_message(self) -> Version:
        return Version(major=self.major, minor=self.minor, fingerprint=self.fingerprint)

    def check_version(self, v: Version) -> None:
        """Refuse a peer built from another spec: a different major version or DBC fingerprint, except
        the previous minor version's fingerprint (SPEC.md 8.4: read with its shorter messages)."""
        previous = v.minor == self.minor - 1 and v.fingerprint == self.previous_fingerprint
        if v.major != self.major or (v.fingerprint != self.fingerprint and not previous):
            raise FingerprintMismatch(
                f"peer speaks protocol {v.major}.{v.minor} (fingerprint 0x{v.fingerprint:08X}), this build "
                f"{self.major}.{self.minor} (fingerprint 0x{self.fingerprint:08X}): build both from the "
                "same orchard.dbc"
            )


_default: Codec | None = None
_default_lock = threading.Lock()


def default_codec() -> Codec:
    """The codec of this build's ``orchard.dbc``: built on the first call (by any thread), once."""
    codec = _default
    if codec is None:
        with _default_lock:
            if _default is None:
                _publish(Codec.from_file())
            codec = _default
            assert codec is not None
    return codec


def _dispatchers(
    codec: Codec,
) -> tuple[Callable[[Message, int], tuple[int, bytes]], Callable[[int, bytes], tuple[Message, int]]]:
    """``codec.encode`` and ``codec.decode`` as plain functions over its tables (the same result and
    errors): per frame, no bound method and no attribute lookup before the compiled function."""
    encoders, decoders = codec._encoders, codec._decoders  # a subscript is cheaper than dict.get

    def encode(message: Message, counter: int) -> tuple[int, bytes]:
        try:
            fn = encoders[type(message)]
        except KeyError:
            return codec.encode(message, counter)  # raises its EncodeError
        return fn(message, counter)

    def decode(can_id: int, data: bytes) -> tuple[Message, int]:
        try:
            fn = decoders[can_id]
        except KeyError:
            return codec.decode(can_id, data)  # raises its FrameError
        return fn(data)

    encode.__doc__, decode.__doc__ = Codec.encode.__doc__, Codec.decode.__doc__
    return encode, decode


def _publish(codec: Codec) -> None:
    """Bind the default codec's names in this module, so later lookups skip :func:`__getattr__`."""
    global _default
    encode, decode = _dispatchers(codec)
    globals().update(
        CODEC=codec,
        PROTOCOL_MAJOR=codec.major,
        PROTOCOL_MINOR=codec.minor,
        FINGERPRINT=codec.fingerprint,
        encode=encode,
        decode=decode,
        reference_encode=codec.reference_encode,
        reference_decode=codec.reference_decode,
        version_message=codec.version_message,
        check_version=codec.check_version,
        MESSAGE_TYPES={i: s.cls for i, s in codec.by_id.items()},
    )
    _default = codec


#: the names bound by :func:`_publish` on first use
_LAZY = frozenset(
    {
        "CODEC",
        "PROTOCOL_MAJOR",
        "PROTOCOL_MINOR",
        "FINGERPRINT",
        "encode",
        "decode",
        "reference_encode",
        "reference_decode",
        "version_message",
        "check_version",
        "MESSAGE_TYPES",
    }
)

if TYPE_CHECKING:
    #: The codec of this build's ``orchard.dbc``.
    CODEC: Codec
    PROTOCOL_MAJOR: int
    PROTOCOL_MINOR: int
    FINGERPRINT: int
    encode: Callable[[Message, int], tuple[int, bytes]]
    decode: Callable[[int, bytes], tuple[Message, int]]
    reference_encode: Callable[[Message, int], tuple[int, bytes]]
    reference_decode: Callable[[int, bytes], tuple[Message, int]]
    version_message: Callable[[], Version]
    check_version: Callable[[Version], None]
    #: CAN id -> message class, for every message of the DBC.
    MESSAGE_TYPES: dict[int, type]
else:

    def __getattr__(name: str) -> Any:
        """The default codec's names (PEP 562): the first lookup builds it, then they are plain globals."""
        if name in _LAZY:
            default_codec()
            return globals()[name]
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def can_id_of(message_type: type) -> int:
    """The CAN id of a message class (e.g. for python-can receive filters)."""
    return default_codec().by_type[message_type].frame_id


__all__ = [
    "CODEC",
    "DBC_PATH",
    "FINGERPRINT",
    "MESSAGE_TYPES",
    "PROTOCOL_MAJOR",
    "PROTOCOL_MINOR",
    "Codec",
    "EncodeError",
    "can_id_of",
    "canonical_layout",
    "check_version",
    "decode",
    "default_codec",
    "encode",
    "fingerprint_of",
    "reference_decode",
    "reference_encode",
    "round_half_away",
    "version_message",
]
