"""Reading a session log back, including one cut short by a crash or kill -9.

:func:`read_session` scans the file once with the ``mcap`` StreamReader (records in file order,
chunks handed over whole) and returns a :class:`Session`: metadata, channels with their message
counts, and whether the file was cut short (and how much was recovered). It needs no summary
section, so a file whose writer was killed reads up to its last complete chunk.

:meth:`Session.iter_messages` streams the messages again, decoding JSON payloads (raw topics yield
their bytes). The records inside a chunk are parsed here with ``struct`` rather than through
``mcap``'s per-record objects: that inner loop is where replay spends its time
(``benchmarks/bench_log.py`` measures both side by side).

Nothing here raises on damaged content: a chunk that fails its CRC or does not decompress is
counted (``Session.bad_chunks``) and skipped; reading stops at the first record that is cut short
and the session says so. Only a file that is not MCAP at all raises :class:`NotMcap`.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NoReturn

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, McapError, RecordLengthLimitExceeded
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from orchard_hil.log.errors import LogError, NotMcap
from orchard_hil.log.metadata import resolved_config
from orchard_hil.log.raw import RAW_SCHEMA_TITLE, raw_bytes

if TYPE_CHECKING:
    from tqdm import tqdm

import lz4.frame as lz4_frame
import orjson
import zstandard

_loads: Callable[[bytes], Any] = orjson.loads

#: what zstandard (ZstdError) and lz4.frame (RuntimeError) raise on damaged data, and ours;
#: OverflowError: a damaged uncompressed size beyond 2^63 (zstandard's max_output_size is a ssize_t)
_DECOMPRESS_ERRORS: tuple[type[BaseException], ...] = (
    RuntimeError,
    ValueError,
    MemoryError,
    OverflowError,
) + (zstandard.ZstdError,)

MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQ")  # channel_id, sequence, log_time (publish_time follows)
_MESSAGE_HEAD = 9 + 2 + 4 + 8 + 8  # record header + fixed message fields [bytes]


@dataclass(frozen=True, slots=True)
class LoggedMessage:
    """One message: topic, log time [ns], payload (dict for JSON topics, bytes for raw), sequence.

    Raw (``/raw/...``) payloads are the exact bytes, whether the log stores them as base64 JSON
    (:mod:`orchard_hil.log.raw`) or, in older logs, as ``octet-stream``."""

    topic: str
    t_ns: int
    payload: Any
    sequence: int


@dataclass(frozen=True)
class ChannelInfo:
    """A channel of the session: schema name ('' for raw), message encoding, count and time span [ns]."""

    topic: str
    schema_name: str
    encoding: str
    count: int
    first_ns: int
    last_ns: int


@dataclass
class _ScanState:
    """What a scan learned besides the messages: channels, metadata, damage, how far it got."""

    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    header: Header | None = None
    complete: bool = False
    problem: str = ""
    bytes_recovered: int = 0
    chunks: int = 0
    bad_chunks: int = 0


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        return zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        return lz4_frame.decompress(chunk.data)
    if chunk.compression == "":
        return chunk.data
    raise ValueError(f"unknown compression {chunk.compression!r}")


def _chunk_bytes(chunk: Chunk, state: _ScanState) -> bytes | None:
    """The uncompressed records of ``chunk``, or None (counted) when it is damaged."""
    try:
        data = _decompress(chunk)
    except _DECOMPRESS_ERRORS:
        state.bad_chunks += 1
        return None
    if len(data) != chunk.uncompressed_size or (
        chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc
    ):
        state.bad_chunks += 1
        return None
    return data


def _scan(
    fh: IO[bytes], state: _ScanState, file_size: int, progress: Callable[[int], None] | None = None
) -> Iterator[tuple[int, int, int, bytes]]:
    """Yield (channel_id, sequence, log_time, data) of every message in file order; fill ``state``."""
    head = fh.read(len(MAGIC))
    if head != MAGIC[: len(head)] or not head:
        raise NotMcap(f"{getattr(fh, 'name', 'input')}: not an MCAP file" + (" (empty)" if not head else ""))
    if len(head) < len(MAGIC):
        state.problem = "cut inside the file header"
        return
    fh.seek(0)
    reader = StreamReader(fh, emit_chunks=True, record_size_limit=max(file_size, 1))
    records = reader.records
    unpack_record, unpack_message = _RECORD.unpack_from, _MESSAGE.unpack_from
    while True:
        try:
            record = next(records)
        except StopIteration:
            state.complete = True
            state.bytes_recovered = fh.tell()
            return
        except (McapError, struct.error, ValueError, UnicodeDecodeError, MemoryError, OverflowError) as err:
            # OverflowError: a damaged length field beyond 2^63 handed to read()
            state.problem = _describe_cut(err)
            return
        state.bytes_recovered = fh.tell()
        if progress is not None:
            progress(state.bytes_recovered)
        if isinstance(record, Chunk):
            state.chunks += 1
            data = _chunk_bytes(record, state)
            if data is None:
                continue
            off, end_all = 0, len(data)
            try:
                while off < end_all:
                    opcode, length = unpack_record(data, off)
                    end = off + 9 + length
                    if end > end_all:
                        raise ValueError("record runs past the end of its chunk")
                    if opcode == _OP_MESSAGE:
                        channel_id, seq, log_time = unpack_message(data, off + 9)
                        yield channel_id, seq, log_time, data[off + _MESSAGE_HEAD : end]
                    elif opcode == _OP_CHANNEL:
                        ch = Channel.read(ReadDataStream(BytesIO(data[off + 9 : end])))
                        state.channels.setdefault(ch.id, ch)
                    elif opcode == _OP_SCHEMA:
                        sc = Schema.read(ReadDataStream(BytesIO(data[off + 9 : end])))
                        state.schemas.setdefault(sc.id, sc)
                    off = end
            except (struct.error, ValueError, UnicodeDecodeError, McapError):
                state.bad_chunks += 1  # only without a chunk CRC can damage get this far
        elif isinstance(record, Message):
            yield record.channel_id, record.sequence, record.log_time, record.data
        elif isinstance(record, Channel):
            state.channels.setdefault(record.id, record)
        elif isinstance(record, Schema):
            state.schemas.setdefault(record.id, record)
        elif isinstance(record, Metadata):
            state.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Header):
            state.header = record
        # the summary section repeats schemas and channels; its indexes and statistics are not needed.
        # An id keeps its first definition (setdefault): a damaged repeat cannot rename a channel
        # after its messages were read under the first name.


def _is_raw(channel: Channel, schemas: dict[int, Schema]) -> bool:
    """A ``/raw/...`` channel written as JSON (:mod:`orchard_hil.log.raw`)."""
    schema = schemas.get(channel.schema_id)
    return channel.message_encoding == "json" and schema is not None and schema.name == RAW_SCHEMA_TITLE


def _raw_loads(data: bytes) -> bytes:
    """The exact bytes of a raw JSON message (ValueError when it holds none)."""
    payload = _loads(data)
    if type(payload) is not dict:
        raise ValueError("not an object")
    try:
        return raw_bytes(payload)
    except (ValueError, TypeError) as err:  # binascii.Error is a ValueError
        raise ValueError(str(err)) from err


def _describe_cut(err: Exception) -> str:
    # a record longer than the whole file can only be one whose end was cut off
    if isinstance(err, (struct.error, EndOfFile, RecordLengthLimitExceeded)):
        return "the last record is incomplete"
    if isinstance(err, InvalidMagic):
        return "the closing magic is missing"
    return f"unreadable record ({type(err).__name__}: {err})"


@dataclass(frozen=True)
class Session:
    """A session log as read back. ``truncated`` is True when the file ends before its footer."""

    path: Path
    metadata: dict[str, dict[str, str]]
    channels: dict[str, ChannelInfo]
    message_count: int
    truncated: bool
    problem: str
    bytes_recovered: int
    file_size: int
    chunks: int
    bad_chunks: int
    library: str = ""

    @property
    def start_ns(self) -> int:
        return min((c.first_ns for c in self.channels.values() if c.count), default=0)

    @property
    def end_ns(self) -> int:
        return max((c.last_ns for c in self.channels.values() if c.count), default=0)

    @property
    def duration(self) -> float:
        """Log time spanned by the messages [s]."""
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def config(self) -> dict[str, Any] | None:
        """The resolved config the session ran with (from its metadata), if recorded."""
        return resolved_config(self.metadata)

    def count(self, topic: str) -> int:
        info = self.channels.get(topic)
        return info.count if info else 0

    def iter_messages(
        self, topics: Iterable[str] | str | None = None, *, progress: bool = False
    ) -> Iterator[LoggedMessage]:
        """Messages in file order (the order they were written), JSON decoded; only ``topics`` if given.

        A JSON payload that does not decode to an object is skipped (the scan that built this
        Session counted it in ``message_count`` all the same).
        """
        wanted = {topics} if isinstance(topics, str) else (set(topics) if topics is not None else None)
        state = _ScanState()
        decoders: dict[int, tuple[str, Callable[[bytes], Any] | None] | None] = {}
        with _open(self.path) as fh, _progress_bar(self.file_size, progress, "reading") as update:
            for channel_id, seq, t_ns, data in _scan(fh, state, self.file_size, update):
                try:
                    dec = decoders[channel_id]
                except KeyError:
                    ch = state.channels.get(channel_id)
                    if ch is None or (wanted is not None and ch.topic not in wanted):
                        dec = None
                    elif _is_raw(ch, state.schemas):
                        dec = (ch.topic, _raw_loads)
                    else:
                        dec = (ch.topic, _loads if ch.message_encoding == "json" else None)
                    if ch is not None:
                        decoders[channel_id] = dec
                if dec is None:
                    continue
                topic, loads = dec
                if loads is None:
                    yield LoggedMessage(topic, t_ns, data, seq)
                    continue
                try:
                    payload = loads(data)
                except ValueError:
                    continue
                if loads is _raw_loads:
                    yield LoggedMessage(topic, t_ns, payload, seq)
                    continue
                if type(payload) is not dict:  # every JSON topic holds objects: damage that parsed
                    continue
                yield LoggedMessage(topic, t_ns, payload, seq)

    def messages(self, topic: str) -> list[LoggedMessage]:
        """All messages of one topic, in file order."""
        return list(self.iter_messages(topic))

    def columns(self, topic: str, fields: Iterable[str]) -> dict[str, np.ndarray]:
        """Numeric fields of a flat JSON topic as float arrays, plus ``t`` [s] of the session clock.

        A missing or null field (a non-finite value logged as null) reads as NaN.
        """
        return columns_of(self.messages(topic), fields)


def columns_of(messages: Iterable[LoggedMessage], fields: Iterable[str]) -> dict[str, np.ndarray]:
    """Numeric fields of messages as float arrays (NaN where missing, null or non-numeric), plus ``t`` [s]."""
    names = list(fields)
    cols: dict[str, list[float]] = {name: [] for name in names}
    t: list[int] = []
    nan = float("nan")
    for m in messages:
        t.append(m.t_ns)
        p = m.payload if type(m.payload) is dict else {}  # raw bytes have no fields: NaN
        for name in names:
            v = p.get(name)
            cols[name].append(float(v) if isinstance(v, (int, float)) else nan)
    out = {name: np.asarray(vals, dtype=float) for name, vals in cols.items()}
    out["t"] = np.asarray(t, dtype=np.uint64) * 1e-9  # MCAP log times are u64: 2^63 and more are valid
    return out


class _open:
    """Open a log for reading with a one-line LogError on failure."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> IO[bytes]:
        try:
            self.fh = open(self.path, "rb")
        except FileNotFoundError:
            raise LogError(f"{self.path}: no such session log") from None
        except IsADirectoryError:
            raise LogError(f"{self.path}: is a directory, not a session log") from None
        except OSError as err:
            raise LogError(f"{self.path}: cannot read ({err.strerror or err})") from err
        return self.fh

    def __exit__(self, *exc: object) -> None:
        self.fh.close()


class _progress_bar:
    """A tqdm bar over the file's bytes (to stderr), or nothing."""

    def __init__(self, total: int, enabled: bool, desc: str) -> None:
        self.total, self.enabled, self.desc = total, enabled, desc
        self.bar: tqdm[NoReturn] | None = None
        self.done = 0

    def __enter__(self) -> Callable[[int], None] | None:
        if not self.enabled:
            return None
        from tqdm import tqdm

        bar = self.bar = tqdm(total=self.total, unit="B", unit_scale=True, desc=self.desc, leave=False)

        def update(offset: int) -> None:
            bar.update(offset - self.done)
            self.done = offset

        return update

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.close()


def read_session(path: str | Path, *, progress: bool = False) -> Session:
    """Scan a session log: metadata, channels and counts, and whether it was cut short.

    Raises :class:`LogError` (one line) for a missing file and :class:`NotMcap` for a file that is
    not MCAP; a truncated or damaged file returns a Session that says so.
    """
    p = Path(path)
    state = _ScanState()
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    with _open(p) as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(0)
        with _progress_bar(size, progress, "scanning") as update:
            for channel_id, _seq, t_ns, _data in _scan(fh, state, size, update):
                n = counts.get(channel_id)
                if n is None:
                    counts[channel_id] = 1
                    first[channel_id] = last[channel_id] = t_ns
                    continue
                counts[channel_id] = n + 1
                if t_ns > last[channel_id]:
                    last[channel_id] = t_ns
                elif t_ns < first[channel_id]:
                    first[channel_id] = t_ns
    channels: dict[str, ChannelInfo] = {}
    for cid, ch in state.channels.items():
        schema = state.schemas.get(ch.schema_id)
        channels[ch.topic] = ChannelInfo(
            ch.topic,
            schema.name if schema else "",
            ch.message_encoding,
            counts.get(cid, 0),
            first.get(cid, 0),
            last.get(cid, 0),
        )
    return Session(
        path=p,
        metadata=state.metadata,
        channels=channels,
        message_count=sum(counts.values()),
        truncated=not state.complete,
        problem=state.problem,
        bytes_recovered=state.bytes_recovered,
        file_size=size,
        chunks=state.chunks,
        bad_chunks=state.bad_chunks,
        library=state.header.library if state.header else "",
    )
