"""Links over a byte stream: COBS-framed serial (host or chassis side) and the slcan device side."""

from __future__ import annotations

import abc
import time
from collections.abc import Mapping, Sequence
from typing import Protocol

from protocols.framing import FrameDecoder, KeyedFrame, PlainFrame, encode_frame
from protocols.link.base import Clock, Link, PortVanished, RawRead, Tap, TxDropped
from protocols.link.config import LinkConfig
from protocols.link.slcan_device import SlcanDevice, SlcanIdentity
from protocols.signing import Verifier


class ByteStream(Protocol):
    def open(self) -> None: ...
    def close(self) -> None: ...
    def read(self, timeout: float) -> bytes: ...
    def write(self, data: bytes) -> None: ...


class _StreamLink(Link):
    """A Link over a :class:`ByteStream`; subclasses turn chunks into frames and frames into bytes."""

    def __init__(
        self,
        name: str,
        stream: ByteStream,
        config: LinkConfig,
        tap: Tap | None,
        clock: Clock,
        verifier: Verifier | None = None,
    ) -> None:
        super().__init__(name, config, tap, clock, verifier)
        self._stream = stream

    def _open_raw(self) -> None:
        self._stream.open()

    def _close_raw(self) -> None:
        self._stream.close()

    def _read_raw(self, timeout: float) -> RawRead | None:
        chunk = self._stream.read(timeout)
        return RawRead(chunk, self._parse_chunk(chunk)) if chunk else None

    def _write_raw(self, can_id: int, data: bytes) -> bytes:
        wire = self._encode_wire(can_id, data)
        self._stream.write(wire)
        return wire

    @abc.abstractmethod
    def _parse_chunk(self, chunk: bytes) -> Sequence[PlainFrame | KeyedFrame]:
        """The frames completed by ``chunk`` (reader thread)."""

    @abc.abstractmethod
    def _encode_wire(self, can_id: int, data: bytes) -> bytes:
        """The bytes that carry one frame; raise TxDropped if it cannot be sent now."""


class FramedLink(_StreamLink):
    """Messages as serial frames (``protocols.framing``: id, payload, CRC-16, COBS, 0x00) over a
    byte stream. The decoder lives as long as the link, so its rejection counts survive reopens.

    Signed frames (SPEC.md 4.3): sent when ``config.key_file`` is set; with a ``verifier`` the
    decoder hands each frame's signature block to it, without one it rejects them as ``signed``."""

    SIGNS = True
    VERIFIES = True

    def __init__(
        self,
        name: str,
        stream: ByteStream,
        config: LinkConfig,
        tap: Tap | None = None,
        clock: Clock = time.monotonic,
        verifier: Verifier | None = None,
    ) -> None:
        super().__init__(name, stream, config, tap, clock, verifier)
        self._decoder = FrameDecoder(keyed=verifier is not None)
        self._start()

    def _open_raw(self) -> None:
        super()._open_raw()
        self._decoder.reset()  # a partial frame from before the reopen is not completed by new bytes

    def _parse_chunk(self, chunk: bytes) -> Sequence[PlainFrame | KeyedFrame]:
        return self._decoder.feed(chunk)

    def _encode_wire(self, can_id: int, data: bytes) -> bytes:
        return encode_frame(can_id, data)

    def _write_signed(self, can_id: int, data: bytes, signature: bytes) -> bytes:
        wire = encode_frame(can_id, data, signature)
        self._stream.write(wire)
        return wire

    def _wire_rejected(self) -> Mapping[str, int]:
        return self._decoder.rejected


class SlcanDeviceLink(_StreamLink):
    """The chassis side of an emulated slcan USB adapter: answers the host's slcan commands and
    carries frames as slcan ASCII. Frames sent while the host has not opened the bus are dropped
    and counted as ``tx_dropped["bus_closed"]`` (a real adapter has no bus to put them on)."""

    VERIFIES = True  # CAN frames: a command and its companions (SPEC.md 4.4)

    def __init__(
        self,
        name: str,
        stream: ByteStream,
        config: LinkConfig,
        tap: Tap | None = None,
        clock: Clock = time.monotonic,
        identity: SlcanIdentity = SlcanIdentity(),
        verifier: Verifier | None = None,
    ) -> None:
        super().__init__(name, stream, config, tap, clock, verifier)
        self.device = SlcanDevice(identity)
        self._start()

    def _parse_chunk(self, chunk: bytes) -> Sequence[PlainFrame | KeyedFrame]:
        frames, reply = self.device.feed(chunk)
        if reply:
            with self._tx_lock:
                try:
                    self._stream.write(reply)
                    self._call_tap("tx", reply)
                except TxDropped as err:
                    self._count_drop("reply_" + err.reason)
                except PortVanished:
                    self._vanished = True
        return frames

    def _encode_wire(self, can_id: int, data: bytes) -> bytes:
        if not self.device.is_open:
            raise TxDropped("bus_closed")
        return self.device.format_frame(can_id, data, self._clock())

    def _wire_rejected(self) -> Mapping[str, int]:
        return self.device.rejected
