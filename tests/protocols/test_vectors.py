"""The JSON vectors of protocols/vectors/ against the Python codec, framing and E2E tracker, and the
committed vectors against what the DBC produces now."""

from __future__ import annotations

import json
from typing import Any

import pytest

from protocols import codec, generate
from protocols.codec import CODEC
from protocols.crc import crc8_autosar, crc16_ccitt
from protocols.e2e import E2ETracker
from protocols.errors import FrameError
from protocols.framing import FrameDecoder, encode_frame
from protocols.messages import Message, Status

VECTORS = generate.VECTORS_DIR


def load(name: str) -> dict:
    return json.loads((VECTORS / name).read_text())


MESSAGES = load("messages.json")
CAN_INVALID = load("can_invalid.json")
SERIAL_INVALID = load("serial_invalid.json")
E2E = load("e2e_sequences.json")


def build(name: str, fields: dict[str, Any]) -> Message:
    spec = next(s for s in CODEC.by_type.values() if s.name == name)
    return spec.cls(
        **{f.name: (f.kind(fields[f.name]) if f.kind is not float else fields[f.name]) for f in spec.fields}
    )


def test_vectors_cover_every_message_and_reason():
    assert {c["message"] for c in MESSAGES["cases"]} == {s.name for s in CODEC.by_type.values()}
    assert {c["reason"] for c in CAN_INVALID["cases"]} == {"unknown_id", "length", "e2e_crc", "range"}
    reasons = {r for c in SERIAL_INVALID["cases"] for r in c["rejected"]}
    assert reasons == {"cobs", "short", "long", "crc", "flags", "can_id", "length", "signed"}
    assert any("saturated" in c["note"] for c in MESSAGES["cases"])


def test_protocol_identity_and_crc_check_values():
    assert MESSAGES["protocol"] == {
        "major": codec.PROTOCOL_MAJOR,
        "minor": codec.PROTOCOL_MINOR,
        "fingerprint": codec.FINGERPRINT,
    }
    check = MESSAGES["crc_check"]
    data = bytes.fromhex(check["input"])
    assert (
        (crc8_autosar(data), crc16_ccitt(data))
        == (check["crc8_autosar"], check["crc16_ccitt_false"])
        == (0xDF, 0x29B1)
    )


@pytest.mark.parametrize("case", MESSAGES["cases"], ids=lambda c: f"{c['message']}-{c['note']}")
def test_message_vector(case):
    message = build(case["message"], case["fields"])
    data = bytes.fromhex(case["data"])
    assert codec.encode(message, case["counter"]) == (case["can_id"], data)
    assert encode_frame(case["can_id"], data).hex() == case["frame"]
    decoded, counter = codec.decode(case["can_id"], data)
    assert decoded == build(case["message"], case["decoded"]) and counter == case["counter"]
    d = FrameDecoder()
    assert d.feed(bytes.fromhex(case["frame"])) == [(case["can_id"], data)]


@pytest.mark.parametrize("case", MESSAGES["previous_minor"], ids=lambda c: c["note"])
def test_previous_minor_vector(case):
    """A 1.1 chassis' 7-byte Status decodes, command age not known (SPEC.md 8.4), on both codecs."""
    data = bytes.fromhex(case["data"])
    want = (build(case["message"], case["decoded"]), case["counter"])
    assert codec.decode(case["can_id"], data) == want == codec.reference_decode(case["can_id"], data)
    assert isinstance(want[0], Status) and want[0].known_age() is None
    assert FrameDecoder().feed(bytes.fromhex(case["frame"])) == [(case["can_id"], data)]


def test_previous_minor_vectors_cover_every_shortened_message():
    assert {c["message"] for c in MESSAGES["previous_minor"]} == {"Status"}
    assert all(len(bytes.fromhex(c["data"])) == 7 for c in MESSAGES["previous_minor"])


@pytest.mark.parametrize("case", CAN_INVALID["cases"], ids=lambda c: c["name"])
def test_invalid_can_vector(case):
    with pytest.raises(FrameError) as err:
        codec.decode(case["can_id"], bytes.fromhex(case["data"]))
    assert err.value.reason == case["reason"]


@pytest.mark.parametrize("case", SERIAL_INVALID["cases"], ids=lambda c: c["name"])
@pytest.mark.parametrize("chunk", [None, 1, 7])
def test_serial_stream_vector(case, chunk):
    stream = bytes.fromhex(case["stream"])
    d = FrameDecoder()
    step = chunk or len(stream)
    got = [f for i in range(0, len(stream), step) for f in d.feed(stream[i : i + step])]
    assert got == [(f["can_id"], bytes.fromhex(f["data"])) for f in case["frames"]]
    assert dict(d.rejected) == case["rejected"]


@pytest.mark.parametrize("case", E2E["cases"], ids=lambda c: c["name"])
def test_e2e_sequence_vector(case):
    t = E2ETracker(max_delta=case["max_delta"])
    assert [t.check(0x110, c).value for c in case["counters"]] == case["verdicts"]


def test_committed_vectors_are_what_the_dbc_produces():
    for name, text in generate.vector_files().items():
        assert (VECTORS / name).read_text() == text, f"{name} is stale: run python3 -m protocols.generate"
