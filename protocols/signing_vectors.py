"""``protocols/vectors/signing.json``: the test vectors of frame signing (SPEC.md 4.3) for the Python
side (``protocols.signing``) and the firmware's C side (``c/orchard_sign.c``).

``python3 -m protocols.signing_vectors`` writes the file, ``--check`` reports whether it is current.
The expected values are written here by hand (the RFC 4231 digests copied from the RFC, the
verdicts of each sequence from the rules of SPEC.md 4.3); generating the file fails if the Python
side disagrees with any of them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from protocols import codec
from protocols.link.can_auth import CanAuthenticator, companions
from protocols.messages import CommandSignature, CommandTimestamp
from protocols.signing import (
    CAN_TAG_LENGTH,
    TAG_LENGTH,
    AuthVerdict,
    Signature,
    SigningKey,
    Verifier,
    full_tag,
    sign,
)

PATH = Path(__file__).with_name("vectors") / "signing.json"

#: the published test key: SHA-256 of this passphrase. Never put it on a robot.
TEST_PASSPHRASE = "orchard test key, never on a robot"
TEST_KEY = SigningKey.from_passphrase(TEST_PASSPHRASE)
OTHER_KEY = SigningKey.from_passphrase("another key")

#: RFC 4231 section 4 test cases 1..7: key, data, HMAC-SHA-256 (case 5 truncated to 128 bits)
RFC4231 = [
    ("1", b"\x0b" * 20, b"Hi There", "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"),
    (
        "2",
        b"Jefe",
        b"what do ya want for nothing?",
        "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843",
    ),
    ("3", b"\xaa" * 20, b"\xdd" * 50, "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"),
    (
        "4",
        bytes(range(1, 26)),
        b"\xcd" * 50,
        "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b",
    ),
    ("5", b"\x0c" * 20, b"Test With Truncation", "a3b6167473100ee06e0c796c2955552b"),
    (
        "6",
        b"\xaa" * 131,
        b"Test Using Larger Than Block-Size Key - Hash Key First",
        "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54",
    ),
    (
        "7",
        b"\xaa" * 131,
        b"This is a test using a larger than block-size key and a larger than block-size data. "
        b"The key needs to be hashed before being used by the HMAC algorithm.",
        "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2",
    ),
]

DRIVE = (0x020, bytes.fromhex("6b03f40106ff"))  # DriveCommand v 0.5, w -0.25, counter 3 (SPEC.md 6)
ESTOP = (0x010, bytes.fromhex("150003"))  # Control e-stop, counter 0

#: sign cases: key, key_id, timestamp, can_id, data
BLOCKS = [
    ("the SPEC.md 4.3 example: a DriveCommand", TEST_KEY, 1, 123456789, *DRIVE),
    ("a Control e-stop, key id 0, timestamp 0", TEST_KEY, 0, 0, *ESTOP),
    ("an empty payload, largest key id, id and timestamp", TEST_KEY, 255, (1 << 48) - 1, 0x7FF, b""),
    ("eight data bytes under another key", OTHER_KEY, 7, 1, 0x123, bytes(range(8))),
]


def _step(
    frame: tuple[int, bytes],
    key: SigningKey | None,
    key_id: int,
    ts: int,
    verdict: str,
    *,
    now: int | None = None,
    tag_length: int = TAG_LENGTH,
    flip: bool = False,
) -> dict[str, Any]:
    """One frame of a sequence: signed with ``key`` (None: unsigned), tag truncated, maybe damaged."""
    can_id, data = frame
    step: dict[str, Any] = {"can_id": can_id, "data": data.hex(), "verdict": verdict}
    if key is not None:
        tag = bytearray(full_tag(key, key_id, ts, can_id, data)[:tag_length])
        if flip:
            tag[0] ^= 0x01
        step.update(key_id=key_id, timestamp=ts, tag=bytes(tag).hex())
    if now is not None:
        step["now"] = now
    return step


K, K2 = TEST_KEY, OTHER_KEY
W = 1000  # [10 us] a short window for the sequences
SEQUENCES = [
    (
        "increasing timestamps are accepted; a repeat and an older one are replayed",
        W,
        TAG_LENGTH,
        {1: K},
        [
            _step(DRIVE, K, 1, 100, "ok"),
            _step(DRIVE, K, 1, 101, "ok"),
            _step(DRIVE, K, 1, 101, "replayed"),
            _step(DRIVE, K, 1, 50, "replayed"),
            _step(DRIVE, K, 1, 5000, "ok"),
        ],
    ),
    (
        "unsigned, unknown key, damaged tag, wrong key: none advances the state",
        W,
        TAG_LENGTH,
        {1: K},
        [
            _step(DRIVE, None, 0, 0, "unsigned"),
            _step(DRIVE, K, 2, 10, "unknown_key"),
            _step(DRIVE, K, 1, 10, "bad_signature", flip=True),
            _step(DRIVE, K2, 1, 10, "bad_signature"),
            _step(DRIVE, K, 1, 10, "ok"),
        ],
    ),
    (
        "a tag of the wrong length is a bad signature (no shorter truncation accepted)",
        W,
        TAG_LENGTH,
        {1: K},
        [_step(DRIVE, K, 1, 10, "bad_signature", tag_length=CAN_TAG_LENGTH), _step(DRIVE, K, 1, 10, "ok")],
    ),
    (
        "the window: an old first frame of a key is replayed once the receiver's time moved on",
        W,
        TAG_LENGTH,
        {1: K, 2: K2},
        [
            _step(ESTOP, K, 1, 10_000, "ok"),
            _step(ESTOP, K2, 2, 8_999, "replayed"),
            _step(ESTOP, K2, 2, 9_000, "ok"),
            _step(ESTOP, K2, 2, 9_001, "ok"),
        ],
    ),
    (
        "the receiver's own time (now) moves the window",
        W,
        TAG_LENGTH,
        {1: K},
        [
            _step(DRIVE, K, 1, 500, "replayed", now=2000),
            _step(DRIVE, K, 1, 1000, "ok"),
            _step(DRIVE, K, 1, 1001, "ok", now=100),
        ],
    ),
    (
        "CAN: 5-byte tags; an 8-byte one is refused",
        W,
        CAN_TAG_LENGTH,
        {3: K},
        [
            _step(DRIVE, K, 3, 7, "ok", tag_length=CAN_TAG_LENGTH),
            _step(DRIVE, K, 3, 8, "bad_signature"),
            _step(DRIVE, K, 3, 8, "ok", tag_length=CAN_TAG_LENGTH),
        ],
    ),
]


class _CanSender:
    """A signing CAN sender: each command followed by its two companions (SPEC.md 4.4), one rolling
    counter per companion id, as ``protocols.link.can_link`` writes them."""

    def __init__(self) -> None:
        self.counters = {codec.can_id_of(CommandTimestamp): 0, codec.can_id_of(CommandSignature): 0}

    def companion(self, message: CommandTimestamp | CommandSignature) -> tuple[int, bytes]:
        can_id = codec.can_id_of(type(message))
        counter = self.counters[can_id]
        self.counters[can_id] = (counter + 1) & 0xF
        return codec.encode(message, counter)

    def signed(
        self, key: SigningKey, key_id: int, ts: int, frame: tuple[int, bytes]
    ) -> list[tuple[int, bytes]]:
        stamp, signature = companions(sign(key, key_id, ts, *frame))
        return [frame, self.companion(stamp), self.companion(signature)]


def _frames(
    frames: list[tuple[int, bytes]], results: list[tuple[list[int], list[str]]]
) -> list[dict[str, Any]]:
    """Each frame with what feeding it delivers (indexes of earlier frames, in order) and counts."""
    assert len(frames) == len(results)
    return [
        {"can_id": can_id, "data": data.hex(), "delivers": delivers, "reasons": reasons}
        for (can_id, data), (delivers, reasons) in zip(frames, results, strict=True)
    ]


def _can_sequences() -> list[tuple[str, int, dict[int, SigningKey], list[dict[str, Any]]]]:
    """Signed commands on CAN as they come off the bus; the expected results are written by hand
    from the table of SPEC.md 4.4."""
    out = []
    tx = _CanSender()
    frames = tx.signed(K, 1, 100, DRIVE) + tx.signed(K, 1, 101, ESTOP)
    out.append(
        (
            "two signed commands: each delivered when its CommandSignature completes it",
            W,
            {1: K},
            _frames(frames, [([], []), ([], []), ([0], []), ([], []), ([], []), ([3], [])]),
        )
    )
    tx = _CanSender()
    frames = [DRIVE, ESTOP] + tx.signed(K, 1, 200, DRIVE)
    out.append(
        (
            "a command without companions gets its verdict (unsigned) when the next command comes",
            W,
            {1: K},
            _frames(frames, [([], []), ([], ["unsigned"]), ([], ["unsigned"]), ([], []), ([2], [])]),
        )
    )
    tx = _CanSender()
    signed = tx.signed(K, 1, 300, DRIVE)
    frames = [signed[1], signed[2], signed[0]]
    out.append(
        (
            "companions with no command before them are orphans; the command then waits",
            W,
            {1: K},
            _frames(frames, [([], ["orphan_signature"]), ([], ["orphan_signature"]), ([], [])]),
        )
    )
    tx = _CanSender()
    signed = tx.signed(K, 1, 400, DRIVE)
    frames = [signed[0], signed[2]] + tx.signed(K, 1, 401, DRIVE)
    out.append(
        (
            "a signature without its timestamp: orphan, and the command is dropped without a verdict",
            W,
            {1: K},
            _frames(frames, [([], []), ([], ["orphan_signature"]), ([], []), ([], []), ([2], [])]),
        )
    )
    tx = _CanSender()
    signed = tx.signed(K, 1, 500, DRIVE)
    damaged = (signed[1][0], bytes([signed[1][1][0] ^ 0x01]) + signed[1][1][1:])
    frames = [signed[0], damaged, signed[2]]
    out.append(
        (
            "a companion failing its CRC-8 is counted by its E2E reason; the signature is then an orphan",
            W,
            {1: K},
            _frames(frames, [([], []), ([], ["e2e_crc"]), ([], ["orphan_signature"])]),
        )
    )
    tx = _CanSender()
    frames = tx.signed(K, 1, 600, DRIVE) + tx.signed(K, 1, 600, DRIVE) + tx.signed(K2, 1, 601, DRIVE)
    frames += tx.signed(K, 2, 602, DRIVE) + tx.signed(K, 1, 602, DRIVE)
    out.append(
        (
            "replayed, bad signature (another key) and unknown key id, each at its CommandSignature",
            W,
            {1: K},
            _frames(
                frames,
                [([], []), ([], []), ([0], [])]
                + [([], []), ([], []), ([], ["replayed"])]
                + [([], []), ([], []), ([], ["bad_signature"])]
                + [([], []), ([], []), ([], ["unknown_key"])]
                + [([], []), ([], []), ([12], [])],
            ),
        )
    )
    return out


def _signature(step: dict[str, Any]) -> Signature | None:
    if "tag" not in step:
        return None
    return Signature(step["key_id"], step["timestamp"], bytes.fromhex(step["tag"]))


def document() -> dict[str, Any]:
    """The JSON document; raises AssertionError if the Python side disagrees with a hand-written value."""
    rfc = []
    for name, key, data, digest in RFC4231:
        import hashlib
        import hmac

        got = hmac.digest(key, data, hashlib.sha256).hex()[: len(digest)]
        assert got == digest, f"RFC 4231 case {name}: {got} != {digest}"
        rfc.append({"case": name, "key": key.hex(), "data": data.hex(), "hmac_sha256": digest})
    blocks = []
    for note, signing_key, key_id, ts, can_id, data in BLOCKS:
        blocks.append(
            {
                "note": note,
                "key": signing_key.secret.hex(),
                "key_id": key_id,
                "timestamp": ts,
                "can_id": can_id,
                "data": data.hex(),
                "mac_sha256": full_tag(signing_key, key_id, ts, can_id, data).hex(),
                "block": sign(signing_key, key_id, ts, can_id, data).hex(),
            }
        )
    sequences = []
    for note, window, tag_length, keys, steps in SEQUENCES:
        v = Verifier(keys, window=window, tag_length=tag_length)
        for i, step in enumerate(steps):
            got = v.verify(
                step["can_id"], bytes.fromhex(step["data"]), _signature(step), step.get("now")
            ).value
            assert got == step["verdict"], f"{note}, step {i}: {got} != {step['verdict']}"
        sequences.append(
            {
                "note": note,
                "window": window,
                "tag_length": tag_length,
                "keys": [{"key_id": i, "key": k.secret.hex()} for i, k in keys.items()],
                "steps": steps,
            }
        )
    can_sequences = []
    for note, window, keys, frames in _can_sequences():
        auth = CanAuthenticator(Verifier(keys, window=window, tag_length=CAN_TAG_LENGTH))
        delivered: list[tuple[int, bytes]] = [(f["can_id"], bytes.fromhex(f["data"])) for f in frames]
        for i, f in enumerate(frames):
            released, reasons = auth.feed(f["can_id"], bytes.fromhex(f["data"]))
            want = [delivered[j] for j in f["delivers"]]
            assert (released, reasons) == (want, f["reasons"]), f"{note}, frame {i}: {released} {reasons}"
        can_sequences.append(
            {
                "note": note,
                "window": window,
                "tag_length": CAN_TAG_LENGTH,
                "keys": [{"key_id": i, "key": k.secret.hex()} for i, k in keys.items()],
                "frames": frames,
            }
        )
    return {
        "description": "Frame signing (SPEC.md 4.3): RFC 4231 HMAC-SHA256 cases; signature blocks of frames; "
        "verifier sequences with the verdict of each frame; CAN sequences (SPEC.md 4.4): frames off the "
        "bus, each with the earlier frames it delivers (indexes) and the rejection reasons it counts.",
        "test_key": {
            "passphrase": TEST_PASSPHRASE,
            "key": TEST_KEY.secret.hex(),
            "derivation": "SHA-256 of the passphrase; published: never on a robot",
        },
        "verdicts": [v.value for v in AuthVerdict],
        "rfc4231": rfc,
        "blocks": blocks,
        "sequences": sequences,
        "can_sequences": can_sequences,
    }


def text() -> str:
    return json.dumps(document(), indent=1) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python3 -m protocols.signing_vectors", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--check", action="store_true", help="only report whether the file is current; exit 1 if not"
    )
    args = parser.parse_args(argv)
    if args.check:
        current = PATH.exists() and PATH.read_text() == text()
        print(f"{PATH.name}: {'current' if current else 'out of date'}")
        return 0 if current else 1
    PATH.write_text(text())
    print(f"wrote {PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
