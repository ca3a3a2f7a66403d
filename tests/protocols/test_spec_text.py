"""SPEC.md's normative figures, checked against the code they describe: the fingerprint's canonical
text (section 5), the chassis mode table and watchdog (section 8, against emulator/firmware.py), and
the CAN sequences of signed commands (section 4.4, vectors/signing.json, through the link's own
CanAuthenticator)."""

from __future__ import annotations

import hashlib
import json
import re
import types
from pathlib import Path

import pytest

from emulator.config import FirmwareConfig
from emulator.firmware import Firmware, Limits
from protocols import codec
from protocols.link.can_auth import CanAuthenticator
from protocols.messages import (
    ChassisMode,
    Control,
    ControlAction,
    DriveCommand,
    FaultBits,
    Heartbeat,
    Message,
    Status,
)
from protocols.signing import SigningKey, Verifier
from protocols.signing_vectors import PATH as SIGNING_VECTORS

SPEC = (Path(codec.__file__).with_name("SPEC.md")).read_text()


def _section(title: str) -> str:
    start = SPEC.index(title)
    end = SPEC.find("\n## ", start + 1)
    return SPEC[start : end if end > 0 else len(SPEC)]


# ---- section 5: the canonical text ---------------------------------------------------------------


def test_the_worked_canonical_text_is_what_the_code_hashes():
    sec = _section("## 5. Version handshake and fingerprint")
    (text,) = re.findall(r"```\n(\[\[16,false,\"Control\".*)\n```", sec)
    control = [m for m in codec.CODEC.db.messages if m.name == "Control"]
    assert codec.canonical_layout(types.SimpleNamespace(messages=control)) == text
    raw = text.encode("utf-8")
    assert f"({len(raw)} bytes, one line)" in sec
    digest = hashlib.sha256(raw).hexdigest()
    assert f"SHA-256 `{digest}`" in sec
    assert f"**0x{int(digest[:8], 16):08X}**" in sec


def test_the_whole_dbc_figures_and_the_signal_example():
    sec = _section("## 5. Version handshake and fingerprint")
    full = codec.canonical_layout(codec.CODEC.db).encode("utf-8")
    assert (
        f"is a {len(full)}-byte canonical text with SHA-256 `{hashlib.sha256(full).hexdigest()[:16]}...`"
        in sec
    )
    assert f"fingerprint **0x{codec.FINGERPRINT:08X}**" in sec
    (signal,) = re.findall(r"`(\[\"v\",16,[^`]*)`", sec)
    layout = json.loads(full)
    drive = next(m for m in layout if m[2] == "DriveCommand")
    assert json.loads(signal) in drive[5]


def test_the_number_forms_the_spec_names_are_python_repr():
    sec = _section("## 5. Version handshake and fingerprint")
    for value, text in [
        (1.0, "1.0"),
        (0.001, "0.001"),
        (0.0002, "0.0002"),
        (1e-05, "1e-05"),
        (1e16, "1e+16"),
    ]:
        assert repr(value) == text and f'`"{text}"`' in sec


# ---- section 8: the chassis ------------------------------------------------------------------------

MODES = {
    "IDLE": ChassisMode.IDLE,
    "ENABLED": ChassisMode.ENABLED,
    "ESTOP": ChassisMode.ESTOP,
    "FAULT": ChassisMode.FAULT,
}


def _firmware() -> Firmware:
    limits = Limits(max_v=1.2, max_w=2.0, max_wheel_speed=1.6, track_width=0.6)
    return Firmware(FirmwareConfig(), limits, codec.CODEC.version_message())


def _status(message: Message) -> Status:
    assert isinstance(message, Status)
    return message


def _in_mode(mode: ChassisMode) -> tuple[Firmware, float]:
    fw, t = _firmware(), 0.0
    fw.receive(Control(ControlAction.CLEAR_FAULTS), t)
    if mode is ChassisMode.ENABLED:
        fw.receive(Control(ControlAction.ENABLE), t)
    elif mode is ChassisMode.ESTOP:
        fw.receive(Control(ControlAction.ESTOP), t)
    elif mode is ChassisMode.FAULT:
        fw.receive(Control(ControlAction.ENABLE), t)
        t = 1.0
        fw.update(t, 0.01)  # the watchdog trips
    fw.take_outbox()
    assert fw.mode is mode
    return fw, t


def _mode_table() -> list[tuple[ControlAction, dict[ChassisMode, str]]]:
    sec = _section("## 8. Chassis behaviour (normative)")
    rows = []
    for line in sec.splitlines():
        m = re.match(r"\| (\d) [a-z -]+\|(.*)\|$", line)
        if m:
            cells = [c.strip() for c in m[2].split("|")]
            rows.append((ControlAction(int(m[1])), dict(zip(MODES.values(), cells, strict=True))))
    assert len(rows) == 6
    return rows


@pytest.mark.parametrize("action, cells", _mode_table(), ids=lambda x: getattr(x, "name", ""))
def test_the_mode_table_is_what_the_firmware_does(action, cells):
    for mode, cell in cells.items():
        fw, t = _in_mode(mode)
        fw.receive(Control(action), t)
        named = re.match(r"[A-Z]+", cell)
        expected = MODES[named[0]] if named else mode
        if cell.startswith("unchanged"):
            expected = mode
        assert fw.mode is expected, (action, mode, cell)
        if "refused" in cell:
            assert fw.counts["enable_refused"] == 1
        if "all bits cleared" in cell:
            assert fw.faults == FaultBits.NONE
        if "bit 1" in cell:
            assert FaultBits.ESTOP in fw.faults
        if "brake" in cell and "released" not in cell:
            assert fw.brake
        if "released" in cell:
            assert not fw.brake
        if "`Version` sent" in cell:
            assert fw.take_outbox() == [codec.CODEC.version_message()]


def test_heartbeats_do_not_feed_the_watchdog_and_drive_commands_do():
    sec = _section("## 8. Chassis behaviour (normative)")
    timeout = FirmwareConfig().watchdog_timeout
    assert f"**watchdog timeout,\n{timeout * 1000:.0f} ms**" in sec
    feeds: list[tuple[Message, bool]] = [(Heartbeat(host_state=2), False), (DriveCommand(v=0.1, w=0.0), True)]
    for feed, survives in feeds:
        fw, t = _in_mode(ChassisMode.ENABLED)
        while t < 1.0:  # 20 Hz for a second
            t += 0.05
            fw.receive(feed, t)
            fw.update(t, 0.05)
        assert (fw.mode is ChassisMode.ENABLED) is survives
        assert (FaultBits.WATCHDOG in fw.faults) is not survives


def test_a_stale_drive_command_does_not_feed_the_watchdog():
    fw, t = _in_mode(ChassisMode.ENABLED)
    fw.receive(DriveCommand(v=0.1, w=0.0), 0.1, counter=1, fresh=False)
    fw.update(FirmwareConfig().watchdog_timeout + 0.01, 0.01)
    assert fw.mode is ChassisMode.FAULT


def test_command_limit_latches_on_the_chassis_own_limit_inside_the_wire_range():
    fw, t = _in_mode(ChassisMode.ENABLED)
    fw.receive(DriveCommand(v=1.5, w=0.0), t)  # legal on the wire (+-10), above the chassis' 1.2 m/s
    assert FaultBits.COMMAND_LIMIT in fw.faults and fw.mode is ChassisMode.ENABLED


def test_the_command_age_is_the_time_since_the_echoed_command_was_taken_in():
    """SPEC.md 8.4: not known before any command and after a restart; else the time on the
    firmware's clock from taking in the echoed command to building the Status, in 1 ms on the wire,
    saturating at 255 (not known); a command not applied (stale) leaves it running on."""
    assert "### 8.4 Command age (since 1.2)" in SPEC
    fw, t = _in_mode(ChassisMode.ENABLED)
    fw.update(t + 0.01, 0.01)
    assert fw.status().known_age() is None
    fw.receive(DriveCommand(v=0.1, w=0.0), 0.5, counter=1)
    fw.update(0.5042, 0.0042)
    st = fw.status()
    assert st.last_command_counter == 1 and st.command_age == pytest.approx(0.0042)
    assert _status(codec.decode(*codec.encode(st, 0))[0]).command_age == 0.004
    fw.receive(DriveCommand(v=0.1, w=0.0), 0.51, counter=1, fresh=False)  # dropped: the age runs on
    fw.update(0.52, 0.01)
    assert fw.status().command_age == pytest.approx(0.02)
    fw.update(0.8, 0.01)  # 300 ms on (the watchdog tripped meanwhile): saturates to not known
    assert _status(codec.decode(*codec.encode(fw.status(), 0))[0]).known_age() is None
    fw.reboot(0.9)
    fw.update(0.9 + FirmwareConfig().reboot_duration + 0.01, 0.01)
    assert fw.status().known_age() is None


# ---- section 4.4: CAN sequences of signed commands ---------------------------------------------------


def _can_sequences() -> list[dict]:
    return json.loads(SIGNING_VECTORS.read_text())["can_sequences"]


@pytest.mark.parametrize("seq", _can_sequences(), ids=lambda s: s["note"][:40])
def test_can_sequences_of_signed_commands(seq):
    keys = {k["key_id"]: SigningKey(bytes.fromhex(k["key"])) for k in seq["keys"]}
    auth = CanAuthenticator(Verifier(keys, window=seq["window"], tag_length=seq["tag_length"]))
    frames = [(f["can_id"], bytes.fromhex(f["data"])) for f in seq["frames"]]
    for f, frame in zip(seq["frames"], frames, strict=True):
        released, reasons = auth.feed(*frame)
        assert released == [frames[i] for i in f["delivers"]]
        assert reasons == f["reasons"]


def test_the_can_sequences_cover_every_row_of_the_spec_table():
    seen = {r for seq in _can_sequences() for f in seq["frames"] for r in f["reasons"]}
    assert {"unsigned", "orphan_signature", "e2e_crc", "replayed", "bad_signature", "unknown_key"} <= seen
