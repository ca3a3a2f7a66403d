"""The firmware C code (cantools-generated orchard.c, generated orchard_messages.c, hand-written
orchard_wire.c), compiled with the system C compiler and run against the same JSON vectors as the
Python codec, plus seeded random streams decoded by both sides; and the committed generated C code
against what the DBC produces now."""

from __future__ import annotations

import json
import re

import cantools
import numpy as np
import pytest
from c_driver import build_driver

from protocols import codec, generate
from protocols.codec import CODEC
from protocols.framing import FrameDecoder, cobs_encode, encode_frame

C_DIR = generate.C_DIR
SOURCES = ["vector_driver.c", "orchard_messages.c", "orchard_wire.c", "orchard.c"]
VECTORS = {
    n: json.loads((generate.VECTORS_DIR / n).read_text())
    for n in ("messages.json", "can_invalid.json", "serial_invalid.json", "e2e_sequences.json")
}


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    """A function running driver commands (one per line) and returning its output lines."""
    run_driver = build_driver(tmp_path_factory.mktemp("c_code") / "vector_driver", SOURCES, libs=("-lm",))

    def run(commands: list[str]) -> list[str]:
        lines = run_driver(commands)
        assert lines[0] == f"VERSION {codec.PROTOCOL_MAJOR} {codec.PROTOCOL_MINOR} {codec.FINGERPRINT}"
        return lines[1:]

    return run


def _spec(name: str):
    return next(s for s in CODEC.by_type.values() if s.name == name)


def _encode_cmd(name: str, counter: int, fields: dict) -> str:
    return f"E {name} {counter} " + " ".join(repr(float(fields[f.name])) for f in _spec(name).fields)


def _parse_stream_output(lines: list[str]) -> list[tuple[list[tuple[int, bytes]], dict[str, int]]]:
    results: list[tuple[list[tuple[int, bytes]], dict[str, int]]] = []
    frames: list[tuple[int, bytes]] = []
    rejected: dict[str, int] = {}
    for line in lines:
        if line == "END":
            results.append((frames, rejected))
            frames, rejected = [], {}
        elif line.startswith("F "):
            _, can_id, data = line.split()
            frames.append((int(can_id), b"" if data == "-" else bytes.fromhex(data)))
        else:
            reason = line.split()[1]
            rejected[reason] = rejected.get(reason, 0) + 1
    return results


def test_message_vectors_encode_and_decode_in_c(driver):
    cases = VECTORS["messages.json"]["cases"]
    enc = driver([_encode_cmd(c["message"], c["counter"], c["fields"]) for c in cases])
    dec = driver([f"D {c['can_id']} {c['data']}" for c in cases])
    for case, e, d in zip(cases, enc, dec, strict=True):
        assert e == f"OK {case['can_id']} {case['data']} {case['frame']}", case["note"]
        values = [float(v) for v in d.split()[2:]]
        assert d.split()[:2] == ["OK", str(case["counter"])]
        assert values == [float(case["decoded"][f.name]) for f in _spec(case["message"]).fields], case["note"]


def test_previous_minor_vectors_decode_in_c(driver):
    """A 1.1 chassis' 7-byte Status: the C decoder reads it as Python does (SPEC.md 8.4)."""
    cases = VECTORS["messages.json"]["previous_minor"]
    assert cases
    for case, d in zip(cases, driver([f"D {c['can_id']} {c['data']}" for c in cases]), strict=True):
        assert d.split()[:2] == ["OK", str(case["counter"])]
        values = [float(v) for v in d.split()[2:]]
        assert values == [float(case["decoded"][f.name]) for f in _spec(case["message"]).fields], case["note"]


def test_invalid_can_vectors_are_rejected_in_c_with_the_same_reason(driver):
    cases = VECTORS["can_invalid.json"]["cases"]
    out = driver([f"D {c['can_id']} {c['data'] or '-'}" for c in cases])
    assert out == [f"ERR {c['reason']}" for c in cases]


def test_serial_stream_vectors_in_c(driver):
    cases = VECTORS["serial_invalid.json"]["cases"]
    results = _parse_stream_output(driver([f"S {c['stream']}" for c in cases]))
    for case, (frames, rejected) in zip(cases, results, strict=True):
        assert frames == [(f["can_id"], bytes.fromhex(f["data"])) for f in case["frames"]], case["name"]
        assert rejected == case["rejected"], case["name"]


def test_e2e_sequence_vectors_in_c(driver):
    cases = VECTORS["e2e_sequences.json"]["cases"]
    out = driver([f"Q {c['max_delta']} " + " ".join(map(str, c["counters"])) for c in cases])
    assert out == [" ".join(c["verdicts"]) for c in cases]


def test_crc_check_values_in_c(driver):
    check = VECTORS["messages.json"]["crc_check"]
    assert driver([f"C {check['input']}"]) == [f"{check['crc8_autosar']} {check['crc16_ccitt_false']}"]


def test_non_finite_values_are_refused_in_c(driver):
    assert driver(["E DriveCommand 0 nan 0", "E DriveCommand 0 0 inf"]) == ["ERR range", "ERR range"]


def test_random_messages_agree_between_c_and_python(driver):
    rng = np.random.default_rng(20261212)
    cases = []
    for _ in range(400):
        spec = list(CODEC.by_type.values())[rng.integers(len(CODEC.by_type))]
        fields = {}
        for f in spec.fields:
            if f.kind is float:
                span = f.maximum - f.minimum
                fields[f.name] = float(rng.uniform(f.minimum - 0.2 * span, f.maximum + 0.2 * span))
            else:
                fields[f.name] = int(rng.integers(f.raw_min, f.raw_max + 1))
        cases.append((spec, int(rng.integers(16)), fields))
    out = driver([_encode_cmd(s.name, c, f) for s, c, f in cases])
    for (spec, counter, fields), line in zip(cases, out, strict=True):
        msg = spec.cls(
            **{f.name: f.kind(fields[f.name]) if f.kind is not float else fields[f.name] for f in spec.fields}
        )
        can_id, data = codec.encode(msg, counter)
        assert line == f"OK {can_id} {data.hex()} {encode_frame(can_id, data).hex()}", (spec.name, fields)


def test_random_streams_decode_alike_in_c_and_python(driver):
    """Valid frames, damaged frames and noise, seeded: both receivers return the same frames and
    count the same rejections."""
    rng = np.random.default_rng(7)
    streams = []
    for _ in range(300):
        parts = []
        for _ in range(int(rng.integers(1, 8))):
            frame = bytearray(encode_frame(int(rng.integers(0x800)), rng.bytes(int(rng.integers(9)))))
            kind = rng.integers(5)
            if kind == 1:
                frame[rng.integers(1, len(frame) - 1)] ^= 1 << int(rng.integers(8))
            elif kind == 2:
                frame = frame[: int(rng.integers(1, len(frame)))]
            elif kind == 3:
                frame = bytearray(b"\x00" + cobs_encode(rng.bytes(int(rng.integers(1, 40)))) + b"\x00")
            parts.append(bytes(frame))
            if rng.random() < 0.3:
                parts.append(rng.bytes(int(rng.integers(1, 50))))
        streams.append(b"".join(parts))
    results = _parse_stream_output(driver([f"S {s.hex()}" for s in streams]))
    for stream, (frames, rejected) in zip(streams, results, strict=True):
        d = FrameDecoder()
        assert d.feed(stream) == frames
        assert dict(d.rejected) == rejected


def _committed_cantools_version() -> str | None:
    m = re.search(r"generated by cantools version (\S+?)\.\n", (C_DIR / "orchard.h").read_text())
    return m.group(1) if m else None


def test_committed_generated_c_code_is_what_the_dbc_produces():
    committed = _committed_cantools_version()
    if committed != cantools.__version__:
        pytest.skip(f"committed C code is from cantools {committed}, this machine has {cantools.__version__}")
    for name, text in generate.c_sources().items():
        assert (C_DIR / name).read_text() == text, (
            f"protocols/c/{name} is stale: run python3 -m protocols.generate"
        )


def test_generate_check_reports_stale_files(tmp_path, monkeypatch):
    monkeypatch.setattr(generate, "VECTORS_DIR", tmp_path)
    stale = generate.stale_files()
    assert {p.name for p in stale} == set(generate.vector_files())
