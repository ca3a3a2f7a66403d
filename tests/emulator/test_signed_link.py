"""Authenticated commands end to end: ``python3 -m emulator --config X`` with a key configured, and a
host link (``open_link`` with ``[link] key_file``) on its pty signing with the right key (the robot
drives), the wrong key (every command rejected and counted, the chassis never moves), no key
(rejected as unsigned), and a captured signed frame written onto the line again (rejected as replayed).
Serial frames carry their signature block (SPEC.md 4.3); on CAN (``--link can``, python-can's slcan)
each command is followed by its two companion frames (SPEC.md 4.4).

Real parts only: the emulator as a subprocess, ptys, pyserial, the link and codec of ``protocols``.
Assertions are on counts and on the chassis' own telemetry; no wall-clock bound.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import pytest

from protocols.link import LinkConfig, open_link
from protocols.messages import (
    ChassisMode,
    Control,
    ControlAction,
    DriveCommand,
    FaultBits,
    Status,
    WheelOdometry,
)
from protocols.signing import SigningKey
from protocols.signing_vectors import OTHER_KEY, TEST_KEY

pytestmark = pytest.mark.realtime

KEY_ID = 2
SEND_PERIOD = 0.02  # [s] the host's command rate, 50 Hz
DRIVE_TIME = 1.2  # [s] how long each host drives
V = 0.5  # [m/s]


def _key_file(path: Path, key: SigningKey) -> Path:
    path.write_text(key.secret.hex() + "\n")
    path.chmod(0o600)
    return path


@pytest.fixture
def keyed_config(tmp_path: Path) -> Path:
    """A scenario whose chassis accepts only frames signed with TEST_KEY as key id 2."""
    key = _key_file(tmp_path / "chassis.key", TEST_KEY)
    config = tmp_path / "signed.toml"
    config.write_text(f'[emulator.firmware]\nkey_file = "{key}"\nkey_id = {KEY_ID}\n')
    return config


def _summary(stderr: str) -> dict[str, int]:
    """The emulator's one-line summary as counts (``name=value`` words)."""
    line = next(line for line in stderr.splitlines() if line.startswith("emulator: ran"))
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line)}


def _drive(port: str, config: LinkConfig, tap=None) -> tuple[list, int]:
    """Enable the chassis and command V for DRIVE_TIME; return the telemetry received and the
    number of frames the host wrote."""
    received = []
    with open_link(port, config=config, tap=tap) as link:
        link.send(Control(ControlAction.ENABLE))
        end = time.monotonic() + DRIVE_TIME
        while time.monotonic() < end:
            link.send(DriveCommand(V, 0.0))
            r = link.recv(SEND_PERIOD)
            while r is not None:
                received.append(r.message)
                r = link.recv(0)
        sent = link.counters.frames_out
        # settle: the chassis reads what arrives at once (its reader thread wakes on input) and sends
        # Status at 10 Hz, so three more Status reports come after it has judged every frame sent
        statuses, deadline = 0, time.monotonic() + 10.0
        while statuses < 3 and time.monotonic() < deadline:
            r = link.recv(0.5)
            if r is not None:
                received.append(r.message)
                statuses += isinstance(r.message, Status)
    return received, sent


def _port(emu, link: str) -> str:
    return emu.ports["chassis serial" if link == "serial" else "chassis can"]


@pytest.mark.parametrize("link", ["serial", "can"])
def test_right_key_drives(run_emulator, keyed_config, link):
    host = LinkConfig(key_file=str(keyed_config.parent / "chassis.key"), key_id=KEY_ID)
    with run_emulator("--config", str(keyed_config), "--duration", "60", "--link", link) as emu:
        telemetry, sent = _drive(_port(emu, link), host)
        emu.stop()
    status = [m for m in telemetry if isinstance(m, Status)]
    odometry = [m for m in telemetry if isinstance(m, WheelOdometry)]
    assert any(s.mode == ChassisMode.ENABLED for s in status)
    assert not any(s.faults & FaultBits.AUTH for s in status)
    assert max(min(o.v_left, o.v_right) for o in odometry) > 0.8 * V  # both wheels turned forward
    counts = _summary(emu.stderr)
    assert counts["auth_ok"] == sent and counts["frames_in"] == sent
    assert not any(counts.get(f"auth_{r}") for r in ("unsigned", "unknown_key", "bad_signature", "replayed"))
    assert counts.get("rejected", 0) == 0 and counts["firmware_applied"] > 0


@pytest.mark.parametrize("link", ["serial", "can"])
@pytest.mark.parametrize("case", ["wrong_key", "wrong_key_id", "no_key"])
def test_unauthenticated_host_never_moves_the_chassis(run_emulator, keyed_config, tmp_path, case, link):
    if case == "wrong_key":
        host = LinkConfig(key_file=str(_key_file(tmp_path / "other.key", OTHER_KEY)), key_id=KEY_ID)
        reason = "bad_signature"
    elif case == "wrong_key_id":
        host = LinkConfig(key_file=str(keyed_config.parent / "chassis.key"), key_id=KEY_ID + 1)
        reason = "unknown_key"
    else:
        host = LinkConfig()
        reason = "unsigned"
    with run_emulator("--config", str(keyed_config), "--duration", "60", "--link", link) as emu:
        telemetry, sent = _drive(_port(emu, link), host)
        emu.stop()
    if link == "can" and case == "no_key":
        sent -= 1  # an unsigned CAN command is judged when the next frame comes instead of its companions
    status = [m for m in telemetry if isinstance(m, Status)]
    odometry = [m for m in telemetry if isinstance(m, WheelOdometry)]
    assert len(status) >= 5 and len(odometry) >= 50  # the chassis kept reporting
    assert all(s.mode == ChassisMode.IDLE for s in status)  # never enabled
    assert status[-1].faults & FaultBits.AUTH  # and says why
    assert all(o.v_left == 0.0 and o.v_right == 0.0 for o in odometry)  # never moved
    counts = _summary(emu.stderr)
    assert (
        counts[f"auth_{reason}"] == sent and counts["rejected"] == sent
    )  # every frame, in the link counters
    assert counts.get("auth_ok", 0) == 0 and counts.get("frames_in", 0) == 0
    assert counts.get("firmware_applied", 0) == 0 and counts["firmware_auth_rejected"] == sent


def test_replayed_frame_is_rejected(run_emulator, keyed_config):
    """A signed frame captured off the line and written onto it again is refused as a replay."""
    host = LinkConfig(key_file=str(keyed_config.parent / "chassis.key"), key_id=KEY_ID)
    captured: list[bytes] = []
    with run_emulator("--config", str(keyed_config), "--duration", "60") as emu:
        port = emu.ports["chassis serial"]
        telemetry, sent = _drive(
            port, host, tap=lambda d, t, raw: captured.append(raw) if d == "tx" else None
        )
        assert len(captured) == sent
        with open_link(port, config=host) as link:  # the host is back and holds the port (flock)
            link.send(Control(ControlAction.REQUEST_VERSION))
            fd = os.open(port, os.O_WRONLY | os.O_NOCTTY)  # an intruder on the same line
            try:
                os.write(fd, captured[5])  # a DriveCommand the chassis already accepted
                os.write(fd, captured[0])  # the ENABLE
            finally:
                os.close(fd)
            link.send(Control(ControlAction.REQUEST_VERSION))
            deadline = time.monotonic() + 10.0
            status_after = None
            while time.monotonic() < deadline and status_after is None:  # wait on the chassis' report
                r = link.recv(0.5)
                if r is not None and isinstance(r.message, Status) and r.message.faults & FaultBits.AUTH:
                    status_after = r.message
            sent += link.counters.frames_out
        emu.stop()
    assert status_after is not None
    counts = _summary(emu.stderr)
    assert counts["auth_replayed"] == 2 and counts["rejected"] == 2
    assert counts["auth_ok"] == sent


def test_key_file_readable_by_others_is_refused(keyed_config):
    import subprocess
    import sys

    key = keyed_config.parent / "chassis.key"
    key.chmod(0o644)
    result = subprocess.run(
        [sys.executable, "-m", "emulator", "--config", str(keyed_config), "--duration", "1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert str(key) in lines[0] and "0644" in lines[0] and "too open" in lines[0]


def test_orchard_hil_run_tracks_over_a_signed_link(tmp_path):
    """``orchard-hil run`` with ``[link] key_file`` against the keyed emulator: it tracks, every
    command it sent verified, and the frames in its session log are the signed ones it sent."""
    import signal

    from procs import CONFIGS, emulator, host

    from orchard_hil.log import read_session
    from protocols.framing import FrameDecoder

    key = _key_file(tmp_path / "chassis.key", TEST_KEY)
    scenario = tmp_path / "signed_ci_short.toml"
    scenario.write_text(
        (CONFIGS / "ci_short.toml").read_text()
        + f'\n[link]\nkey_file = "{key}"\nkey_id = {KEY_ID}\n'
        + f'\n[emulator.firmware]\nkey_file = "{key}"\nkey_id = {KEY_ID}\n'
    )
    with emulator(tmp_path, scenario) as (emu, ports), host(tmp_path, scenario, ports) as h:
        h.wait_for("-> tracking", 60)
        h.signal(signal.SIGINT)
        code = h.wait(30)
        summary = h.summary()
        emu.stop()
    assert code == 0, h.err[-10:]
    assert summary["end_state"] == "stopped" and "operator stop" in summary["reason"]
    counts = _summary("\n".join(emu.err))
    assert counts["auth_ok"] > 10 and counts.get("rejected", 0) == 0
    assert not any(counts.get(f"auth_{r}") for r in ("unsigned", "unknown_key", "bad_signature", "replayed"))
    keyed, plain = FrameDecoder(keyed=True), FrameDecoder()
    frames = []
    for m in read_session(tmp_path / "session.mcap").iter_messages("/raw/chassis/tx"):
        frames += keyed.feed(m.payload)
        plain.feed(m.payload)
    assert frames and all(block is not None for *_, block in frames)  # every frame it sent was signed
    assert plain.rejected == {"signed": len(frames)}  # a keyless reader refuses them all
