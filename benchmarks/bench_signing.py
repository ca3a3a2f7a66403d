"""What signing costs per command frame: send and receive of one DriveCommand, signed and unsigned.

    python3 benchmarks/bench_signing.py [--frames N] [--rounds R]

Paths (each a full send and receive of one message, as the links do it):

* serial, unsigned (the baseline): ``codec.encode`` -> ``encode_frame`` -> ``FrameDecoder.feed``
  -> ``codec.decode``.
* serial, signed: ``Signer.sign`` (HMAC-SHA256 of the MAC input) -> ``encode_frame(signature=)``
  -> ``FrameDecoder(keyed=True).feed`` -> ``Verifier.verify`` (HMAC again, replay window) ->
  ``codec.decode``.
* CAN, unsigned: ``codec.encode`` -> ``codec.decode``.
* CAN, signed: the command and its two companions encoded, then ``CanAuthenticator.feed`` for the
  three frames (which decodes the companions and verifies) -> ``codec.decode``.

The paths run interleaved, round by round, so machine load hits them alike; medians over rounds
[us per command] and the ratio of each signed path to its unsigned baseline are printed, with the
load average the figures were taken under.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import cast

from protocols import codec
from protocols.framing import FrameDecoder, encode_frame
from protocols.link.can_auth import CanAuthenticator, companions
from protocols.messages import DriveCommand
from protocols.signing import CAN_TAG_LENGTH, Signer, Verifier, parse_block
from protocols.signing_vectors import TEST_KEY

MESSAGE = DriveCommand(0.5, -0.25)


def serial_unsigned(frames: int) -> float:
    decoder = FrameDecoder()
    t0 = time.perf_counter()
    for k in range(frames):
        for can_id, data in decoder.feed(encode_frame(*codec.encode(MESSAGE, k))):
            codec.decode(can_id, data)
    return (time.perf_counter() - t0) / frames


def serial_signed(frames: int) -> float:
    clock = iter(range(1, 10 * frames + 10))
    signer, verifier = Signer(TEST_KEY, 1, clock=lambda: next(clock)), Verifier({1: TEST_KEY})
    decoder = FrameDecoder(keyed=True)
    accepted = 0
    t0 = time.perf_counter()
    for k in range(frames):
        can_id, data = codec.encode(MESSAGE, k)
        # keyed, each frame carries its signature block (FrameDecoder.feed is annotated keyless)
        got = cast(
            list[tuple[int, bytes, bytes]],
            decoder.feed(encode_frame(can_id, data, signer.sign(can_id, data))),
        )
        for rx_id, rx_data, block in got:
            if verifier.verify(rx_id, rx_data, parse_block(block)).value == "ok":
                codec.decode(rx_id, rx_data)
                accepted += 1
    dt = time.perf_counter() - t0
    assert accepted == frames
    return dt / frames


def can_unsigned(frames: int) -> float:
    t0 = time.perf_counter()
    for k in range(frames):
        codec.decode(*codec.encode(MESSAGE, k))
    return (time.perf_counter() - t0) / frames


def can_signed(frames: int) -> float:
    clock = iter(range(1, 10 * frames + 10))
    signer = Signer(TEST_KEY, 1, clock=lambda: next(clock))
    auth = CanAuthenticator(Verifier({1: TEST_KEY}, tag_length=CAN_TAG_LENGTH))
    accepted = 0
    t0 = time.perf_counter()
    for k in range(frames):
        can_id, data = codec.encode(MESSAGE, k)
        wire = [(can_id, data)] + [codec.encode(m, k) for m in companions(signer.sign(can_id, data))]
        for frame in wire:
            released, _ = auth.feed(*frame)
            for can_id, data in released:
                codec.decode(can_id, data)
                accepted += 1
    dt = time.perf_counter() - t0
    assert accepted == frames
    return dt / frames


PATHS = {
    "serial unsigned": serial_unsigned,
    "serial signed": serial_signed,
    "CAN unsigned": can_unsigned,
    "CAN signed": can_signed,
}
BASELINE = {"serial signed": "serial unsigned", "CAN signed": "CAN unsigned"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=5000, help="commands per path per round")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    times: dict[str, list[float]] = {name: [] for name in PATHS}
    for _ in range(args.rounds):
        for name, path in PATHS.items():
            times[name].append(path(args.frames))
    med = {name: statistics.median(t) for name, t in times.items()}
    print(f"{args.frames} commands x {args.rounds} rounds; load average {os.getloadavg()[0]:.2f}")
    for name in PATHS:
        ratio = f"  {med[name] / med[BASELINE[name]]:.2f}x {BASELINE[name]}" if name in BASELINE else ""
        extra = f"  (+{(med[name] - med[BASELINE[name]]) * 1e6:.1f} us)" if name in BASELINE else ""
        print(f"{name:16s} {med[name] * 1e6:7.2f} us per command{ratio}{extra}")


if __name__ == "__main__":
    main()
