"""A host-side script against ``python3 -m emulator`` in its own process: open the printed ptys,
enable the chassis, drive a circle, and check odometry, GNSS and the truth file agree with it.

Real parts only: the emulator as a subprocess, ptys, pyserial, the link and codec of ``protocols``,
pynmeagps and pymap3d. Assertions are on counts and on the motion, with margins; no wall-clock bound.
"""

from __future__ import annotations

import json
import math
import signal
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pymap3d
import pytest
import serial
from mcap.reader import make_reader
from procs import EMULATOR, in_process, listening_addresses
from pynmeagps import VALCKSUM, NMEAMessage, NMEAReader

from emulator.config import EmulatorConfig
from protocols import codec
from protocols.link import open_link
from protocols.messages import (
    ChassisMode,
    Control,
    ControlAction,
    DriveCommand,
    FaultBits,
    Status,
    Version,
    WheelOdometry,
)

pytestmark = pytest.mark.realtime

CONFIG = EmulatorConfig()
V, W = 0.5, 0.25  # [m/s], [rad/s]: a circle of radius 2 m (Eq. 2)
RADIUS = V / W  # [m]
SEND_PERIOD = 0.02  # [s] the host's command rate, 50 Hz


class GnssListener:
    """Reads NMEA sentences from the GNSS pty with plain pyserial in a thread."""

    def __init__(self, path: str) -> None:
        self.port = serial.Serial(path, timeout=0.05)
        self.sentences: list[tuple[float, NMEAMessage]] = []
        self.bad = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        partial = b""
        while not self._stop.is_set():
            try:
                line = partial + self.port.readline()
            except serial.SerialException:  # the emulator exited: nothing more to read
                return
            if not line.endswith(b"\r\n"):  # the read timed out mid-sentence: keep the start
                partial = line
                continue
            partial = b""
            try:
                self.sentences.append((time.monotonic(), NMEAReader.parse(line, validate=VALCKSUM)))
            except Exception:
                self.bad += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.port.close()

    def of(self, msg_id: str, after: float = 0.0) -> list[NMEAMessage]:
        return [m for t, m in self.sentences if m.msgID == msg_id and t >= after]


def fit_circle(points: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (Kasa): centre x, y and radius [m]."""
    x, y = points[:, 0], points[:, 1]
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    (cx, cy, c), *_ = np.linalg.lstsq(a, x**2 + y**2, rcond=None)
    return float(cx), float(cy), float(math.sqrt(c + cx**2 + cy**2))


def wait_for(link, kind: type, timeout: float = 10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        r = link.recv(timeout=0.1)
        if r is not None and isinstance(r.message, kind):
            return r.message
    raise AssertionError(f"no {kind.__name__} within {timeout} s")


def _version_on_request(link, attempts: int = 8, timeout: float = 1.0) -> bool:
    """Ask for the Version until one arrives (request and answer both cross the lossy link)."""
    for _ in range(attempts):
        link.send(Control(ControlAction.REQUEST_VERSION))
        try:
            wait_for(link, Version, timeout=timeout)
            return True
        except AssertionError:
            continue
    return False


def drive_circle(link, duration: float) -> tuple[list, int]:
    """Enable and send (V, W) at 50 Hz for ``duration`` [s]; everything received, and how many
    times a watchdog fault (a stall of this machine longer than 250 ms) had to be cleared. The
    ENABLE is sent again every 0.25 s until a Status says ENABLED (as the host does: on a lossy
    link it may be lost), not after."""
    received = []
    recoveries = 0
    link.send(Control(ControlAction.ENABLE))
    start = time.monotonic()
    next_send = start
    enabled, last_enable = False, start
    while time.monotonic() - start < duration:
        if not enabled and time.monotonic() - last_enable >= 0.25:
            link.send(Control(ControlAction.ENABLE))
            last_enable = time.monotonic()
        link.send(DriveCommand(V, W))
        for r in link.poll():
            received.append(r)
            enabled = enabled or (isinstance(r.message, Status) and r.message.mode == ChassisMode.ENABLED)
            if isinstance(r.message, Status) and r.message.mode == ChassisMode.FAULT:
                recoveries += 1
                link.send(Control(ControlAction.CLEAR_FAULTS))
                link.send(Control(ControlAction.ENABLE))
        next_send += SEND_PERIOD
        time.sleep(max(0.0, next_send - time.monotonic()))  # pacing the commands, not a wait-then-assert
    link.send(Control(ControlAction.DISABLE))
    return received, recoveries


def test_host_drives_a_circle_over_serial_and_reads_consistent_odometry_gnss_and_truth(
    run_emulator, tmp_path: Path
) -> None:
    truth_path = tmp_path / "truth.mcap"
    with run_emulator("--duration", "120", "--truth", str(truth_path), "--seed", "3") as emu:
        assert set(emu.ports) == {"chassis serial", "gnss serial"}
        gnss = GnssListener(emu.ports["gnss serial"])
        try:
            with open_link(emu.ports["chassis serial"]) as link:
                link.send(Control(ControlAction.REQUEST_VERSION))
                codec.check_version(wait_for(link, Version))  # same DBC on both sides
                t_drive = time.monotonic()
                received, recoveries = drive_circle(link, 6.0)
                counters = link.counters
        finally:
            gnss.close()
        assert emu.stop() == 0
    assert counters.rejected_total == 0 and gnss.bad == 0

    # odometry: each side at its wheel speed of Eq. (1) once the motor lag has settled
    settled = t_drive + 1.0
    odometry = [r.message for r in received if isinstance(r.message, WheelOdometry) and r.t_arrival > settled]
    assert len(odometry) > 100
    left = statistics.median(m.v_left for m in odometry)
    right = statistics.median(m.v_right for m in odometry)
    track = CONFIG.chassis.track_width
    assert left == pytest.approx(V - W * track / 2, abs=0.03)
    assert right == pytest.approx(V + W * track / 2, abs=0.03)
    assert (right - left) / track == pytest.approx(W, abs=0.03)

    statuses = [r.message for r in received if isinstance(r.message, Status)]
    assert any(s.mode == ChassisMode.ENABLED for s in statuses)
    assert len({s.last_command_counter for s in statuses}) > 3  # the chassis sees our counters advance
    assert recoveries == 0 or any(s.faults & FaultBits.WATCHDOG for s in statuses)

    # GNSS: RTK-fixed positions on a circle of radius v / w; heading turning at w
    datum = CONFIG.datum
    fixes = [m for m in gnss.of("GGA", settled)]
    assert len(fixes) > 25 and all(m.quality == 4 for m in fixes)
    enu = np.array(
        [pymap3d.geodetic2enu(m.lat, m.lon, m.alt, datum.lat, datum.lon, datum.alt)[:2] for m in fixes]
    )
    cx, cy, radius = fit_circle(enu)
    assert radius == pytest.approx(RADIUS, abs=0.1)
    headings = np.unwrap(np.radians([90.0 - m.headingT for m in gnss.of("HDT", settled)]))
    assert headings[-1] - headings[0] > 0.5  # counter-clockwise, as commanded

    # the truth file: the true path is the same circle
    with truth_path.open("rb") as fh:
        truth = [json.loads(msg.data) for _, _, msg in make_reader(fh).iter_messages(topics=["/truth"])]
    assert len(truth) > 300
    moving = np.array([(s["x"], s["y"]) for s in truth if abs(s["v"] - V) < 0.01])
    tx, ty, t_radius = fit_circle(moving)
    assert t_radius == pytest.approx(RADIUS, abs=0.05)
    assert math.hypot(tx - cx, ty - cy) < 0.1


@pytest.mark.parametrize(
    "kind, prefix, suffix",
    [("can", "slcan:/dev/", "@1000000"), ("socketcand", "socketcand:127.0.0.1:", "/can0")],
)
def test_host_drives_over_can_through_python_can(run_emulator, kind: str, prefix: str, suffix: str) -> None:
    """python-can on the host: an emulated slcan adapter on a pty, or socketcand on 127.0.0.1."""
    with run_emulator("--link", kind, "--duration", "120") as emu:
        port = emu.ports["chassis can"]
        assert port.startswith(prefix) and port.endswith(suffix)
        if kind == "socketcand":  # its server listens on loopback only, as the kernel reports it
            # (the emulator's row of tests/hardening/test_listeners.py)
            address, tcp_port = port.split(":")[1], int(port.split(":")[2].split("/")[0])
            assert address == "127.0.0.1" and listening_addresses(tcp_port) == {"127.0.0.1"}
        with open_link(port) as link:
            link.send(Control(ControlAction.REQUEST_VERSION))
            codec.check_version(wait_for(link, Version))
            t_drive = time.monotonic()
            received, _ = drive_circle(link, 3.0)
        assert emu.stop() == 0
    odometry = [
        r.message for r in received if isinstance(r.message, WheelOdometry) and r.t_arrival > t_drive + 1.0
    ]
    assert len(odometry) > 50
    assert statistics.median(m.v_right - m.v_left for m in odometry) == pytest.approx(
        W * CONFIG.chassis.track_width, abs=0.03
    )


def children_of(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def test_orchard_hil_emulate_relays_ports_and_stops_its_child_on_ctrl_c(run_command) -> None:
    command = [
        sys.executable,
        "-c",
        "from orchard_hil.cli import main; main()",
        "emulate",
        "--duration",
        "120",
        "--gnss-outage",
        "1:2",
    ]
    with run_command(command) as (process, ports, lines):
        assert set(ports) == {"chassis serial", "gnss serial"}
        children = children_of(process.pid)
        assert len(children) == 1
        process.send_signal(signal.SIGINT)
        assert process.wait(20) == 0
    with pytest.raises(ProcessLookupError):
        import os

        os.kill(children[0], 0)


def test_bad_options_are_one_line_and_exit_code_2(tmp_path: Path) -> None:
    import subprocess

    bad = tmp_path / "bad.toml"
    bad.write_text("[emulator.chassis]\ntrack_width = -1\n")
    cases = {
        ("--drop", "1.5"): "error: emulator.faults.drop_probability: must be in [0, 1] [-], got 1.5\n",
        ("--config", str(bad)): "error: emulator.chassis.track_width: must be > 0 [m], got -1\n",
        ("--disconnect", "soon"): "error: --disconnect: expected START:END in seconds, got 'soon'\n",
        (
            "--link",
            "socketcand",
            "--corrupt",
            "0.1",
        ): "error: corrupt_rate: damaged frames need a pty link (serial or can), not socketcand\n",
    }
    for i, (args, message) in enumerate(cases.items()):
        if i == 0:  # a real process; the other cases through its entry point in this one
            done = subprocess.run([*EMULATOR, *args], capture_output=True, text=True, timeout=60)
        else:
            done = in_process([*EMULATOR, *args], tmp_path)
        assert (done.returncode, done.stderr) == (2, message)


def test_wire_faults_and_a_reboot_reach_the_host_as_counted_rejections_losses_and_status(
    run_emulator,
) -> None:
    with run_emulator(
        "--duration",
        "120",
        "--seed",
        "5",
        "--drop",
        "0.1",
        "--corrupt",
        "0.003",
        "--reboot-at",
        "2.5",
        "--faults-from",
        "host",  # the restart 2.5 s after this test's first frame, however late it came
    ) as emu:
        with open_link(emu.ports["chassis serial"]) as link:
            # the first request (this test's first frame: the fault times start there) or an answer
            # may be lost; asked again soon, long before the restart's own Version at 2.5 s
            assert _version_on_request(link, attempts=6, timeout=0.3)
            received, _ = drive_circle(link, 5.0)
            announced = any(isinstance(r.message, Version) for r in received)
            answered = announced or _version_on_request(link)
            counters = link.counters
        assert emu.stop() == 0
        summary = emu.stderr
    assert counters.rejected_total > 0  # damaged frames: caught by the frame CRC, counted, dropped
    assert counters.e2e.get("lost", 0) > 0  # dropped frames: seen as counter jumps
    statuses = [r.message for r in received if isinstance(r.message, Status)]
    # the restart takes the enabled chassis to IDLE with REBOOTED latched (the bit is latched from
    # power-up too, so the first Status carrying it may still be ENABLED, before the restart)
    enabled = next(i for i, s in enumerate(statuses) if s.mode == ChassisMode.ENABLED)
    left = [s for s in statuses[enabled:] if s.mode != ChassisMode.ENABLED]
    assert left and left[0].mode == ChassisMode.IDLE and left[0].faults & FaultBits.REBOOTED, left[:1]
    # announced again after the restart; that one frame can itself be lost to the injected faults
    # (10 % drop, ~5 % of 15-byte frames corrupted), and then the restarted chassis must answer a request
    assert answered, "the restarted chassis neither announced nor, on request, reported its Version"
    assert "fault_dropped=" in summary and "fault_corrupted=" in summary and "firmware_reboots=1" in summary
    assert "times count from the host's first frame" in summary and "faults_t0_ms=" in summary


def test_host_can_close_and_reopen_the_chassis_port(run_emulator) -> None:
    with run_emulator("--duration", "120") as emu:
        for _ in range(3):
            with open_link(emu.ports["chassis serial"]) as link:
                link.send(Control(ControlAction.REQUEST_VERSION))
                assert wait_for(link, Version) == codec.version_message()
        assert emu.stop() == 0
