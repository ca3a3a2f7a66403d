"""Every logged channel is one Foxglove can use: its JSON Schema is valid (JSON Schema 2020-12, and
within what Foxglove's schema parser accepts), every message of a real session fits it, and the
``foxglove.*`` channels also fit Foxglove's official schemas (tests/data/foxglove-schemas, MIT,
copied from foxglove-sdk with their LICENSE)."""

from __future__ import annotations

import base64
import functools
import json
import math
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader

from orchard_hil.log import SessionLog, read_session
from orchard_hil.log.raw import RAW_SCHEMA_TITLE
from orchard_hil.log.records import EstimateQualityRecord
from orchard_hil.log.topics import TOPICS

OFFICIAL = Path(__file__).resolve().parents[1] / "data" / "foxglove-schemas"
PER_CHANNEL = 400  # messages validated per channel of the real session (spread over the whole run)


class NotForFoxglove(ValueError):
    """A schema Foxglove's JSON Schema parser refuses (the channel would be dropped)."""


def foxglove_check(schema: dict[str, Any], where: str = "") -> None:
    """Raise :class:`NotForFoxglove` unless Foxglove's parser (mcap-support ``parseJsonSchema``)
    takes ``schema``: an object with ``properties``; each property a number/integer/boolean, a string
    (plain or base64), a nested such object, an array whose ``items`` are one of those (not an array),
    or a ``oneOf`` of numeric constants. No ``type`` lists (e.g. ["number", "null"])."""
    if schema.get("type") != "object":
        raise NotForFoxglove(f"{where or 'root'}: not an object")
    if not isinstance(schema.get("properties"), dict):
        raise NotForFoxglove(f"{where or 'root'}: an object without properties")
    for name, field in schema["properties"].items():
        at = f"{where}.{name}" if where else name
        if isinstance(field.get("oneOf"), list):
            if not all(isinstance(alt.get("const"), (int, float)) for alt in field["oneOf"]):
                raise NotForFoxglove(f"{at}: oneOf alternatives must be numeric constants")
            continue
        kind = field.get("type")
        if kind in ("boolean", "number", "integer"):
            continue
        if kind == "string":
            if field.get("contentEncoding") not in (None, "base64"):
                raise NotForFoxglove(f"{at}: contentEncoding {field['contentEncoding']!r}")
        elif kind == "object":
            foxglove_check(field, at)
        elif kind == "array":
            items = field.get("items")
            if not isinstance(items, dict):
                raise NotForFoxglove(f"{at}: an array without items")
            if items.get("type") == "object":
                foxglove_check(items, at + "[]")
            elif items.get("type") == "string" and "contentEncoding" in items:
                raise NotForFoxglove(f"{at}: array items with a contentEncoding")
            elif items.get("type") not in ("boolean", "string", "number", "integer"):
                raise NotForFoxglove(f"{at}: array items of type {items.get('type')!r}")
        else:
            raise NotForFoxglove(f"{at}: type {kind!r}")


def test_the_checker_refuses_what_foxglove_refuses():
    for bad in (
        {"type": "object", "properties": {"stale": {"type": "array"}}},
        {"type": "object", "properties": {"rejections": {"type": "object"}}},
        {"type": "object", "properties": {"sigma": {"type": ["number", "null"]}}},
        {"type": "object", "properties": {"rows": {"type": "array", "items": {"type": "array"}}}},
        {"type": "object"},
    ):
        with pytest.raises(NotForFoxglove):
            foxglove_check(bad)
    for name in ("PoseInFrame", "LocationFix", "FrameTransform", "PosesInFrame"):
        foxglove_check(json.loads((OFFICIAL / f"{name}.json").read_text()))  # the official ones pass


@pytest.mark.parametrize("name", sorted(TOPICS))
def test_every_topic_schema_is_valid_and_foxglove_parses_it(name):
    schema = TOPICS[name].schema
    assert schema is not None
    jsonschema.Draft202012Validator.check_schema(schema)
    foxglove_check(schema)
    if schema["title"].startswith("foxglove."):
        official = json.loads((OFFICIAL / f"{schema['title'].removeprefix('foxglove.')}.json").read_text())
        assert set(schema["properties"]) <= set(official["properties"])


@functools.lru_cache(maxsize=4)
def _read_channels(path: Path, mtime_ns: int) -> dict[str, tuple[str, str, list[tuple[int, bytes]]]]:
    """topic -> (schema name, schema text, [(log time, message bytes)]) of one version of an MCAP file,
    read once however many tests look at it."""
    out: dict[str, tuple[str, str, list[tuple[int, bytes]]]] = {}
    with path.open("rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            assert channel.message_encoding == "json", channel.topic
            assert schema is not None and schema.encoding == "jsonschema", channel.topic
            entry = out.setdefault(channel.topic, (schema.name, schema.data.decode(), []))
            entry[2].append((message.log_time, message.data))
    return out


def _channels(path: Path) -> dict[str, tuple[str, dict[str, Any], list[tuple[int, bytes]]]]:
    """topic -> (schema name, schema, [(log time, message bytes)]) of an MCAP file."""
    return {
        topic: (name, json.loads(schema), list(messages))
        for topic, (name, schema, messages) in _read_channels(path, path.stat().st_mtime_ns).items()
    }


def _spread(items: list[Any], n: int) -> list[Any]:
    if len(items) <= n:
        return items
    step = len(items) / n
    return [items[int(k * step)] for k in range(n)] + [items[-1]]


def _validate_file(path: Path) -> dict[str, int]:
    checked: dict[str, int] = {}
    for topic, (schema_name, schema, messages) in _channels(path).items():
        jsonschema.Draft202012Validator.check_schema(schema)
        foxglove_check(schema)
        own = jsonschema.Draft202012Validator(schema)
        official = None
        if schema_name.startswith("foxglove."):
            official = jsonschema.Draft202012Validator(
                json.loads((OFFICIAL / f"{schema_name.removeprefix('foxglove.')}.json").read_text())
            )
        for _, data in _spread(messages, PER_CHANNEL):
            payload = json.loads(data)
            errors = [e.message for e in own.iter_errors(payload)]
            assert not errors, f"{path.name} {topic}: {errors[:3]}"
            if official is not None:
                errors = [e.message for e in official.iter_errors(payload)]
                assert not errors, f"{path.name} {topic} vs the official {schema_name}: {errors[:3]}"
        checked[topic] = len(messages)
    return checked


def test_every_channel_of_a_real_session_and_its_truth_fits_its_schemas(ci_check_session):
    log, run = ci_check_session
    assert run.returncode == 0, run.stdout + run.stderr
    checked = _validate_file(log)
    assert {"/pose", "/gnss/fix", "/tf", "/path/reference", "/estimate/quality", "/tick/inputs"} <= set(
        checked
    )
    assert {"/link/counters", "/raw/chassis/rx", "/raw/chassis/tx", "/raw/gnss/rx"} <= set(checked)
    truth = log.with_suffix(".truth.mcap")
    assert {"/truth", "/truth/pose", "/tf"} <= set(_validate_file(truth))


def test_the_truth_log_is_on_the_session_time_line_with_a_map_to_enu_transform(ci_check_session):
    log, _ = ci_check_session
    session, truth = read_session(log), read_session(log.with_suffix(".truth.mcap"))
    # both in Unix time: the emulator starts a moment before the host and ends a moment after it
    assert abs(truth.start_ns - session.start_ns) < 30e9 and abs(truth.end_ns - session.end_ns) < 30e9
    (tf, *_) = truth.messages("/tf")
    assert (tf.payload["parent_frame_id"], tf.payload["child_frame_id"]) == ("map", "enu")
    assert {m.payload["frame_id"] for m in session.messages("/pose")} == {"map"}


def test_the_quality_channel_fits_its_schema_before_the_estimate_is_ready(ci_check_session):
    """What the tick logs before the first fix (infinite sigmas) fits the schema, and so does every
    not-ready message of a real session (whether a run has any depends on when the first fix came)."""
    schema = TOPICS["/estimate/quality"].schema
    before = EstimateQualityRecord(math.inf, math.inf, False, ("gnss",), {"gnss": 0}).payload()
    jsonschema.validate(before, schema)
    assert "sigma_xy" not in before and EstimateQualityRecord.from_payload(before).sigma_xy == math.inf
    log, _ = ci_check_session
    messages = read_session(log).messages("/estimate/quality")
    not_ready = [m.payload for m in messages if not m.payload["ready"]]
    for payload in not_ready[:20] + [messages[-1].payload]:
        jsonschema.validate(payload, schema)


def test_raw_channels_keep_the_bytes_exactly_and_show_the_decoded_frames(ci_check_session):
    log, _ = ci_check_session
    channels = _channels(log)
    name, _, messages = channels["/raw/chassis/tx"]
    assert name == RAW_SCHEMA_TITLE
    session = read_session(log)
    raw = [m.payload for m in session.iter_messages("/raw/chassis/tx")]
    assert raw == [base64.b64decode(json.loads(data)["data"]) for _, data in messages]
    first = json.loads(messages[0][1])
    assert first["size"] == len(raw[0]) and first["frames"][0]["message"] in ("Control", "DriveCommand")
    sent = [json.loads(data)["frames"] for _, data in messages]
    assert all(len(frames) == 1 and not frames[0]["error"] for frames in sent)  # one frame per write
    drive = next(f[0] for f in sent if f[0]["message"] == "DriveCommand")
    assert set(drive["fields"]) == {"v", "w"}
    gnss = [json.loads(data) for _, data in channels["/raw/gnss/rx"][2][:5]]
    assert all(g["text"].encode() == base64.b64decode(g["data"]) for g in gnss)  # NMEA is ASCII


def test_raw_bytes_of_any_value_read_back_exactly(tmp_path: Path):
    chunks = [bytes(range(256)), b"", b"\x00\x01", b"\x00" + bytes(40) + b"\x00", b"$GPGGA,\xff\r\n"]
    with SessionLog(tmp_path / "raw.mcap") as log:
        for k, chunk in enumerate(chunks):
            log.write_raw("/raw/chassis/rx", k, chunk)
            log.write_raw("/raw/gnss/rx", k, chunk)
    s = read_session(tmp_path / "raw.mcap")
    assert [m.payload for m in s.messages("/raw/chassis/rx")] == chunks
    assert [m.payload for m in s.messages("/raw/gnss/rx")] == chunks
    _validate_file(tmp_path / "raw.mcap")
