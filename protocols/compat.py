"""Reading a chassis of the previous minor protocol version (SPEC.md 8.4).

A minor version may append signals to the end of a message. The DBC marks such a message with the
``MinLength`` attribute (the payload length of the version before) and gives each appended signal a
``GenSigStartValue``: its raw "not known" value. A receiver then takes a payload of ``MinLength``
bytes as that message with the appended signals at their start values, after the same E2E check
over the bytes it has. The previous version's fingerprint is that of this DBC with those messages
cut back to ``MinLength`` bytes (:func:`previous_fingerprint`), which is what lets the handshake
accept such a chassis.
"""

from __future__ import annotations

import hashlib
import types
from typing import Any

from protocols.errors import ProtocolError

#: the DBC message attribute: the length [bytes] of the message in the previous minor version
MIN_LENGTH = "MinLength"


def short_length(message: Any) -> int | None:
    """The shorter payload length [bytes] a cantools ``message`` is also read from, or None."""
    attrs = message.dbc.attributes if message.dbc is not None else {}
    attr = attrs.get(MIN_LENGTH)
    if attr is None or not 0 < int(attr.value) < message.length:
        return None
    return int(attr.value)


def appended_signals(message: Any) -> list[Any]:
    """The signals beyond :func:`short_length` (those a previous-version sender does not send)."""
    short = short_length(message)
    if short is None:
        return []
    out = []
    for s in message.signals:
        if s.byte_order != "little_endian":
            raise ProtocolError(f"{message.name}.{s.name}: an appended signal must be little-endian")
        if s.start >= 8 * short:
            if s.raw_initial is None:
                raise ProtocolError(f"{message.name}.{s.name}: an appended signal needs a GenSigStartValue")
            out.append(s)
        elif s.start + s.length > 8 * short:
            raise ProtocolError(f"{message.name}.{s.name}: straddles the previous length of {short} bytes")
    return out


def fill_bytes(message: Any) -> bytes:
    """Payload bytes ``short_length .. length - 1`` holding every appended signal at its start value."""
    short = short_length(message)
    if short is None:
        return b""
    raw = {s.name: 0 for s in message.signals}
    raw.update({s.name: int(s.raw_initial) for s in appended_signals(message)})
    data: bytes = message.encode(raw, scaling=False, padding=False, strict=False)
    return data[short:]


def previous_layout(db: Any) -> list[Any]:
    """The messages of ``db`` as the previous minor version had them: each message with a
    ``MinLength`` cut back to it, without its appended signals (duck-typed for ``canonical_layout``)."""
    out = []
    for m in db.messages:
        short = short_length(m)
        if short is None:
            out.append(m)
            continue
        appended = {s.name for s in appended_signals(m)}
        out.append(
            types.SimpleNamespace(
                frame_id=m.frame_id,
                is_extended_frame=m.is_extended_frame,
                name=m.name,
                length=short,
                senders=m.senders,
                signals=[s for s in m.signals if s.name not in appended],
            )
        )
    return out


def previous_fingerprint(db: Any) -> int | None:
    """The fingerprint of the previous minor version (SPEC.md 5 over :func:`previous_layout`), or
    None when no message has a ``MinLength`` (nothing to be compatible with)."""
    from protocols.codec import canonical_layout  # codec imports compiled, which imports this

    if not any(short_length(m) is not None for m in db.messages):
        return None
    text = canonical_layout(types.SimpleNamespace(messages=previous_layout(db)))
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:4], "big")
