"""The firmware's signing C code (protocols/c/orchard_sign.c), compiled with the system C compiler
(with AddressSanitizer and UBSan where available) and run against protocols/vectors/signing.json and
seeded random frames signed and verified by the Python side."""

from __future__ import annotations

import json

import numpy as np
import pytest
from c_driver import build_driver

from protocols import generate, signing, signing_vectors
from protocols.signing import Signature, SigningKey, Verifier

C_DIR = generate.C_DIR
VECTORS = json.loads(signing_vectors.PATH.read_text())


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    return build_driver(
        tmp_path_factory.mktemp("sign_c") / "sign_driver",
        ["sign_driver.c", "orchard_sign.c", "orchard_wire.c"],
        extra_flags=("-pedantic",),
    )


def _hex(data: bytes) -> str:
    return data.hex() or "-"


def test_rfc4231(driver):
    cases = VECTORS["rfc4231"]
    out = driver([f"H {_hex(bytes.fromhex(c['key']))} {_hex(bytes.fromhex(c['data']))}" for c in cases])
    assert [o[: len(c["hmac_sha256"])] for o, c in zip(out, cases)] == [c["hmac_sha256"] for c in cases]


def test_sha256_padding_boundaries(driver):
    """Message lengths around the 55/56/64-byte padding edges of SHA-256, against Python's hmac."""
    rng = np.random.default_rng(4231)
    cases = [
        (rng.bytes(int(k)), rng.bytes(n))
        for n in (0, 1, 55, 56, 57, 63, 64, 65, 119, 120, 128, 1000)
        for k in (0, 32, 64, 65)
    ]
    out = driver([f"H {_hex(k)} {_hex(d)}" for k, d in cases])
    import hashlib
    import hmac

    assert out == [hmac.digest(k, d, hashlib.sha256).hex() for k, d in cases]


def test_blocks(driver):
    cases = VECTORS["blocks"]
    out = driver(
        [f"M {c['key']} {c['key_id']} {c['timestamp']} {c['can_id']} {c['data'] or '-'}" for c in cases]
    )
    assert out == [f"{c['mac_sha256']} {c['block']}" for c in cases]


def test_block_refuses_fields_out_of_range(driver):
    key = signing_vectors.TEST_KEY.secret.hex()
    assert (
        driver([f"M {key} 1 {1 << 48} 32 -", f"M {key} 1 0 2048 -", f"M {key} 1 0 32 {'00' * 9}"])
        == ["ERR"] * 3
    )


@pytest.mark.parametrize("seq", VECTORS["sequences"], ids=lambda s: s["note"])
def test_verifier_sequences(driver, seq):
    commands = [f"I {seq['window']} {seq['tag_length']}"] + [
        f"K {k['key_id']} {k['key']} 0" for k in seq["keys"]
    ]
    for s in seq["steps"]:
        if "now" in s:
            commands.append(f"T {s['now']}")
        if "tag" in s:
            commands.append(f"V {s['can_id']} {s['data'] or '-'} {s['key_id']} {s['timestamp']} {s['tag']}")
        else:
            commands.append(f"U {s['can_id']} {s['data'] or '-'}")
    verdicts = [line for line in driver(commands) if line != "OK"]
    assert verdicts == [s["verdict"] for s in seq["steps"]]


def test_random_frames_agree_with_python(driver):
    """Seeded random frames (genuine, damaged, wrong key, repeated, reordered) verified by both sides."""
    rng = np.random.default_rng(20250601)
    keys = {1: signing_vectors.TEST_KEY, 9: signing_vectors.OTHER_KEY}
    wrong = SigningKey.from_passphrase("not the key")
    window = 50_000
    python = Verifier(keys, window=window)
    commands = [f"I {window} 8"] + [f"K {i} {k.secret.hex()} 0" for i, k in keys.items()]
    expected = []
    ts = 1_000_000
    for _ in range(1500):
        ts += int(rng.integers(-60_000, 20_000))  # mostly forward, sometimes far back
        ts = max(ts, 0)
        can_id = int(rng.integers(0, 0x800))
        data = rng.bytes(int(rng.integers(0, 9)))
        key_id = int(rng.choice([1, 9, 4]))
        key = keys.get(key_id, wrong) if rng.random() > 0.1 else wrong
        block = bytearray(signing.sign(key, key_id, ts, can_id, data))
        if rng.random() < 0.05:
            block[7 + int(rng.integers(0, 8))] ^= 1 << int(rng.integers(0, 8))
        sig = signing.parse_block(bytes(block))
        if rng.random() < 0.05:
            expected.append(python.verify(can_id, data, None).value)
            commands.append(f"U {can_id} {_hex(data)}")
            continue
        expected.append(python.verify(can_id, data, sig).value)
        commands.append(f"V {can_id} {_hex(data)} {sig.key_id} {sig.timestamp} {sig.tag.hex()}")
    verdicts = [line for line in driver(commands) if line != "OK"]
    assert verdicts == expected
    assert set(expected) == {"ok", "unsigned", "unknown_key", "bad_signature", "replayed"}  # every path ran


def test_verifier_restored_state(driver):
    key = signing_vectors.TEST_KEY
    block = signing.sign(key, 1, 5000, *signing_vectors.DRIVE)
    sig: Signature = signing.parse_block(block)
    can_id, data = signing_vectors.DRIVE
    out = driver(
        ["I 6000000 8", f"K 1 {key.secret.hex()} 5000", f"V {can_id} {data.hex()} 1 5000 {sig.tag.hex()}"]
    )
    assert out == ["OK", "OK", "replayed"]


def test_signed_frame_decode_agrees_with_python(driver):
    """Signed, unsigned and damaged serial frames decoded by the keyed C and Python receivers."""
    from protocols.errors import FrameError
    from protocols.framing import decode_signed_frame, encode_frame

    rng = np.random.default_rng(7)
    encoded_frames = []
    for _ in range(600):
        can_id, data = int(rng.integers(0, 0x800)), rng.bytes(int(rng.integers(0, 9)))
        block = signing.sign(signing_vectors.TEST_KEY, 1, int(rng.integers(0, 1 << 48)), can_id, data)
        wire = bytearray(encode_frame(can_id, data, signature=block if rng.random() < 0.7 else None)[1:-1])
        if rng.random() < 0.3 and wire:  # damage: a flipped bit, a cut, or a byte more
            choice = rng.integers(0, 3)
            if choice == 0:
                wire[int(rng.integers(0, len(wire)))] ^= 1 << int(rng.integers(0, 8))
            elif choice == 1:
                wire = wire[: int(rng.integers(1, len(wire) + 1))]
            else:
                wire.insert(int(rng.integers(0, len(wire))), int(rng.integers(1, 256)))
        if 0 in wire:
            continue  # not one frame any more
        encoded_frames.append(bytes(wire))
    expected = []
    for enc in encoded_frames:
        try:
            can_id, data, got = decode_signed_frame(enc)
            expected.append(f"OK {can_id} {data.hex() or '-'} {got.hex() if got else '-'}")
        except FrameError as err:
            expected.append(f"ERR {err.reason}")
    assert driver([f"F {e.hex()}" for e in encoded_frames]) == expected
    assert sum(e.startswith("OK") and not e.endswith(" -") for e in expected) > 300  # signed ones decoded
