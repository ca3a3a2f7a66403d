"""SessionLog: one MCAP file per session, written through the ``mcap`` Writer.

- Channels are registered on first use from :data:`orchard_hil.log.topics.TOPICS` (Foxglove
  well-known schemas where one fits, so Foxglove draws them without set-up).
- Metadata records (the resolved config, package versions, protocol fingerprint: see
  :func:`orchard_hil.log.metadata.session_metadata`) are written first and flushed at once.
- The open chunk lives in memory until flushed. The log flushes it when the log time passed to
  :meth:`SessionLog.write` has advanced by ``flush_interval`` since the last flush, and on close, so
  a kill -9 loses at most about ``flush_interval`` of data and what is on disk still reads. The
  writer reads no clock: the caller's session clock decides.
- Thread-safe: the link's reader threads write raw bytes while the loop writes its channels.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import orjson
from mcap.writer import CompressionType, Writer

from orchard_hil import __version__
from orchard_hil.log.errors import LogError
from orchard_hil.log.raw import RawChannels
from orchard_hil.log.topics import JSON, Topic, topic

# orjson (a required dependency): ~5x faster than json for our small payloads; writes NaN/inf as null
_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


def dumps(payload: Mapping[str, Any]) -> bytes:
    """A payload as compact JSON bytes (non-finite numbers become null)."""
    return orjson.dumps(payload, option=_OPTIONS)


def check_encoding(t: Topic, encoding: str | None) -> None:
    """LogError unless ``t`` holds messages written as ``encoding`` (JSON: ``write``; None: ``write_raw``)."""
    if encoding is not None and encoding != t.encoding:
        use = "write_raw" if encoding == JSON else "write"
        raise LogError(f"{t.name}: holds {t.encoding} messages; use {use} for it")
    if encoding is None and t.encoding == JSON:
        raise LogError(f"{t.name}: holds JSON messages; use write for it")


_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
PROFILE = "orchard-hil"


class SessionLog:
    """Write one session to ``path`` (MCAP). Context manager; :meth:`close` is idempotent.

    ``metadata`` maps a record name to its key/value strings (values are converted with ``str``).
    ``flush_interval`` [s] of log time between chunk flushes. ``compression`` is ``zstd``, ``lz4``
    or ``none``; ``chunk_size`` [bytes] also ends a chunk early when reached.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
        flush_interval: float = 1.0,
        compression: str = "zstd",
        chunk_size: int = 4 * 1024 * 1024,
    ) -> None:
        if not flush_interval > 0:
            raise LogError(f"flush_interval: must be > 0 [s], got {flush_interval}")
        if compression not in _COMPRESSION:
            raise LogError(f"compression: must be one of {', '.join(_COMPRESSION)}, got {compression!r}")
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")  # noqa: SIM115 -- open for the log's lifetime, closed in close()
        except OSError as err:
            raise LogError(f"{self.path}: cannot create the session log ({err.strerror or err})") from err
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._lock = threading.Lock()
        self._raw = RawChannels.from_metadata(metadata)  # /raw/... bytes as JSON for Foxglove
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._flush_ns = int(round(flush_interval * 1e9))
        self._next_flush_ns: int | None = None
        self._closed = False
        #: messages written per topic
        self.counts: Counter[str] = Counter()
        #: chunk flushes so far (time-based ones and explicit ones)
        self.flushes = 0
        try:
            self._writer.start(profile=PROFILE, library=f"orchard-hil/{__version__}")
            for name, record in (metadata or {}).items():
                self._writer.add_metadata(str(name), {str(k): str(v) for k, v in record.items()})
            self._file.flush()
        except OSError as err:
            self._file.close()
            raise LogError(f"{self.path}: cannot write the session log ({err.strerror or err})") from err

    # -- writing -------------------------------------------------------------------------------

    def write(self, topic_name: str, t_ns: int, payload: Mapping[str, Any]) -> None:
        """Log ``payload`` (a JSON-able mapping) on ``topic_name`` at log time ``t_ns`` [ns]."""
        self._add(topic_name, t_ns, dumps(payload), JSON)

    def write_encoded(self, topic_name: str, t_ns: int, data: bytes) -> None:
        """As :meth:`write`, the payload already encoded (:func:`dumps` of it, by another process)."""
        self._add(topic_name, t_ns, data, JSON)

    def write_raw(self, topic_name: str, t_ns: int, data: bytes) -> None:
        """Log raw link bytes on a ``/raw/...`` topic at log time ``t_ns`` [ns]."""
        self._add(topic_name, t_ns, dumps(self._raw.payload(topic_name, data)), None)

    def _add(self, topic_name: str, t_ns: int, data: bytes, encoding: str | None) -> None:
        t_ns = int(t_ns)
        with self._lock:
            if self._closed:
                raise LogError(f"{self.path}: write to {topic_name} after the session log was closed")
            channel_id = self._channels.get(topic_name)
            if channel_id is None:
                channel_id = self._register(topic(topic_name), encoding)
            seq = self._sequence[channel_id] = self._sequence[channel_id] + 1
            try:
                self._writer.add_message(channel_id, t_ns, data, t_ns, seq)
                self.counts[topic_name] += 1
                if self._next_flush_ns is None:
                    self._next_flush_ns = t_ns + self._flush_ns
                elif t_ns >= self._next_flush_ns:
                    self._writer.flush()
                    self.flushes += 1
                    self._next_flush_ns = t_ns + self._flush_ns
            except OSError as err:
                raise LogError(f"{self.path}: cannot write the session log ({err.strerror or err})") from err

    def _register(self, t: Topic, encoding: str | None) -> int:
        check_encoding(t, encoding)
        schema_id = 0
        if t.schema is not None:
            schema_id = self._writer.register_schema(t.schema_name, "jsonschema", dumps(t.schema))
        channel_id = self._writer.register_channel(t.name, JSON, schema_id, {"description": t.description})
        self._channels[t.name] = channel_id
        self._sequence[channel_id] = 0
        return channel_id

    def flush(self) -> None:
        """Write the open chunk to disk now (e.g. before a risky operation)."""
        with self._lock:
            if self._closed:
                return
            try:
                self._writer.flush()
            except OSError as err:
                raise LogError(f"{self.path}: cannot write the session log ({err.strerror or err})") from err
            self.flushes += 1

    # -- closing -------------------------------------------------------------------------------

    def abandon(self) -> None:
        """Write the open chunk and close the file without a summary or footer: what a log looks
        like after a kill -9 (``truncated`` when read back), with nothing lost. For a writer whose
        producer died (:mod:`orchard_hil.log.process`). Idempotent; no-op after :meth:`close`."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.flush()
                self.flushes += 1
            except OSError as err:
                raise LogError(f"{self.path}: cannot write the session log ({err.strerror or err})") from err
            finally:
                self._file.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Write the last chunk, the summary and the footer, and close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            except OSError as err:
                raise LogError(f"{self.path}: cannot finish the session log ({err.strerror or err})") from err
            finally:
                self._file.close()

    def __enter__(self) -> SessionLog:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"SessionLog({str(self.path)!r}, messages={sum(self.counts.values())}, closed={self._closed})"
