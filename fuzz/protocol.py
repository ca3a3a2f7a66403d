"""Mutation fuzzing of both receivers: the serial FrameDecoder (then the CAN codec behind it) and the
CAN codec's ``decode`` on its own.

    python3 -m fuzz.protocol [--inputs 1000000] [--seed 1]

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

Exit code 1 when an uncaught exception or a wrong-CRC acceptance occurred. ``python3 -m fuzz``
runs these two in blocks (:func:`run_protocol`) and writes the inputs of a failing block, shrunk.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from tqdm import tqdm

from fuzz.core import FuzzResult, shrink
from protocols import codec
from protocols.codec import CODEC
from protocols.crc import crc8_autosar_bitwise, crc16_ccitt_bitwise
from protocols.errors import FrameError
from protocols.framing import FrameDecoder, encode_frame
from protocols.messages import Message

PROTOCOL_BLOCK = (
    50_000  # inputs per fuzz_serial / fuzz_can call in run_protocol (a failure is captured within one)
)

#: (message, can_id, data) of one valid frame
Frame = tuple[Message, int, bytes]
Decode = Callable[[int, bytes], tuple[Message, int]]
T = TypeVar("T")


def _bar(it: Iterable[T], progress: bool, desc: str) -> Iterable[T]:
    return tqdm(it, desc=desc, unit="frame", mininterval=1.0) if progress else it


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


def corpus(rng: np.random.Generator, n: int) -> list[Frame]:
    """Valid messages of every type with random field values, and their CAN frames."""
    specs = list(CODEC.by_type.values())
    out: list[Frame] = []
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


def mutate_bytes(rng: np.random.Generator, frame: bytes, other: bytes) -> bytes:
    b = bytearray(frame)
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


def fuzz_serial(
    rng: np.random.Generator,
    inputs: int,
    frames: list[Frame],
    *,
    decoder: FrameDecoder | None = None,
    decode: Decode | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """``inputs`` mutated serial frames through ``decoder`` (a new FrameDecoder by default), what it
    accepts through ``decode`` (the codec's by default)."""
    decoder = decoder if decoder is not None else FrameDecoder()
    decode = decode if decode is not None else codec.decode
    stats: collections.Counter[str] = collections.Counter()
    first_error = None
    t_decode = 0.0
    for k in _bar(range(inputs), progress, "serial FrameDecoder"):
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
                        decoded, _ = decode(*frame)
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


def fuzz_can(
    rng: np.random.Generator,
    inputs: int,
    frames: list[Frame],
    *,
    decode: Decode | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """``inputs`` mutated CAN payloads (and wrong ids) through ``decode`` (the codec's by default)."""
    decode = decode if decode is not None else codec.decode
    stats: collections.Counter[str] = collections.Counter()
    reasons: collections.Counter[str] = collections.Counter()
    first_error = None
    t_decode = 0.0
    ids = sorted(CODEC.by_id)
    for k in _bar(range(inputs), progress, "CAN decode"):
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
            decoded, _ = decode(mid, mutated)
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


def report(name: str, result: dict[str, Any]) -> bool:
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


# ---- in blocks, for python3 -m fuzz: the inputs of a failing block captured and shrunk ---------------


def run_protocol(name: str, inputs: int, seed: int, out: Path) -> FuzzResult:
    """:func:`fuzz_serial` (``name`` "serial") or :func:`fuzz_can` in blocks of :data:`PROTOCOL_BLOCK`;
    a failing block is run again through capturing decoders, which write the inputs that failed."""
    frames = corpus(np.random.default_rng([seed, 0]), 2000)
    total: collections.Counter[str] = collections.Counter()
    reasons: collections.Counter[str] = collections.Counter()
    decode_s, failures, block = 0.0, [], 0
    t_start = time.perf_counter()
    while block * PROTOCOL_BLOCK < inputs:
        n = min(PROTOCOL_BLOCK, inputs - block * PROTOCOL_BLOCK)
        result = _fuzz(name, np.random.default_rng([seed, 1, block]), n, frames)
        s = result["stats"]
        total.update(s)
        reasons.update(result["by_reason"])
        decode_s += result["us_per_input"] * n * 1e-6
        if s["uncaught"] or s["accepted_wrong_crc"]:
            where = f"seed {seed} block {block}"
            failures += _capture(name, np.random.default_rng([seed, 1, block]), n, frames, out, where)
        block += 1
    return FuzzResult(
        inputs=inputs,
        uncaught=total["uncaught"],
        wrong_crc=total["accepted_wrong_crc"],
        violations=0,
        accepted=total["accepted"],
        rejected=total["rejected"],
        us_decode=decode_s / max(inputs, 1) * 1e6,
        us_total=(time.perf_counter() - t_start) / max(inputs, 1) * 1e6,
        detail=dict(sorted(reasons.items())) | {k: v for k, v in total.items() if k.startswith("undetected")},
        failures=failures,
    )


def _fuzz(
    name: str,
    rng: np.random.Generator,
    n: int,
    frames: list[Frame],
    decoder: FrameDecoder | None = None,
    decode: Decode | None = None,
) -> dict[str, Any]:
    """One block, without a progress bar (one per block would flood the terminal)."""
    if name == "serial":
        return fuzz_serial(rng, n, frames, decoder=decoder, decode=decode, progress=False)
    return fuzz_can(rng, n, frames, decode=decode, progress=False)


class _CapturingDecoder(FrameDecoder):
    """A FrameDecoder that keeps every chunk it raised on or accepted a wrong-CRC frame from."""

    def __init__(self, captured: list[tuple[str, bytes]]) -> None:
        super().__init__()
        self.captured = captured

    def feed(self, chunk: bytes) -> list[tuple[int, bytes]]:
        try:
            got = super().feed(chunk)
        except Exception:
            self.captured.append((traceback.format_exc(), bytes(chunk)))
            raise
        if not set(got) <= ref_valid_frames(bytes(chunk)):
            self.captured.append(("accepted with a wrong CRC\n", bytes(chunk)))
        return got


def _capturing_decode(captured: list[tuple[str, bytes]]) -> Decode:
    """The codec's decode, keeping (as id bytes + data) every frame it raised anything but FrameError on."""

    def decode(can_id: int, data: bytes) -> tuple[Message, int]:
        try:
            return codec.decode(can_id, data)
        except FrameError:
            raise
        except Exception:
            captured.append((traceback.format_exc(), can_id.to_bytes(2, "little") + bytes(data)))
            raise

    return decode


def _capture(
    name: str, rng: np.random.Generator, n: int, frames: list[Frame], out: Path, where: str
) -> list[str]:
    captured: list[tuple[str, bytes]] = []
    _fuzz(name, rng, n, frames, decoder=_CapturingDecoder(captured), decode=_capturing_decode(captured))
    paths = []
    for k, (tb, data) in enumerate(captured[:5]):
        small = shrink(data, lambda d: protocol_fails(name, d), keep=0 if name == "serial" else 2)
        path = out / f"{name}-{where.replace(' ', '-')}-{k}.bin"
        out.mkdir(parents=True, exist_ok=True)
        path.write_bytes(small)
        kind = "the serial stream" if name == "serial" else "CAN id (2 bytes, little-endian) and data"
        path.with_suffix(".txt").write_text(
            f"{where}: {kind}, shrunk from {len(data)} to {len(small)} bytes\n{tb}"
        )
        paths.append(str(path))
    return paths


def protocol_fails(name: str, data: bytes) -> bool:
    """Whether ``data`` still breaks the serial decoder (raises, or passes a wrong CRC) or the CAN one."""
    try:
        if name == "serial":  # feed never raises, not even FrameError
            return not set(FrameDecoder().feed(data)) <= ref_valid_frames(data)
        codec.decode(int.from_bytes(data[:2], "little"), data[2:])
    except FrameError:
        return name == "serial"
    except Exception:
        return True
    return False


if __name__ == "__main__":
    sys.exit(main())
