"""The ``/raw/...`` channels in a form Foxglove shows: JSON with the bytes as base64, decoded beside.

A raw message keeps the link's bytes exactly (``data``, base64 of what was read or written, and
``size``) so a replay can decode everything again; beside them it carries what those bytes say,
for a person looking at the log in Foxglove:

* ``/raw/chassis/rx``, ``/raw/chassis/tx``: ``frames``, every frame the bytes completed (serial:
  COBS frames, decoded statefully per channel, so a frame cut between two reads shows with the read
  that completes it; CAN: the 16-byte SocketCAN ``struct can_frame`` records of the tap), each with
  its CAN id, message name, rolling counter and fields, or the reason it does not decode;
  ``rejected``, framing rejections by reason (serial);
* ``/raw/gnss/rx``: ``text``, the bytes as ASCII (anything else as U+FFFD).

The decoded part is informational: :mod:`orchard_hil.log.reader` gives ``/raw/...`` payloads back
as the exact bytes, and nothing reads ``frames`` or ``text``.
"""

from __future__ import annotations

import base64
import dataclasses
import enum
import json
import struct
import threading
from collections.abc import Mapping
from typing import Any

from orchard_hil.log.schemas import JsonSchema
from protocols import codec
from protocols.errors import FrameError, ProtocolError
from protocols.framing import FrameDecoder
from protocols.link.ports import parse_port

#: the schema name of every /raw/... channel
RAW_SCHEMA_TITLE = "orchard_hil.RawBytes"
_CAN_FRAME = struct.Struct("<IB3x8s")  # SocketCAN struct can_frame, as protocols.link.can_link taps it

_FRAME: JsonSchema = {
    "type": "object",
    "title": "frame",
    "properties": {
        "can_id": {"type": "integer", "description": "CAN id [-]"},
        "message": {"type": "string", "description": "message name (SPEC.md section 1); '' if unknown"},
        "counter": {"type": "integer", "description": "E2E rolling counter [-]; -1 if it does not decode"},
        "signed": {"type": "boolean", "description": "a signature block came with the frame"},
        "data": {"type": "string", "description": "the frame's CAN payload, hex"},
        "error": {"type": "string", "description": "why the frame does not decode ('' when it does)"},
        "fields": {
            "type": "object",
            "description": "the decoded signals, physical units (SPEC.md section 3)",
            "properties": {},
            "additionalProperties": {"type": ["number", "integer", "string", "boolean"]},
        },
    },
    "required": ["can_id", "message", "counter", "signed", "data", "error", "fields"],
}

RAW_BYTES: JsonSchema = {
    "title": RAW_SCHEMA_TITLE,
    "description": "link bytes exactly as read or written (base64) and what they decode to",
    "type": "object",
    "properties": {
        "data": {"type": "string", "contentEncoding": "base64", "description": "the bytes, base64"},
        "size": {"type": "integer", "minimum": 0, "description": "number of bytes [bytes]"},
        "frames": {"type": "array", "items": _FRAME, "description": "frames these bytes completed"},
        "rejected": {
            "type": "object",
            "description": "framing rejections in these bytes, by reason [-]",
            "properties": {},
            "additionalProperties": {"type": "integer"},
        },
        "text": {"type": "string", "description": "the bytes as ASCII (GNSS NMEA)"},
    },
    "required": ["data", "size"],
}


def _plain(value: Any) -> Any:
    """A message field as JSON: flags as their integer, other enumerations by name."""
    if isinstance(value, enum.IntFlag):
        return int(value)
    if isinstance(value, enum.Enum):
        return value.name.lower()
    return value


def _frame(can_id: int, data: bytes, signed: bool) -> dict[str, Any]:
    out: dict[str, Any] = {
        "can_id": can_id,
        "message": "",
        "counter": -1,
        "signed": signed,
        "data": data.hex(),
        "error": "",
        "fields": {},
    }
    try:
        message, counter = codec.decode(can_id, data)
    except (FrameError, ProtocolError) as err:
        out["error"] = getattr(err, "reason", "") or str(err)
        return out
    out["message"] = type(message).__name__
    out["counter"] = counter
    out["fields"] = {f.name: _plain(getattr(message, f.name)) for f in dataclasses.fields(message)}
    return out


def is_can_port(port: str) -> bool:
    """Whether a ``link.port`` string names a CAN link (the tap then writes struct can_frame)."""
    try:
        return parse_port(port).is_can if port else False
    except (ValueError, ProtocolError):
        return False


class RawChannels:
    """Turns the bytes of each ``/raw/...`` write into its JSON payload. Thread-safe (the link's
    reader thread and the loop write different channels, but a lock keeps each decoder whole)."""

    def __init__(self, can: bool = False) -> None:
        self.can = can
        self._decoders: dict[str, FrameDecoder] = {}
        self._lock = threading.Lock()

    @classmethod
    def from_metadata(cls, metadata: Mapping[str, Mapping[str, Any]] | None) -> RawChannels:
        """For a session whose resolved config (metadata ``config``) names its link port."""
        port = ""
        text = (metadata or {}).get("config", {}).get("resolved")
        if isinstance(text, str):
            try:
                port = str(json.loads(text).get("link", {}).get("port", ""))
            except (ValueError, AttributeError):
                port = ""
        return cls(can=is_can_port(port))

    def payload(self, topic: str, data: bytes) -> dict[str, Any]:
        data = bytes(data)
        out: dict[str, Any] = {"data": base64.b64encode(data).decode("ascii"), "size": len(data)}
        if topic.startswith("/raw/gnss"):
            out["text"] = data.decode("ascii", "replace")
        elif topic.startswith("/raw/chassis"):
            with self._lock:
                out.update(self._frames(topic, data))
        return out

    def _frames(self, topic: str, data: bytes) -> dict[str, Any]:
        if self.can:
            frames = []
            for off in range(0, len(data) - _CAN_FRAME.size + 1, _CAN_FRAME.size):
                can_id, length, payload = _CAN_FRAME.unpack_from(data, off)
                frames.append(_frame(can_id & 0x7FF, payload[: min(length, 8)], False))
            return {"frames": frames, "rejected": {}}
        decoder = self._decoders.get(topic)
        if decoder is None:
            decoder = self._decoders[topic] = FrameDecoder(keyed=True)
        before = dict(decoder.rejected)
        frames = [_frame(f[0], f[1], len(f) > 2 and f[2] is not None) for f in decoder.feed(data)]
        rejected = {k: n - before.get(k, 0) for k, n in decoder.rejected.items() if n != before.get(k, 0)}
        return {"frames": frames, "rejected": rejected}


def raw_bytes(payload: Mapping[str, Any]) -> bytes:
    """The exact bytes of a ``/raw/...`` JSON payload (raises ValueError if it holds none)."""
    data = payload.get("data")
    if not isinstance(data, str):
        raise ValueError("a raw payload without its data")
    return base64.b64decode(data.encode("ascii"), validate=True)
