"""The Link contract, written once and run over every transport that works on this machine:
a real pty with pyserial, python-can's slcan interface on an emulated adapter, python-can
``virtual``, and pyserial ``loop://``."""

from __future__ import annotations

import itertools
import os
import threading
import time

import numpy as np
import pytest

from protocols import codec
from protocols.e2e import E2EVerdict
from protocols.errors import LinkError
from protocols.framing import encode_frame
from protocols.link import (
    Link,
    LinkConfig,
    PtyServer,
    Received,
    SocketcandServer,
    open_link,
    serve_pty,
    serve_pty_bytes,
    serve_socketcand,
)
from protocols.link.can_link import can_frame_bytes
from protocols.link.slcan_device import SlcanDevice
from protocols.link.stream_link import SlcanDeviceLink
from protocols.messages import DriveCommand, Imu, WheelOdometry

_bus_ids = itertools.count()
FAST = LinkConfig(read_timeout=0.02, reopen_interval=0.05)


def wait_until(predicate, timeout=5.0, step=0.005):
    """Poll ``predicate`` until true or ``timeout`` [s]; returns its last value (no fixed sleeps)."""
    deadline = time.monotonic() + timeout
    while not (ok := predicate()) and time.monotonic() < deadline:
        time.sleep(step)
    return ok


def collect(link: Link, n: int, timeout: float = 5.0) -> list[Received]:
    out: list[Received] = []
    deadline = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        r = link.recv(max(0.0, deadline - time.monotonic()))
        if r is not None:
            out.append(r)
    return out


def slcan_device(link: Link) -> SlcanDevice:
    """The emulated adapter behind an slcan chassis link."""
    assert isinstance(link, SlcanDeviceLink)
    return link.device


class Pair:
    """A host link and the chassis link it talks to (the same object for loop://)."""

    def __init__(self, kind, tap_host=None, tap_chassis=None, config=FAST):
        self.server: PtyServer | SocketcandServer | None = None
        self.chassis: Link
        if kind in ("serial", "slcan"):
            pty = self.server = serve_pty(kind, config=config, tap=tap_chassis)
            self.chassis = pty.link
            self.host = open_link(pty.port_string, tap=tap_host, config=config)
            if kind == "slcan":  # the adapter is usable once the host's open command arrived
                assert wait_until(lambda: slcan_device(self.chassis).is_open)
        elif kind == "socketcand":
            socketcand = self.server = serve_socketcand(config=config, tap=tap_chassis)
            self.chassis = socketcand
            self.host = open_link(socketcand.port_string, tap=tap_host, config=config)
            assert wait_until(lambda: socketcand.client_ready)
        elif kind == "virtual":
            channel = f"virtual:test{next(_bus_ids)}"
            self.host = open_link(channel, tap=tap_host, config=config)
            self.chassis = open_link(channel, tap=tap_chassis, config=config)
        else:
            self.host = self.chassis = open_link("loop://", tap=tap_host, config=config)

    @property
    def pty(self) -> PtyServer:
        """The chassis' pty server (a serial or slcan pair)."""
        assert isinstance(self.server, PtyServer)
        return self.server

    def close(self):
        self.host.close()
        (self.server or self.chassis).close()


@pytest.fixture(params=["serial", "slcan", "socketcand", "virtual", "loop"])
def pair(request):
    p = Pair(request.param)
    try:
        yield p
    finally:
        p.close()


def quantized(message):
    return codec.decode(*codec.encode(message, 0))[0]


def test_messages_cross_in_both_directions_in_order(pair):
    commands = [DriveCommand(v=0.01 * i, w=-0.02 * i) for i in range(40)]
    for m in commands:
        pair.host.send(m)
    got = collect(pair.chassis, 40)
    assert [r.message for r in got] == [quantized(m) for m in commands]
    assert [r.verdict for r in got] == [E2EVerdict.FIRST] + [E2EVerdict.OK] * 39
    assert [r.counter for r in got] == [i % 16 for i in range(40)]
    assert all(r.can_id == got[0].can_id and len(r.data) <= 8 for r in got)
    if pair.host is not pair.chassis:
        pair.chassis.send(WheelOdometry(v_left=0.5, v_right=-0.5))
        back = collect(pair.host, 1)
        assert back[0].message == quantized(WheelOdometry(0.5, -0.5))
    assert pair.host.counters.frames_out == 40
    assert pair.chassis.counters.frames_in == 40
    assert pair.chassis.counters.e2e == {"first": 1, "ok": 39}


def test_recv_times_out_and_poll_never_blocks(pair):
    assert pair.host.recv(timeout=0.01) is None
    assert pair.host.poll() == []
    assert pair.host.connected


def test_send_after_close_is_a_link_error(pair):
    pair.host.close()
    with pytest.raises(LinkError, match="closed"):
        pair.host.send(DriveCommand(0.0, 0.0))
    assert not pair.host.connected
    assert pair.host.recv(timeout=0.01) is None


@pytest.mark.parametrize("kind", ["serial", "slcan", "socketcand", "virtual"])
def test_taps_see_exactly_the_bytes_on_the_wire(kind):
    host_tap, chassis_tap = [], []
    p = Pair(
        kind,
        tap_host=lambda d, t, b: host_tap.append((d, t, b)),
        tap_chassis=lambda d, t, b: chassis_tap.append((d, t, b)),
    )
    try:
        for i in range(30):
            p.chassis.send(Imu(yaw_rate=0.01 * i, accel_x=0.1, accel_y=-0.1))
        got = collect(p.host, 30)
        assert len(got) == 30
        sent = b"".join(b for d, _, b in chassis_tap if d == "tx")
        seen = b"".join(b for d, _, b in host_tap if d == "rx")
        if kind == "serial":
            assert seen == sent  # byte for byte, however the reader chunked it
        else:  # python-can hands frames, not bytes: the tap gets SocketCAN struct can_frame records
            assert [can_frame_bytes(r.can_id, r.data) for r in got] == [
                b for d, _, b in host_tap if d == "rx"
            ]
            if kind == "slcan":  # the adapter's tap: its command replies and the ASCII frames
                assert sent.count(b"t") == 30 and sent.endswith(b"\r")
            if kind == "socketcand":  # the server's tap: its handshake replies and the frames
                assert sent.count(b"< frame ") == 30
        assert p.host.counters.bytes_in == len(seen)
        assert sum(1 for d, *_ in chassis_tap if d == "tx") >= p.chassis.counters.frames_out == 30
        assert all(isinstance(t, float) for _, t, _ in host_tap)
    finally:
        p.close()


def test_a_failing_tap_is_counted_and_the_link_keeps_working():
    def broken(direction, t, raw):
        raise OSError("disk full")

    p = Pair("serial", tap_host=broken)
    try:
        p.host.send(DriveCommand(0.1, 0.0))
        p.chassis.send(DriveCommand(0.1, 0.0))
        assert len(collect(p.host, 1)) == 1 and len(collect(p.chassis, 1)) == 1
        assert p.host.counters.tap_errors == 2
    finally:
        p.close()


def test_e2e_verdicts_and_corrupt_frames_are_counted():
    p = Pair("serial")
    try:
        msg = WheelOdometry(0.2, 0.2)
        for counter in (0, 1, 1, 5, 14):  # first, ok, repeated, lost 3, wrong sequence (jump 9)
            p.pty.inject(encode_frame(*codec.encode(msg, counter)))
        can_id, data = codec.encode(msg, 15)
        p.pty.inject(encode_frame(can_id, bytes([data[0] ^ 0xFF]) + data[1:]))  # E2E CRC wrong
        p.pty.inject(encode_frame(0x7FE, data))  # unknown id
        p.pty.inject(encode_frame(can_id, data)[:-3] + b"\x00")  # truncated
        got = collect(p.host, 5)
        assert [r.verdict for r in got] == [
            E2EVerdict.FIRST,
            E2EVerdict.OK,
            E2EVerdict.REPEATED,
            E2EVerdict.LOST,
            E2EVerdict.WRONG_SEQUENCE,
        ]
        assert wait_until(lambda: p.host.counters.rejected_total == 3)
        c = p.host.counters
        assert c.e2e == {"first": 1, "ok": 1, "repeated": 1, "lost": 1, "wrong_sequence": 1}
        assert c.rejected["e2e_crc"] == 1 and c.rejected["unknown_id"] == 1 and c.frames_in == 5
    finally:
        p.close()


@pytest.mark.parametrize("kind", ["serial", "slcan"])
def test_garbage_on_the_line_is_counted_and_never_stops_the_reader(kind):
    rng = np.random.default_rng(3)
    p = Pair(kind)
    try:
        n, bursts = 200, 0
        for i in range(n):
            if i % 10 == 5:
                p.pty.inject(rng.integers(0, 256, size=int(rng.integers(1, 40)), dtype=np.uint8).tobytes())
                bursts += 1
            p.chassis.send(WheelOdometry(0.01 * (i % 50), 0.0))
        got = collect(p.host, n - bursts, timeout=10)
        assert len(got) >= n - bursts  # at most the one frame glued to each burst is lost
        assert p.host.counters.rejected_total >= 1
        assert p.host.counters.disconnects == 0 and p.host.connected
        p.chassis.send(WheelOdometry(0.3, 0.3))  # still alive after all that
        assert wait_until(lambda: any(r.message == quantized(WheelOdometry(0.3, 0.3)) for r in p.host.poll()))
    finally:
        p.close()


def test_received_frames_beyond_the_queue_are_dropped_oldest_first_and_counted():
    p = Pair("serial", config=LinkConfig(rx_queue=5, read_timeout=0.02))
    try:
        for i in range(20):
            p.chassis.send(DriveCommand(0.01 * i, 0.0))
        assert wait_until(lambda: p.host.counters.frames_in == 20)
        got = p.host.poll()
        assert [r.counter for r in got] == [15 % 16, 16 % 16, 17 % 16, 18 % 16, 19 % 16]
        assert p.host.counters.rx_overflow == 15
    finally:
        p.close()


def test_a_port_in_use_or_missing_gives_one_line():
    with serve_pty("serial") as server, open_link(server.path):
        with pytest.raises(LinkError, match="busy") as info:
            open_link(server.path)
        assert "\n" not in str(info.value)
    with serve_pty("slcan") as server, open_link(server.port_string):
        with pytest.raises(LinkError, match="busy"):
            open_link(server.port_string)
        with pytest.raises(LinkError, match="busy"):
            open_link(server.path)  # nor as a serial port
    with pytest.raises(LinkError, match="no such port"):
        open_link("/dev/ttyORCHARD-missing")
    with pytest.raises(LinkError, match="no such port"):
        open_link("slcan:/dev/ttyORCHARD-missing")


def test_can_interfaces_that_are_absent_give_one_line():
    import socket

    with socket.socket() as s:  # a loopback port nothing listens on
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    with pytest.raises(LinkError, match="cannot reach socketcand") as info:
        open_link(f"socketcand:127.0.0.1:{free}/can0")
    assert "\n" not in str(info.value)
    with pytest.raises(LinkError) as info:  # this kernel has no SocketCAN; a robot without can0 neither
        open_link("socketcan:orchard_missing0")
    assert "\n" not in str(info.value) and "socketcan:orchard_missing0" in str(info.value)


@pytest.mark.parametrize("kind", ["serial", "slcan"])
def test_the_chassis_pty_survives_the_host_closing_and_reopening(kind):
    with serve_pty(kind, config=FAST) as server:
        for round_ in range(3):
            with open_link(server.port_string, config=FAST) as host:
                if kind == "slcan":
                    assert wait_until(lambda: slcan_device(server.link).is_open)
                host.send(DriveCommand(0.1 * round_, 0.0))
                assert collect(server.link, 1)[0].message == quantized(DriveCommand(0.1 * round_, 0.0))
                server.link.send(WheelOdometry(0.1, 0.1))
                assert len(collect(host, 1)) == 1
            if kind == "slcan":  # python-can closes the adapter (C) on shutdown
                assert wait_until(lambda: not slcan_device(server.link).is_open)
        assert server.link.counters.disconnects == 0


def test_a_vanished_port_is_reopened_when_it_comes_back(tmp_path):
    """The host opens a stable name (a udev-style symlink); the chassis goes away and comes back."""
    name = tmp_path / "ttyCHASSIS"
    first = serve_pty("serial", config=FAST)
    os.symlink(first.path, name)
    host = open_link(str(name), config=FAST)
    second = None
    try:
        first.link.send(WheelOdometry(0.1, 0.1))
        assert len(collect(host, 1)) == 1
        first.close()
        assert wait_until(lambda: not host.connected)
        host.send(DriveCommand(0.0, 0.0))
        assert host.counters.tx_dropped == {"disconnected": 1}
        second = serve_pty("serial", config=FAST)
        os.replace(tmp_path / "ttyCHASSIS", tmp_path / "old")
        os.symlink(second.path, name)
        assert wait_until(lambda: host.connected)
        host.send(DriveCommand(0.2, 0.0))
        got = collect(second.link, 1)
        assert got[0].message == quantized(DriveCommand(0.2, 0.0))
        second.link.send(WheelOdometry(0.1, 0.1))
        assert len(collect(host, 1)) == 1
        c = host.counters
        assert (c.disconnects, c.reconnects) == (1, 1)
        assert c.e2e == {"first": 2}  # the reopened port starts a fresh sequence; history is kept
    finally:
        host.close()
        if second is not None:
            second.close()


def test_a_chassis_whose_host_does_not_read_never_blocks():
    with serve_pty("serial", config=LinkConfig(write_timeout=0.01)) as server:
        done = threading.Event()

        def flood():
            for _i in range(3000):  # ~40 KiB, more than the pty buffers
                server.link.send(WheelOdometry(0.0, 0.0))
            done.set()

        threading.Thread(target=flood, daemon=True).start()
        assert done.wait(timeout=30)
        c = server.link.counters
        assert c.frames_out + c.tx_dropped["timeout"] == 3000
        assert c.tx_dropped["timeout"] > 0


def test_byte_pty_carries_raw_bytes_both_ways_and_drops_when_unread():
    import serial

    with serve_pty_bytes(write_timeout=0.01) as gnss:
        with serial.Serial(gnss.path, 115200, timeout=2) as host:
            line = b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n"
            assert gnss.write(line) == len(line)
            assert host.read(len(line)) == line
            host.write(b"$PUBX,41*00\r\n")
            assert (
                wait_until(lambda: gnss.read_available() == b"$PUBX,41*00\r\n" or None, timeout=5) is not None
            )
        written = sum(gnss.write(b"x" * 1024) for _ in range(40))
        assert written < 40 * 1024 and gnss.dropped_bytes == 40 * 1024 - written
