"""The chassis side of a pseudo-terminal: the emulator serves its ports on ptys that the host opens
like any ``/dev/ttyUSB0``.

Each pty is in raw mode (no echo, no line discipline). The server keeps its own fd on the slave
side open, so the host may close and reopen the slave path any number of times without the
master seeing EIO or a hang-up; pyserial flushes the stale input when the host reopens.
"""

from __future__ import annotations

import os
import termios
import threading
import tty
from typing import Literal

from protocols.errors import LinkError
from protocols.link.base import Link, PortVanished, Tap, TxDropped
from protocols.link.config import LinkConfig
from protocols.link.slcan_device import SlcanIdentity
from protocols.link.streams import FdStream
from protocols.signing import Verifier


class _Pty:
    """A raw-mode pty pair; ``path`` is the slave device the host opens."""

    def __init__(self) -> None:
        try:
            self.master, self._slave = os.openpty()
        except OSError as err:
            raise LinkError(f"cannot create a pseudo-terminal ({err.strerror})") from err
        tty.setraw(self._slave, termios.TCSANOW)
        self.path = os.ttyname(self._slave)
        self._closed = False

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass  # already closed


class PtyServer:
    """A pty whose master side is a :class:`Link` (COBS-framed serial, or an slcan adapter).

    ``path``: the slave path the host opens (``/dev/pts/7``); ``link``: the chassis side;
    ``port_string``: what the host passes to ``open_link`` (``/dev/pts/7`` or
    ``slcan:/dev/pts/7@1000000``); ``inject(raw)``: put bytes on the host's line as they are
    (fault injection: garbage, truncated frames). With a ``verifier`` the chassis side accepts only
    frames that verify (SPEC.md 4.3) and counts the others in ``link.counters.rejected``.
    """

    def __init__(
        self,
        kind: Literal["serial", "slcan"],
        config: LinkConfig = LinkConfig(),
        tap: Tap | None = None,
        identity: SlcanIdentity = SlcanIdentity(),
        verifier: Verifier | None = None,
    ) -> None:
        from protocols.link.stream_link import FramedLink, SlcanDeviceLink

        if kind not in ("serial", "slcan"):
            raise LinkError(f"unknown pty kind {kind!r} (expected 'serial' or 'slcan')")
        self.kind = kind
        self._pty = _Pty()
        self.path = self._pty.path
        self._stream = FdStream(self._pty.master, write_timeout=config.write_timeout, name=self.path)
        self.link: Link
        try:
            if kind == "serial":
                self.link = FramedLink(f"pty {self.path}", self._stream, config, tap, verifier=verifier)
            else:
                self.link = SlcanDeviceLink(
                    f"slcan pty {self.path}", self._stream, config, tap, identity=identity, verifier=verifier
                )
        except BaseException:
            self._pty.close()
            raise
        self.port_string = self.path if kind == "serial" else f"slcan:{self.path}@{config.baudrate}"

    def inject(self, raw: bytes) -> int:
        """Write raw bytes to the host's line, bypassing framing, with the same bounded wait as
        ``send`` (a full pty drops the rest); returns the bytes written."""
        with self.link._tx_lock:  # keep injected bytes from splitting a frame being written
            before = self._stream.dropped_bytes
            try:
                self._stream.write(raw)
            except TxDropped:
                pass
            except PortVanished:  # the pty itself failed (it was closed): nothing written
                return 0
            return len(raw) - (self._stream.dropped_bytes - before)

    def close(self) -> None:
        self.link.close()
        self._pty.close()

    def __enter__(self) -> PtyServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve_pty(
    kind: Literal["serial", "slcan"],
    *,
    config: LinkConfig = LinkConfig(),
    tap: Tap | None = None,
    verifier: Verifier | None = None,
) -> PtyServer:
    """Create a raw pty serving the chassis protocol: ``"serial"`` (COBS frames) or ``"slcan"``
    (the device side of an slcan USB-CAN adapter, for python-can's ``slcan`` interface); with a
    ``verifier``, only authenticated host frames are delivered."""
    return PtyServer(kind, config, tap, verifier=verifier)


class BytePty:
    """A plain raw byte pty (the GNSS receiver's NMEA port).

    ``write`` never blocks longer than ``write_timeout`` [s]; bytes a host does not read are
    dropped once the ~16 KiB buffer is full and counted in ``dropped_bytes``.
    """

    def __init__(self, write_timeout: float = 0.05) -> None:
        self._pty = _Pty()
        self.path = self._pty.path
        self._stream = FdStream(self._pty.master, write_timeout=write_timeout, name=self.path)
        self._lock = threading.Lock()
        self.bytes_written = 0

    @property
    def dropped_bytes(self) -> int:
        return self._stream.dropped_bytes

    def write(self, data: bytes) -> int:
        """Write bytes for the host; returns how many were written (the rest are counted as dropped)."""
        with self._lock:
            before = self._stream.dropped_bytes
            try:
                self._stream.write(data)
            except TxDropped:
                pass
            written = len(data) - (self._stream.dropped_bytes - before)
            self.bytes_written += written
            return written

    def read_available(self) -> bytes:
        """Whatever the host wrote since the last call (e.g. receiver configuration); never blocks."""
        chunks: list[bytes] = []
        while True:
            chunk = self._stream.read(0.0)
            if not chunk:
                return b"".join(chunks)
            chunks.append(chunk)

    def close(self) -> None:
        self._pty.close()

    def __enter__(self) -> BytePty:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve_pty_bytes(write_timeout: float = 0.05) -> BytePty:
    """Create a raw byte pty (no framing), e.g. for the emulated GNSS receiver."""
    return BytePty(write_timeout)


__all__ = ["BytePty", "PtyServer", "serve_pty", "serve_pty_bytes"]
