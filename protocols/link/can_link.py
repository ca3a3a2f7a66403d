"""Links over a CAN bus through python-can: ``socketcan`` (robots), ``slcan`` (USB adapters),
``socketcand`` (a remote bus over TCP) and ``virtual`` (one process).

The tap receives each frame as a 16-byte SocketCAN ``struct can_frame`` (little-endian u32 id,
u8 length, 3 padding bytes, 8 data bytes zero-padded), the format candump and Wireshark know.
"""

from __future__ import annotations

import errno
import fcntl
import functools
import os
import socket
import struct
import time
from typing import Any

import can
import serial

from protocols import codec
from protocols.errors import LinkError
from protocols.link.base import Clock, Link, PortVanished, RawRead, Tap, TxDropped
from protocols.link.can_auth import companions
from protocols.link.config import LinkConfig
from protocols.link.ports import PortSpec
from protocols.link.streams import describe_open_error, write_bounded

_CAN_FRAME = struct.Struct("<IB3x8s")


def can_frame_bytes(can_id: int, data: bytes) -> bytes:
    """A classic frame as SocketCAN's 16-byte ``struct can_frame`` (the tap's format)."""
    return _CAN_FRAME.pack(can_id, len(data), bytes(data))


def bus_kwargs(spec: PortSpec, config: LinkConfig, baudrate: int) -> dict[str, Any]:
    """The ``can.Bus`` arguments for a parsed port string (pure; tested without a bus)."""
    if spec.interface == "socketcan":
        return {"interface": "socketcan", "channel": spec.target}
    if spec.interface == "virtual":
        return {"interface": "virtual", "channel": spec.target, "receive_own_messages": False}
    if spec.interface == "slcan":
        return {
            "interface": "slcan",
            "channel": spec.target,
            "tty_baudrate": spec.tty_baudrate or baudrate,
            "bitrate": config.can_bitrate,
            "sleep_after_open": config.slcan_settle,
            "timeout": min(config.read_timeout, 0.01),
        }  # [s] one pyserial read; recv's timeout ends the wait
    if spec.interface == "socketcand":
        return {"interface": "socketcand", "channel": spec.target, "host": spec.host, "port": spec.tcp_port}
    raise LinkError(f"{spec}: not a CAN interface")


@functools.cache
def _bounded_slcan_bus() -> type:
    """python-can's slcan interface with its serial I/O made robust and fast on a posix tty.

    - Write: a command line goes to the non-blocking fd with a bounded wait. pyserial's own
      ``write`` raises a timeout when the deadline passed *after* the bytes were fully written
      (any 50+ ms stall of the machine), which would count frames that were sent as dropped.
    - Read: what is waiting is read in one call and split into lines here; python-can reads one
      byte per system call (about 2000 frames/s at most on this machine), and on a non-UTF-8 byte
      it kept the line in its buffer so every later line failed too. A line that does not decode
      or parse is counted in ``garbage_lines`` and skipped.
    Command formatting, line parsing and the open/close sequence stay python-can's.
    """
    from can.exceptions import error_check
    from can.interfaces.slcan import slcanBus

    class BoundedSlcanBus(slcanBus):
        write_timeout = 0.05  # [s], set per link
        garbage_lines = 0  # lines that were not ASCII or did not parse

        def _write(self, string: str) -> None:
            port = self.serialPortOrig
            if type(port) is not serial.Serial or port.fd is None:
                return super()._write(string)
            line = string.encode() + self.LINE_TERMINATOR
            try:
                written = write_bounded(port.fd, line, self.write_timeout)
            except PortVanished as err:
                raise can.CanOperationError("Could not write to serial device") from err
            if written < len(line):
                raise can.CanOperationError(
                    "Could not write to serial device"
                ) from serial.SerialTimeoutException()

        def _read(self, timeout: float | None) -> str | None:
            port = self.serialPortOrig
            expiry = serial.Timeout(timeout)
            with error_check("Could not read from serial device"):
                while True:
                    line = self._take_line()
                    if line is not None:
                        return line
                    chunk = port.read(max(1, port.in_waiting))  # waits at most the port's timeout
                    if chunk:
                        self._buffer.extend(chunk)
                    elif expiry.expired():
                        return None

        def _take_line(self) -> str | None:
            ends = [i for i in (self._buffer.find(self._OK), self._buffer.find(self._ERROR)) if i >= 0]
            if not ends:
                if len(self._buffer) > 4096:  # no terminator in a long run: garbage, not a frame
                    self._buffer.clear()
                    self.garbage_lines += 1
                return None
            cut = min(ends) + 1
            raw = bytes(self._buffer[:cut])
            del self._buffer[:cut]
            try:
                return raw.decode("ascii")
            except UnicodeDecodeError:
                self.garbage_lines += 1
                return ""  # python-can treats an empty line as "no frame"

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            try:
                return super()._recv_internal(timeout)
            except (ValueError, IndexError):  # a line with bad hex or length: already consumed
                self.garbage_lines += 1
                return None, False

    return BoundedSlcanBus


class CanLink(Link):
    """Messages as classic CAN frames on a python-can bus. Extended, remote, error and FD frames
    are counted as rejected (this protocol uses 11-bit data frames only). Signed (``key_file``):
    each command is followed by its CommandTimestamp and CommandSignature frames (SPEC.md 4.4)."""

    SIGNS = True
    VERIFIES = True

    def __init__(
        self,
        spec: PortSpec,
        config: LinkConfig,
        *,
        baudrate: int,
        tap: Tap | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        super().__init__(str(spec), config, tap, clock)
        self._spec = spec
        self._kwargs = bus_kwargs(spec, config, baudrate)
        self._bus: can.BusABC | None = None
        self._bus_rejects: dict[str, int] = {}
        self._lock_fd: int | None = None
        self._start()

    def _lock_tty(self) -> None:
        """Hold an exclusive flock on an slcan adapter's tty (what pyserial's ``exclusive`` does),
        taken *before* python-can writes its open commands, so a second host gets a one-line
        "busy" error instead of closing the first host's bus and sharing its bytes."""
        if not self._config.exclusive or self._spec.interface != "slcan" or "://" in self._spec.target:
            return
        try:
            fd = os.open(self._spec.target, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError as err:
            raise LinkError(describe_open_error(self.name, err)) from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            raise LinkError(describe_open_error(self.name, err)) from err
        self._lock_fd = fd

    def _unlock_tty(self) -> None:
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.close(fd)  # closing the descriptor releases the flock

    def _open_raw(self) -> None:
        self._lock_tty()
        try:
            self._open_bus()
        except BaseException:
            self._unlock_tty()
            raise

    def _probe_socketcand(self) -> None:
        """Fail fast when nothing listens: python-can's socketcand retries a refused connection in
        a busy loop for 10 s, logging a warning on every attempt."""
        try:
            socket.create_connection((self._spec.host, self._spec.tcp_port), timeout=1.0).close()
        except OSError as err:
            reason = err.strerror or str(err) or type(err).__name__
            raise LinkError(f"{self.name}: cannot reach socketcand ({reason})") from err

    def _open_bus(self) -> None:
        if self._spec.interface == "socketcand":
            self._probe_socketcand()
        try:
            if self._spec.interface == "slcan":
                kwargs = {k: v for k, v in self._kwargs.items() if k != "interface"}
                bus = _bounded_slcan_bus()(**kwargs)
                bus.write_timeout = self._config.write_timeout
                self._bus = bus
            else:
                self._bus = can.Bus(**self._kwargs)
                sock = getattr(self._bus, "_SocketCanDaemonBus__socket", None)
                if sock is not None:  # python-can's socketcand ignores send timeouts: bound them
                    sock.settimeout(self._config.write_timeout)
        except (can.CanError, OSError, ValueError, serial.SerialException) as err:
            cause = err.__cause__ if err.__cause__ is not None else err
            raise LinkError(describe_open_error(self.name, cause)) from err

    def _close_raw(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            garbage = getattr(bus, "garbage_lines", 0)
            if garbage:  # keep the count across reopens
                self._bus_rejects["slcan_garbage"] = self._bus_rejects.get("slcan_garbage", 0) + garbage
            try:
                bus.shutdown()
            except (can.CanError, OSError, serial.SerialException):
                pass  # the device is already gone
        self._unlock_tty()

    def _read_raw(self, timeout: float) -> RawRead | None:
        bus = self._bus
        if bus is None:
            raise PortVanished("not open")
        try:
            msg = bus.recv(timeout)
        except (can.CanError, OSError, serial.SerialException, ValueError, TypeError, AttributeError) as err:
            raise PortVanished(str(err)) from err
        if msg is None:
            return None
        reason = _rejection(msg)
        data = bytes(msg.data or b"")
        if reason:
            self._bus_rejects[reason] = self._bus_rejects.get(reason, 0) + 1
            return RawRead(can_frame_bytes(msg.arbitration_id & 0x1FFFFFFF, data[:8]), [])
        return RawRead(can_frame_bytes(msg.arbitration_id, data), [(msg.arbitration_id, data)])

    def _write_raw(self, can_id: int, data: bytes) -> bytes:
        bus = self._bus
        if bus is None:
            raise PortVanished("not open")
        frame = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        try:
            bus.send(frame, timeout=self._config.write_timeout)
        except can.CanOperationError as err:
            if isinstance(err.__cause__, serial.SerialTimeoutException) or err.error_code == errno.ENOBUFS:
                raise TxDropped("timeout") from err
            raise PortVanished(str(err)) from err
        except (can.CanError, OSError, serial.SerialException) as err:
            raise PortVanished(str(err)) from err
        return can_frame_bytes(can_id, data)

    def _write_signed(self, can_id: int, data: bytes, signature: bytes) -> bytes:
        """The command, then its two companions, each with its own rolling counter (send lock held)."""
        wire = self._write_raw(can_id, data)
        for message in companions(signature):
            kind = type(message)
            counter = self._tx_counter.get(kind, 0)
            self._tx_counter[kind] = (counter + 1) & 0xF
            wire += self._write_raw(*codec.encode(message, counter))
        return wire

    def _wire_rejected(self) -> dict[str, int]:
        garbage = getattr(self._bus, "garbage_lines", 0) + self._bus_rejects.get("slcan_garbage", 0)
        return self._bus_rejects | ({"slcan_garbage": garbage} if garbage else {})


def _rejection(msg: can.Message) -> str:
    if msg.is_error_frame:
        return "error_frame"
    if msg.is_remote_frame:
        return "remote_frame"
    if msg.is_extended_id:
        return "extended_id"
    if msg.is_fd:
        return "fd_frame"
    return ""
