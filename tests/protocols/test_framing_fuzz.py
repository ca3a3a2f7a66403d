"""A small, in-suite version of fuzz/protocol.py: hypothesis drives the same mutators and
oracles, so both receivers are fuzzed on every test run (the standalone script does 10^6 inputs)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fuzz import protocol as fuzz
from protocols import codec
from protocols.crc import crc8_autosar_bitwise
from protocols.errors import FrameError
from protocols.framing import FrameDecoder, encode_frame

FRAMES = fuzz.corpus(np.random.default_rng(3), 200)


@settings(max_examples=200)
@given(st.integers(0, len(FRAMES) - 1), st.integers(0, 2**32 - 1), st.integers(1, 4))
def test_mutated_serial_frames_never_raise_and_only_valid_crcs_pass(index, seed, rounds):
    rng = np.random.default_rng(seed)
    _, can_id, data = FRAMES[index]
    wire = encode_frame(can_id, data)
    for _ in range(rounds):  # mutations stack
        wire = fuzz.mutate_bytes(rng, wire, encode_frame(*FRAMES[(index + 1) % len(FRAMES)][1:]))
    d = FrameDecoder()
    got = d.feed(wire + b"\x00")
    assert set(got) <= fuzz.ref_valid_frames(wire + b"\x00")
    assert d.accepted == len(got)
    for frame in got:
        try:
            codec.decode(*frame)
        except FrameError:
            pass


@settings(max_examples=200)
@given(st.integers(0, 0x7FF), st.binary(max_size=12))
def test_arbitrary_can_frames_decode_or_raise_frame_error(can_id, data):
    try:
        codec.decode(can_id, data)
    except FrameError as err:
        assert err.reason in {"unknown_id", "length", "e2e_crc", "range"}
    else:
        assert crc8_autosar_bitwise(can_id.to_bytes(2, "little") + data[1:]) == data[0]


@settings(max_examples=300)
@given(st.binary(max_size=300))
def test_arbitrary_bytes_never_raise_in_the_serial_decoder(stream):
    d = FrameDecoder()
    got = d.feed(stream)
    assert set(got) <= fuzz.ref_valid_frames(stream)


def test_the_standalone_fuzzer_runs_clean_on_a_few_inputs():
    rng = np.random.default_rng(11)
    for result in (fuzz.fuzz_serial(rng, 1000, FRAMES), fuzz.fuzz_can(rng, 1000, FRAMES)):
        s = result["stats"]
        assert s["inputs"] == 1000 and s["uncaught"] == 0 and s["accepted_wrong_crc"] == 0
        assert s["rejected"] > 300
