"""The :class:`Link` base class: one object that sends and receives decoded messages.

Modelled on python-can's ``BusABC``: the base class owns everything that is the same for every
transport -- the reader thread, the receive queue and its timeouts, the per-message rolling
counters, E2E tracking, frame and byte counters, the raw-bytes tap, and reopening a port that
vanished (USB unplugged, emulator restarted). A backend implements only raw plumbing:

``_open_raw()``            open the port (raise LinkError with one line);
``_close_raw()``           close it (never raises);
``_read_raw(timeout)``     block at most ``timeout`` [s]; return a :class:`RawRead` or None;
``_write_raw(id, data)``   write one frame; return the wire bytes written;
``_wire_rejected()``       the backend's own rejection counts by reason (framing, slcan syntax);
``_write_signed(id, data, signature)``  a backend that can carry signed frames (``SIGNS = True``).

Authenticated links (SPEC.md 4.3): with ``config.key_file`` set the link signs every frame it sends
(a :class:`~protocols.signing.Signer` on the wall clock, MAVLink time); given a
:class:`~protocols.signing.Verifier` it delivers only frames that verify and counts the others in
``rejected`` by verdict (``unsigned``, ``unknown_key``, ``bad_signature``, ``replayed``).

Backends raise :class:`PortVanished` when the port is gone and :class:`TxDropped` when one frame
could not be written in time; the base class counts both and never lets send() block longer than
the configured write timeout.
"""

from __future__ import annotations

import abc
import collections
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from protocols import codec
from protocols.e2e import E2ETracker, E2EVerdict
from protocols.errors import FrameError, LinkError
from protocols.framing import KeyedFrame, PlainFrame
from protocols.link.can_auth import CanAuthenticator
from protocols.link.config import LinkConfig
from protocols.messages import Message
from protocols.signing import AuthVerdict, Signer, SigningKey, Verifier, parse_block, timestamp_from_unix

#: ``tap(direction, t, raw)``: direction "rx" | "tx", t [s] time.monotonic(), raw wire bytes.
Tap = Callable[[str, float, bytes], None]
Clock = Callable[[], float]


class PortVanished(Exception):
    """Raised by a backend when its port is gone (read/write error, EOF). Internal to the link."""


class TxDropped(Exception):
    """Raised by a backend when one frame could not be written; ``reason`` is the counter key."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class RawRead:
    """What one raw read produced: the bytes as they came off the wire and the frames in them."""

    wire: bytes
    #: ``(can_id, data)``; a keyed serial decoder's come with their signature block (or None)
    frames: Sequence[PlainFrame | KeyedFrame]


@dataclass(frozen=True, slots=True)
class Received:
    """One decoded frame as it arrived.

    ``verdict`` is the E2E check of its rolling counter (OK, REPEATED, LOST, WRONG_SEQUENCE,
    FIRST); the frame is delivered whatever the verdict and the consumer decides what to do.
    ``t_arrival`` [s] is time.monotonic() when the reader thread got the bytes.
    """

    message: Message
    counter: int
    verdict: E2EVerdict
    t_arrival: float
    can_id: int
    data: bytes


@dataclass(frozen=True, slots=True)
class LinkCounters:
    """A snapshot of a link's counters since it was opened.

    ``frames_in`` counts frames that decoded (whatever their E2E verdict); ``rejected`` counts by
    reason those that did not (framing, CRC, unknown id, ...); ``e2e`` counts verdicts by name;
    ``tx_dropped`` counts frames not written by reason ("timeout", "disconnected", ...);
    ``rx_overflow`` counts received frames dropped because nobody called recv/poll in time.
    """

    frames_in: int = 0
    frames_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    e2e: dict[str, int] = field(default_factory=dict)
    tx_dropped: dict[str, int] = field(default_factory=dict)
    rx_overflow: int = 0
    disconnects: int = 0
    reconnects: int = 0
    tap_errors: int = 0

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    @property
    def tx_dropped_total(self) -> int:
        return sum(self.tx_dropped.values())


def _merge(*counts: Mapping[str, int]) -> dict[str, int]:
    out: collections.Counter[str] = collections.Counter()
    for c in counts:
        out.update(c)
    return {k: v for k, v in sorted(out.items()) if v}


class Link(abc.ABC):
    """Send and receive decoded messages over one port; a backend supplies the raw plumbing.

    Thread-safe: ``send`` may be called from any thread while the reader thread receives. Use as a
    context manager or call :meth:`close`.
    """

    #: whether the backend can carry a signature with a frame (``_write_signed``)
    SIGNS = False
    #: whether the backend's frames can be authenticated (serial: the signature block they carry)
    VERIFIES = False

    def __init__(
        self,
        name: str,
        config: LinkConfig,
        tap: Tap | None = None,
        clock: Clock = time.monotonic,
        verifier: Verifier | None = None,
    ) -> None:
        self.name = name
        self._config = config
        self._signer = _signer_for(name, config, self.SIGNS)
        if verifier is not None and not self.VERIFIES:
            raise LinkError(f"{name}: this link cannot authenticate the frames it receives")
        self._verifier = verifier
        self._can_auth = None if verifier is None else CanAuthenticator(verifier)  # CAN frames (SPEC.md 4.4)
        self._tap = tap
        self._clock = clock
        self._tx_lock = threading.Lock()  # serialises writes, open and close of the raw port
        self._state_lock = threading.Lock()  # guards the counters below
        self._rx_ready = threading.Condition(threading.Lock())
        self._rx: collections.deque[Received] = collections.deque()
        self._tx_counter: dict[type, int] = {}
        self._e2e = E2ETracker()
        self._e2e_before: collections.Counter[str] = collections.Counter()  # verdicts before a reopen
        self._frames_in = self._frames_out = self._bytes_in = self._bytes_out = 0
        self._rx_overflow = self._disconnects = self._reconnects = self._tap_errors = 0
        self._rejected: collections.Counter[str] = collections.Counter()
        self._wire_rejects: dict[str, int] = {}
        self._tx_dropped: collections.Counter[str] = collections.Counter()
        self._connected = False
        self._vanished = False  # a write saw the port vanish; the reader closes it
        self._closed = False
        self._stop = threading.Event()
        self._reader_failure: BaseException | None = None
        self._reader: threading.Thread | None = None

    # -- lifecycle ------------------------------------------------------------------------------

    def _start(self) -> None:
        """Open the port (errors propagate as LinkError) and start the reader thread."""
        self._open_raw()
        self._connected = True
        self._reader = threading.Thread(target=self._read_loop, name=f"link-reader {self.name}", daemon=True)
        self._reader.start()

    def close(self) -> None:
        """Stop the reader thread and close the port. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=max(2.0, 4 * self._config.read_timeout))
        with self._tx_lock:
            self._close_raw()
            self._connected = False
        with self._rx_ready:
            self._rx_ready.notify_all()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        """False while the port is gone (the reader thread keeps trying to reopen it) or closed."""
        return self._connected and not self._closed

    # -- sending --------------------------------------------------------------------------------

    def send(self, message: Message) -> None:
        """Assign the message's next rolling counter, encode, write. Never blocks longer than
        ``write_timeout``; a frame that cannot be written is counted in ``tx_dropped``.

        Raises ProtocolError (FrameError) if the message cannot be encoded, LinkError if closed.
        """
        if self._closed:
            raise LinkError(f"{self.name}: link is closed")
        kind = type(message)
        with self._tx_lock:
            counter = self._tx_counter.get(kind, 0)
            can_id, data = codec.encode(message, counter)
            self._tx_counter[kind] = (counter + 1) & 0xF
            if not self._connected or self._vanished:
                self._count_drop("disconnected")
                return
            try:
                if self._signer is None:
                    wire = self._write_raw(can_id, data)
                else:
                    wire = self._write_signed(can_id, data, self._signer.sign(can_id, data))
            except TxDropped as err:
                self._count_drop(err.reason)
                return
            except PortVanished:
                self._vanished = True  # only the reader thread closes and reopens the port
                self._count_drop("disconnected")
                return
            with self._state_lock:
                self._frames_out += 1
                self._bytes_out += len(wire)
            self._call_tap("tx", wire)

    def _count_drop(self, reason: str) -> None:
        with self._state_lock:
            self._tx_dropped[reason] += 1

    # -- receiving ------------------------------------------------------------------------------

    def recv(self, timeout: float | None = None) -> Received | None:
        """The oldest received frame, waiting at most ``timeout`` [s] (None: until one arrives or
        the link is closed). Returns None on timeout or after close."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._rx_ready:
            while not self._rx:
                self._raise_if_reader_failed()
                if self._closed:
                    return None
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None
                self._rx_ready.wait(remaining if remaining is not None else 0.5)
            return self._rx.popleft()

    def poll(self) -> list[Received]:
        """Everything received since the last call, oldest first. Never blocks."""
        self._raise_if_reader_failed()
        with self._rx_ready:
            out = list(self._rx)
            self._rx.clear()
        return out

    def _raise_if_reader_failed(self) -> None:
        if self._reader_failure is not None:
            err = self._reader_failure
            raise LinkError(f"{self.name}: reader thread failed: {type(err).__name__}: {err}") from err

    @property
    def counters(self) -> LinkCounters:
        """A consistent snapshot of every counter."""
        with self._state_lock:
            return LinkCounters(
                frames_in=self._frames_in,
                frames_out=self._frames_out,
                bytes_in=self._bytes_in,
                bytes_out=self._bytes_out,
                rejected=_merge(self._rejected, self._wire_rejects),
                e2e=_merge(self._e2e_before, {v.value: n for v, n in self._e2e.counts.items()}),
                tx_dropped=_merge(self._tx_dropped),
                rx_overflow=self._rx_overflow,
                disconnects=self._disconnects,
                reconnects=self._reconnects,
                tap_errors=self._tap_errors,
            )

    # -- the reader thread ----------------------------------------------------------------------

    def _read_loop(self) -> None:
        try:
            while not self._stop.is_set():
                if self._vanished:
                    self._lose_port()
                if not self._connected:
                    self._try_reopen()
                    continue
                try:
                    read = self._read_raw(self._config.read_timeout)
                except PortVanished:
                    self._lose_port()
                    continue
                if read is not None:
                    self._ingest(read, self._clock())
        except BaseException as err:  # a bug in a backend or the codec: surface it, do not hide it
            self._reader_failure = err
            with self._rx_ready:
                self._rx_ready.notify_all()
            raise

    def _try_reopen(self) -> None:
        if self._stop.wait(self._config.reopen_interval):
            return
        with self._tx_lock:
            if self._closed:
                return
            try:
                self._open_raw()
            except LinkError:
                return
            self._connected = True
        with self._state_lock:
            self._reconnects += 1
            self._e2e_before.update({v.value: n for v, n in self._e2e.counts.items()})
            self._e2e.reset()  # the peer may have restarted: its counters start afresh

    def _lose_port(self) -> None:
        """The port vanished: close it (reader thread only); it then tries to reopen it."""
        with self._tx_lock:
            self._vanished = False
            if self._connected:
                self._connected = False
                self._close_raw()
                with self._state_lock:
                    self._disconnects += 1

    def _ingest(self, read: RawRead, t_arrival: float) -> None:
        if read.wire:
            self._call_tap("rx", read.wire, t_arrival)
        received: list[Received] = []
        with self._state_lock:
            self._bytes_in += len(read.wire)
            self._wire_rejects = dict(self._wire_rejected())
            # without a verifier no frame carries a signature block: (can_id, data) of each
            frames = read.frames if self._verifier is None else self._authenticate(read.frames)
            for frame in frames:
                can_id, data = frame[0], frame[1]
                try:
                    message, counter = codec.decode(can_id, data)
                except FrameError as err:
                    self._rejected[err.reason] += 1
                    continue
                verdict = self._e2e.check(can_id, counter)
                self._frames_in += 1
                received.append(Received(message, counter, verdict, t_arrival, can_id, bytes(data)))
        if received:
            self._enqueue(received)

    def _authenticate(self, frames: Sequence[PlainFrame | KeyedFrame]) -> list[tuple[int, bytes]]:
        """The frames that verify (SPEC.md 4.3, 4.4); the others are counted in ``rejected`` by
        verdict and never decoded. Serial frames come with their signature block (or None); CAN
        frames are paired with their companions. Called with the state lock held."""
        out: list[tuple[int, bytes]] = []
        for frame in frames:
            can_id, data = frame[0], frame[1]
            if len(frame) > 2:
                block = frame[2]
                assert self._verifier is not None  # only called with a verifier
                verdict = self._verifier.verify(can_id, data, None if block is None else parse_block(block))
                if verdict is AuthVerdict.OK:
                    out.append((can_id, data))
                else:
                    self._rejected[verdict.value] += 1
                continue
            assert self._can_auth is not None  # made with the verifier
            released, reasons = self._can_auth.feed(can_id, data)
            out += released
            for reason in reasons:
                self._rejected[reason] += 1
        return out

    def _enqueue(self, received: Iterable[Received]) -> None:
        overflow = 0
        with self._rx_ready:
            for r in received:
                if len(self._rx) >= self._config.rx_queue:
                    self._rx.popleft()
                    overflow += 1
                self._rx.append(r)
            self._rx_ready.notify_all()
        if overflow:
            with self._state_lock:
                self._rx_overflow += overflow

    def _call_tap(self, direction: str, wire: bytes, t: float | None = None) -> None:
        if self._tap is None:
            return
        try:
            self._tap(direction, self._clock() if t is None else t, wire)
        except Exception:  # a failing log writer must not take the control link down; counted
            with self._state_lock:
                self._tap_errors += 1

    # -- the backend's raw plumbing -------------------------------------------------------------

    @abc.abstractmethod
    def _open_raw(self) -> None:
        """Open the port; raise LinkError with a one-line reason."""

    @abc.abstractmethod
    def _close_raw(self) -> None:
        """Close the port; never raise."""

    @abc.abstractmethod
    def _read_raw(self, timeout: float) -> RawRead | None:
        """Block at most ``timeout`` [s]; return what arrived, or None. Raise PortVanished."""

    @abc.abstractmethod
    def _write_raw(self, can_id: int, data: bytes) -> bytes:
        """Write one frame; return the wire bytes. Raise TxDropped or PortVanished."""

    def _wire_rejected(self) -> Mapping[str, int]:
        """Rejections the backend counted below the codec (framing, slcan syntax...)."""
        return {}

    def _write_signed(self, can_id: int, data: bytes, signature: bytes) -> bytes:
        """Write one frame with its 15-byte signature block (backends with ``SIGNS``)."""
        raise NotImplementedError


def _signer_for(name: str, config: LinkConfig, supported: bool) -> Signer | None:
    """The signer of ``config.key_file`` (None when empty); LinkError with one line when the key
    file is refused or the backend cannot carry signatures."""
    if not config.key_file:
        return None
    if not supported:
        raise LinkError(f"{name}: this link cannot carry signed frames (key_file is set)")
    key = SigningKey.from_file(config.key_file)
    return Signer(key, config.key_id, clock=lambda: timestamp_from_unix(time.time()))
