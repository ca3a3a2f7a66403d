"""The GNSS receiver's serial port on the host: a reader thread that timestamps raw NMEA chunks.

Parsing happens on the loop thread (``orchard_hil.estimation.GnssInput``), not here, so that a replay
that feeds the logged chunks with their arrival times parses exactly what the live run parsed: inside
the tick, or ahead of it while the loop waits for its deadline (``idle_parse``,
:mod:`orchard_hil.run.gnss_prefetch`); :meth:`GnssPort.wait` wakes that wait when a chunk arrives.
The port is the link layer's :class:`protocols.link.streams.SerialStream` (same open errors, same
exclusive lock); it is reopened when it vanishes (USB unplugged) and comes back.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

from protocols.configfile import positive, spec
from protocols.errors import LinkError
from protocols.link.base import PortVanished
from protocols.link.streams import SerialStream


@dataclass(frozen=True)
class GnssPortConfig:
    """``[gnss]``: the GNSS receiver's serial port (NMEA 0183)."""

    port: str = spec("", doc="serial port of the receiver, e.g. /dev/ttyACM0; empty: no GNSS")
    baudrate: int = spec(115_200, unit="Bd", check=lambda b: b > 0, rule="> 0", doc="receiver baud rate")
    exclusive: bool = spec(True, doc="lock the port so a second process gets a clear error")
    reopen_interval: float = positive("s", 0.5, "time between attempts to reopen a vanished port")
    idle_parse: bool = spec(
        True, doc="parse NMEA chunks while the loop waits for its next tick, not inside the tick"
    )
    idle_parse_margin: float = spec(
        0.00015,
        unit="s",
        check=lambda m: 0 <= m < 0.01,
        rule="in [0, 0.01)",
        doc="no line is parsed ahead with less than this left before the tick's deadline (left to the tick)",
    )
    idle_parse_hold: float = spec(
        0.01,
        unit="s",
        check=lambda h: 0 <= h <= 0.1,
        rule="in [0, 0.1]",
        doc="a chunk not wholly parsed ahead waits for the next waits, at most this long after it "
        "arrived, instead of being parsed inside the next tick (its fixes then fused that much "
        "late at most, as a 100 Hz loop fuses them anyway); 0: the next tick parses its rest",
    )


@dataclass(frozen=True, slots=True)
class Chunk:
    t_arrival: float  # [s] time.monotonic() when read
    data: bytes


class GnssPort:
    """Reads a GNSS serial port in a thread; ``poll()`` returns the chunks read since the last call."""

    def __init__(self, config: GnssPortConfig, max_chunks: int = 10_000) -> None:
        self.config = config
        self._stream = SerialStream(
            config.port,
            baudrate=config.baudrate,
            exclusive=config.exclusive,
            read_timeout=0.05,
            write_timeout=0.05,
        )
        self._stream.open()  # LinkError with a one-line reason if it cannot
        self._chunks: deque[Chunk] = deque(maxlen=max_chunks)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._arrived = threading.Event()  # set with each chunk, cleared by poll()
        self.bytes_in = 0
        self.reopens = 0
        self.connected = True
        self._thread = threading.Thread(target=self._run, name=f"gnss-reader {config.port}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.connected:
                if self._stop.wait(self.config.reopen_interval):
                    break
                try:
                    self._stream.open()
                except LinkError:
                    continue
                self.connected = True
                self.reopens += 1
            try:
                data = self._stream.read(0.05)
            except PortVanished:
                self.connected = False
                self._stream.close()
                continue
            if data:
                t = time.monotonic()
                self.bytes_in += len(data)
                with self._lock:
                    self._chunks.append(Chunk(t, data))
                    self._arrived.set()
        self._stream.close()

    def poll(self) -> list[Chunk]:
        with self._lock:
            chunks = list(self._chunks)
            self._chunks.clear()
            self._arrived.clear()
        return chunks

    @property
    def ready(self) -> bool:
        """Whether a chunk is waiting to be polled."""
        return self._arrived.is_set()

    def wait(self, timeout: float) -> bool:
        """Block until a chunk is waiting to be polled or ``timeout`` [s] has passed; whether one is."""
        return self._arrived.wait(timeout)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def __enter__(self) -> GnssPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
