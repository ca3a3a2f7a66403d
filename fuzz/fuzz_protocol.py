"""Mutation fuzzing of both receivers: the serial FrameDecoder (then the CAN codec behind it) and the
CAN codec's ``decode`` on its own.

    python3 fuzz/fuzz_protocol.py [--inputs 1000000] [--seed 1]

Every input is a valid frame mutated one of several ways (bit flips, byte replacement, truncation,
insertion, deletion, splices of two frames, pure noise; for CAN also wrong lengths and ids). For
each decoder it reports:

* inputs tried and time per input (decoder calls only);
* uncaught exceptions: anything but ``FrameError`` escaping ``decode``, anything at all escaping
  ``FrameDecoder.feed`` (which must never raise) -- must be 0;
* accepted with a wrong CRC: an accepted frame whose CRC, recomputed by an independent bitwise
  implementation over the received bytes, does not match -- must be 0;
* undetected corruptions: accepted frames that differ from the frame before mutation, i.e. errors
  the CRC cannot see (expected about 2^-16 of heavily mutated serial frames and 2^-8 of CAN
  payloads, before the range checks), and what is left after the E2E CRC-8 behind the serial CRC.

Exit code 1 when an uncaught exception or a wrong-CRC acceptance occurred.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
import traceback

import numpy as np
from tqdm import tqdm

from protocols import codec
from protocols.codec import CODEC
from protocols.crc import crc8_autosar_bitwise, crc16_ccitt_bitwise
from protocols.errors import FrameError
from protocols.framing import FrameDecoder, encode_frame


def ref_cobs_decode(enc: bytes) -> bytes | None:
    out, i = bytearray(), 0
    while i < len(enc):
        code = enc[i]
        if code == 0 or i + code > len(enc):
            return None
        out += enc[i + 1 : i + code]
        i += code
        if code < 0xFF and i < len(enc):
            out.append(0)
    return bytes(out)


def ref_valid_frames(stream: bytes) -> set[tuple[int, bytes]]:
    """Every (can_id, data) in ``stream`` whose CRC-16 is right, by the reference implementations."""
    valid = set()
    for part in stream.split(b"\x00"):
        body = ref_cobs_decode(part)
        if (
            body is not None
            and len(body) >= 5
            and crc16_ccitt_bitwise(body[:-2]) == int.from_bytes(body[-2:], "little")
        ):
            valid.add((body[1] | body[2] << 8, body[3:-2]))
    return valid


def corpus(rng: np.random.Generator, n: int) -> list:
    """Valid messages of every type with random field values, and their CAN frames."""
    specs = list(CODEC.by_type.values())
    out = []
    for _ in range(n):
        spec = specs[rng.integers(len(specs))]
        values = [
            float(rng.uniform(f.minimum, f.maximum))
            if f.kind is float
            else f.kind(int(rng.integers(f.raw_min, f.raw_max + 1)))
            for f in spec.fields
        ]
        message = spec.cls(*values)
        can_id, data = codec.encode(message, int(rng.integers(16)))
        out.append((message, can_id, data))
    return out


def mutate_bytes(rng: np.random.Generator, b: bytes, other: bytes) -> bytes:
    b = bytearray(b)
    kind = int(rng.integers(8))
    if kind == 0 and b:  # one bit flip
        i = int(rng.integers(len(b) * 8))
        b[i // 8] ^= 1 << (i % 8)
    elif kind == 1 and b:  # 2..6 bit flips
        for i in rng.integers(len(b) * 8, size=int(rng.integers(2, 7))):
            b[int(i) // 8] ^= 1 << (int(i) % 8)
    elif kind == 2 and b:  # 1..3 bytes replaced
        for i in rng.integers(len(b), size=int(rng.integers(1, 4))):
            b[int(i)] = int(rng.integers(256))
    elif kind == 3 and b:  # truncated
        del b[int(rng.integers(len(b))) :]
    elif kind == 4:  # bytes inserted
        i = int(rng.integers(len(b) + 1))
        b[i:i] = rng.bytes(int(rng.integers(1, 6)))
    elif kind == 5 and b:  # bytes deleted
        i = int(rng.integers(len(b)))
        del b[i : i + int(rng.integers(1, 4))]
    elif kind == 6:  # spliced with another frame
        b = b[: int(rng.integers(len(b) + 1))] + bytearray(other[int(rng.integers(len(other) + 1)) :])
    else:  # pure noise
        b = bytearray(rng.bytes(int(rng.integers(1, 40))))
    return bytes(b)


def fuzz_serial(rng: np.random.Generator, inputs: int, frames: list) -> dict:
    decoder = FrameDecoder()
    stats = collections.Counter()
    first_error = None
    t_decode = 0.0
    for k in tqdm(range(inputs), desc="serial FrameDecoder", unit="frame", mininterval=1.0):
        message, can_id, data = frames[k % len(frames)]
        original = encode_frame(can_id, data)
        other = frames[(k * 7 + 3) % len(frames)]
        mutated = mutate_bytes(rng, original, encode_frame(other[1], other[2]))
        intact = {(can_id, data), (other[1], other[2])}  # a splice may carry the other frame whole
        stream = mutated + b"\x00"
        decoder.reset()
        t0 = time.perf_counter()
        try:
            got = decoder.feed(stream)
        except Exception:
            stats["uncaught"] += 1
            first_error = first_error or traceback.format_exc()
            continue
        t_decode += time.perf_counter() - t0
        if got:
            valid = ref_valid_frames(stream)
            for frame in got:
                stats["accepted"] += 1
                if frame not in valid:
                    stats["accepted_wrong_crc"] += 1
                elif frame not in intact:
                    stats["undetected_by_crc16"] += 1
                    try:
                        decoded, _ = codec.decode(*frame)
                    except FrameError:
                        continue
                    stats["undetected_after_e2e"] += 1
                    if type(decoded) is type(message):
                        stats["undetected_same_type"] += 1
    stats["inputs"] = inputs
    stats["rejected"] = sum(decoder.rejected.values())
    return {
        "stats": stats,
        "by_reason": dict(decoder.rejected),
        "us_per_input": t_decode / inputs * 1e6,
        "first_error": first_error,
    }


def fuzz_can(rng: np.random.Generator, inputs: int, frames: list) -> dict:
    stats = collections.Counter()
    reasons = collections.Counter()
    first_error = None
    t_decode = 0.0
    ids = sorted(CODEC.by_id)
    for k in tqdm(range(inputs), desc="CAN decode", unit="frame", mininterval=1.0):
        message, can_id, data = frames[k % len(frames)]
        kind = int(rng.integers(10))
        mid = can_id
        if kind == 8:  # another known id, same bytes
            mid = ids[int(rng.integers(len(ids)))]
        elif kind == 9:  # any 11-bit id
            mid = int(rng.integers(0x800))
        mutated = data if kind >= 8 else mutate_bytes(rng, data, frames[(k * 7 + 3) % len(frames)][2])
        mutated = mutated[:8]
        t0 = time.perf_counter()
        try:
            decoded, _ = codec.decode(mid, mutated)
        except FrameError as err:
            t_decode += time.perf_counter() - t0
            reasons[err.reason] += 1
            continue
        except Exception:
            stats["uncaught"] += 1
            first_error = first_error or traceback.format_exc()
            continue
        t_decode += time.perf_counter() - t0
        stats["accepted"] += 1
        if crc8_autosar_bitwise(mid.to_bytes(2, "little") + mutated[1:]) != mutated[0]:
            stats["accepted_wrong_crc"] += 1
        elif (mid, mutated) != (can_id, data):
            stats["undetected_by_crc8"] += 1
    stats["inputs"] = inputs
    stats["rejected"] = sum(reasons.values())
    return {
        "stats": stats,
        "by_reason": dict(reasons),
        "us_per_input": t_decode / inputs * 1e6,
        "first_error": first_error,
    }


def report(name: str, result: dict) -> bool:
    s = result["stats"]
    print(f"{name}: {s['inputs']} inputs, {result['us_per_input']:.2f} us per input (decoder only)")
    print(f"  uncaught exceptions: {s['uncaught']}; accepted with a wrong CRC: {s['accepted_wrong_crc']}")
    print(
        f"  accepted {s['accepted']}, rejected {s['rejected']}: {dict(sorted(result['by_reason'].items()))}"
    )
    extra = {k: v for k, v in s.items() if k.startswith("undetected")}
    print(f"  undetected corruptions: {extra or 0}")
    if result["first_error"]:
        print(result["first_error"])
    return s["uncaught"] == 0 and s["accepted_wrong_crc"] == 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--inputs", type=int, default=1_000_000, help="mutated frames per decoder")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    frames = corpus(rng, 2000)
    ok = report("serial FrameDecoder (+ CAN codec behind it)", fuzz_serial(rng, args.inputs, frames))
    ok &= report("CAN codec decode", fuzz_can(rng, args.inputs, frames))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
