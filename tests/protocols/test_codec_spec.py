"""SPEC.md against the DBC and the codec: the signal table and the worked examples must not drift."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from protocols import codec
from protocols.codec import CODEC
from protocols.framing import encode_frame
from protocols.messages import ChassisMode, Control, ControlAction, DriveCommand, FaultBits, Imu, Status

SPEC = (Path(codec.__file__).parent / "SPEC.md").read_text()
ROW = re.compile(
    r"^\| `(\w+)`\s+\| `(\w+)`\s+\| (\d+)\.\.(\d+)\s+\| (u?int)(\d+)\s+\| ([\d.]+)\s+\| (\S+)\s+\|"
    r" (\S+) ?\.\. ?(\S+)\s+\|",
    re.M,
)


def _number(text: str) -> float:
    return 2.0**32 - 1 if text == "2^32-1" else float(text)


def test_the_signal_table_matches_the_dbc():
    rows = ROW.findall(SPEC)
    documented = set()
    for msg, sig, lo_bit, hi_bit, kind, bits, scale, unit, lo, hi in rows:
        s = CODEC.db.get_message_by_name(msg).get_signal_by_name(sig)
        assert (s.start, s.start + s.length - 1) == (int(lo_bit), int(hi_bit)), (msg, sig)
        assert (s.is_signed, s.length) == (kind == "int", int(bits)), (msg, sig)
        assert float(s.scale) == float(scale) and (s.unit or "-") == unit, (msg, sig)
        assert (float(s.minimum), float(s.maximum)) == (_number(lo), _number(hi)), (msg, sig)
        documented.add((msg, sig))
    every = {(s.name, f.name) for s in CODEC.by_type.values() for f in s.fields}
    assert documented == every


@pytest.mark.parametrize(
    "message, counter",
    [
        (DriveCommand(0.5, -0.25), 3),
        (Status(ChassisMode.ENABLED, FaultBits.WATCHDOG | FaultBits.MOTOR, 25.17, 7, 0.004), 9),
        (Imu(0.1, 0.81, -0.2), 12),
        (Control(ControlAction.ESTOP), 0),
    ],
)
def test_the_worked_examples_are_what_the_codec_sends(message, counter):
    can_id, data = codec.encode(message, counter)
    assert data.hex(" ") in SPEC
    assert encode_frame(can_id, data).hex(" ") in SPEC


def test_the_worked_status_of_a_1_1_chassis_reads_with_its_age_unknown():
    """SPEC.md 6 and 8.4: the 7-byte payload of the worked Status, as a 1.1 chassis sends it."""
    assert "payload\n`6f 09 01 05 d5 09 07` (7 bytes)" in SPEC
    message, counter = codec.decode(0x130, bytes.fromhex("6f 09 01 05 d5 09 07"))
    assert isinstance(message, Status)
    assert counter == 9 and message.known_age() is None
    assert message == Status(ChassisMode.ENABLED, FaultBits.WATCHDOG | FaultBits.MOTOR, 25.17, 7)


def test_the_previous_minor_fingerprint_is_1_1s():
    """The 1.1 fingerprint SPEC.md 5 names is what the 1.2 DBC cut back to MinLength hashes to, and
    the handshake accepts it from a 1.1 chassis only."""
    from protocols.errors import FingerprintMismatch
    from protocols.messages import Version

    assert codec.CODEC.previous_fingerprint == 0x4D4E393C and "had **0x4D4E393C**" in SPEC
    codec.check_version(Version(1, 1, 0x4D4E393C))
    codec.check_version(Version(1, 2, codec.FINGERPRINT))
    for bad in (Version(1, 2, 0x4D4E393C), Version(1, 0, 0x4D4E393C), Version(2, 1, 0x4D4E393C)):
        with pytest.raises(FingerprintMismatch):
            codec.check_version(bad)
