"""Byte streams under the serial-framed and slcan links: a pyserial port, or a pty master fd.

Both read with a timeout (so the reader thread can stop) and write with a bounded wait, so a peer
that does not read (a pty buffers ~16 KiB each way) can never block the sender for long.
"""

from __future__ import annotations

import errno
import os
import select
import time

import serial

from protocols.errors import LinkError
from protocols.link.base import PortVanished, TxDropped


class SerialStream:
    """A pyserial port opened with ``serial_for_url`` (device paths and any pyserial URL).

    Opened exclusively by default (pyserial ``exclusive=True``: flock), so a second process gets a
    one-line LinkError instead of stealing half the bytes.
    """

    def __init__(
        self, url: str, *, baudrate: int, exclusive: bool, read_timeout: float, write_timeout: float
    ) -> None:
        self.url = url
        self._baudrate = baudrate
        self._exclusive = exclusive
        self._read_timeout = read_timeout
        self._write_timeout = write_timeout
        self._port: serial.SerialBase | None = None

    def open(self) -> None:
        try:
            port = serial.serial_for_url(
                self.url,
                do_not_open=True,
                baudrate=self._baudrate,
                timeout=self._read_timeout,
                write_timeout=self._write_timeout,
            )
            if hasattr(port, "exclusive"):
                port.exclusive = self._exclusive
            port.open()
        except ValueError as err:  # pyserial: an unknown URL scheme or a bad setting
            raise LinkError(f"{self.url}: {err}") from err
        except (serial.SerialException, OSError) as err:
            raise LinkError(describe_open_error(self.url, err)) from err
        self._port = port

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass  # closing a port that vanished: nothing left to release

    def read(self, timeout: float) -> bytes:
        """Bytes available within ``timeout`` [s] (the port's read timeout); b"" if none."""
        port = self._port
        if port is None:
            raise PortVanished("not open")
        try:
            data: bytes = port.read(1)
            if data:
                waiting = port.in_waiting
                if waiting:
                    data += port.read(waiting)
            return data
        except (serial.SerialException, OSError, TypeError, AttributeError) as err:
            # TypeError/AttributeError: pyserial's fd became None under us (port closed)
            raise PortVanished(str(err)) from err

    def write(self, data: bytes) -> None:
        port = self._port
        if port is None:
            raise PortVanished("not open")
        if type(port) is serial.Serial and port.fd is not None:
            # pyserial's own write raises a timeout when the deadline passed *after* a complete
            # write (a stalled machine); write the non-blocking fd with our bounded wait instead.
            if write_bounded(port.fd, data, self._write_timeout) < len(data):
                raise TxDropped("timeout")
            return
        try:
            port.write(data)
        except serial.SerialTimeoutException as err:
            raise TxDropped("timeout") from err
        except (serial.SerialException, OSError) as err:
            raise PortVanished(str(err)) from err


def describe_open_error(port: str, err: BaseException) -> str:
    """One line saying why a port did not open, with the usual fix."""
    code = getattr(err, "errno", None)
    if code is None and err.args and isinstance(err.args[0], int):
        code = err.args[0]
    if code == errno.ENOENT:
        return f"{port}: no such port (unplugged, or a different name?)"
    if code == errno.EACCES:
        return f"{port}: permission denied (add the user to the 'dialout' group, then log in again)"
    if code in (errno.EAGAIN, errno.EBUSY):
        return f"{port}: port is busy (another process has it open)"
    if code == errno.ENODEV:
        return f"{port}: no such device (for CAN: is the interface up? `ip link show`)"
    if code == errno.EAFNOSUPPORT:
        return f"{port}: this kernel has no SocketCAN (load the can and can_raw modules)"
    text = str(err).splitlines()[0] if str(err) else type(err).__name__
    return f"{port}: cannot open ({text})"


class FdStream:
    """A non-blocking file descriptor (the master side of a pty) as a byte stream.

    ``write`` waits at most ``write_timeout`` [s] for room; after one timeout the stream is
    *stalled* and further writes drop at once until the peer reads again, so a chassis whose host
    is not reading keeps its own loop running. Dropped bytes are counted in ``dropped_bytes``.
    """

    def __init__(self, fd: int, *, write_timeout: float, name: str = "fd") -> None:
        self.fd = fd
        self.name = name
        self._write_timeout = write_timeout
        self._stalled = False
        self.dropped_bytes = 0
        os.set_blocking(fd, False)

    def open(self) -> None:
        """The fd is owned by the pty server: nothing to open."""

    def close(self) -> None:
        """The fd is owned by the pty server: it closes it."""

    def read(self, timeout: float) -> bytes:
        try:
            ready, _, _ = select.select([self.fd], [], [], timeout)
            if not ready:
                return b""
            data = os.read(self.fd, 65536)
        except BlockingIOError:
            return b""
        except (OSError, ValueError) as err:
            raise PortVanished(str(err)) from err
        if not data:
            raise PortVanished("end of file")
        return data

    def write(self, data: bytes) -> None:
        written = write_bounded(self.fd, data, 0.0 if self._stalled else self._write_timeout)
        if written < len(data):
            self.dropped_bytes += len(data) - written
            self._stalled = True
            raise TxDropped("timeout")
        self._stalled = False


def write_bounded(fd: int, data: bytes, timeout: float) -> int:
    """Write ``data`` to non-blocking ``fd`` waiting at most ``timeout`` [s] for room in total;
    return the number of bytes written. Raises PortVanished on a write error."""
    view = memoryview(data)
    done = 0
    deadline = time.monotonic() + timeout
    while done < len(view):
        try:
            done += os.write(fd, view[done:])
            continue
        except BlockingIOError:
            pass
        except OSError as err:
            raise PortVanished(str(err)) from err
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        try:
            select.select([], [fd], [], remaining)
        except (OSError, ValueError) as err:
            raise PortVanished(str(err)) from err
    return done
