"""A session log written by a process of its own, fed through a pipe: the host hands over the
values of each message, the writer process builds the payloads, encodes them (JSON) and does the
MCAP writing (records, chunk indexes, CRCs, zstd, file writes) with its own GIL.

With :class:`~orchard_hil.log.background.BackgroundLog` a writer thread of the host spends
~14 us per message under the host's GIL (~15 messages a tick). Here the loop thread queues each
message as plain values: a record's field values (``write_values``, :data:`BUILDERS` numbers
what to build of them), ``/tick/inputs`` as :meth:`~orchard_hil.run.tick.TickInputs.rows`
(``write_call``), raw bytes, or a payload as given; its ``kick`` after the tick's command pickles
the tick's messages as one batch and makes one ``os.write``. The writer process, a fork with the
same code, runs the same ``payload`` builders and the same JSON encoding, so the file holds the
same bytes as a SessionLog in the host writes (``tests/log/test_process_same_file.py``).

- :meth:`LogServer.start` forks the writer process. Call it before any thread is started (the
  child runs only the forking thread; forking first, it inherits no lock another thread holds).
  It ignores SIGINT and SIGTERM (a Ctrl-C reaches the whole process group; the host then closes
  the log, and the child must be there to finish it) and ends when its pipe reaches end of file.
  It sleeps ``_NAP`` between reads instead of waiting in one: a write to a pipe a reader waits
  on wakes the reader, and cost the kick more.
- :class:`ProcessLog` opens the session log in it (errors come back as :class:`LogError`, at
  once) and has :class:`BackgroundLog`'s writing API; it writes the pipe non-blocking (what does
  not fit waits for the next kick). No thread of the host takes the GIL for the log: a writer
  thread at 1 kHz got the GIL only when the loop slept and fell seconds behind (thousands of
  queued records, which the collector then walked).
- Crash: the host killed (kill -9), the pipe reaches end of file in the child, which writes every
  message it has received and closes the file without its footer (``truncated`` when read, as a
  killed SessionLog reads; what is lost is at most what sat in the host's queue: one tick, or
  the backlog when the pipe was full).
  Both killed together: the open chunk is lost, as with a SessionLog in the host (at most about
  ``flush_interval`` of log time).
- Errors: a topic that does not hold what is written is kept in :attr:`ProcessLog.error` at once
  (and the message dropped); a payload the child cannot build or encode, or a write error there
  (disk full), comes back on the reply pipe (read at every ``_POLL_EVERY``-th kick, and by
  ``flush`` and ``close``) into :attr:`ProcessLog.error`, as BackgroundLog keeps its thread's
  error; the loop stops the robot on it.

Wire format, host to child: records of ``<BHqI`` (kind, unused, unused, length) and ``length``
bytes: ``_OPEN`` (JSON options), ``_BATCH`` (a pickled list of ``(key, log time [ns], payload)``:
key a :data:`BUILDERS` number with the builder's arguments, a topic with a JSON-able mapping or
raw bytes, or ``(topic, build)`` with ``build``'s arguments), ``_FLUSH``, ``_CLOSE``. Child to
host: one JSON object per line (``{"ok": ..., "flushes": n}`` or ``{"error": "..."}``).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import pickle
import select
import signal
import struct
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import orjson

from orchard_hil.log.errors import LogError
from orchard_hil.log.records import BUILDERS, RECORD_KINDS, Record
from orchard_hil.log.topics import JSON, topic
from orchard_hil.log.writer import SessionLog, check_encoding, dumps

_HEADER = struct.Struct("<BHqI")
_OPEN, _BATCH, _FLUSH, _CLOSE = range(4)
_PROTOCOL = 5  # pickle protocol of the batches (the child is a fork of the same interpreter and code)
_PIPE_SIZE = 1 << 20  # [bytes] asked of the kernel for each pipe (a burst of a few seconds of log)
_F_SETPIPE_SZ = 1031  # fcntl.F_SETPIPE_SZ (Linux), not exported by fcntl before Python 3.10 on all builds
_POLL_EVERY = 8  # kicks between looks at the reply pipe for an error (a select call each)
_NAP = 0.004  # [s] the writer process sleeps between reads of its pipe
_REPLY_TIMEOUT = 30.0  # [s] for the child to answer open, flush and close (a stalled disk)


def _name(key: Any) -> str:
    """The topic of a queued message's key (a kind number, a topic, or (topic, build))."""
    if isinstance(key, int):
        return BUILDERS[key][0]
    return str(key[0] if isinstance(key, tuple) else key)


def _grow_pipe(fd: int) -> None:
    with contextlib.suppress(OSError):  # the kernel's pipe-max-size may be lower: keep its default
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", _F_SETPIPE_SZ), _PIPE_SIZE)


class LogServer:
    """The forked writer process, idle until a :class:`ProcessLog` opens a session log in it."""

    def __init__(self, pid: int, to_child: int, from_child: int) -> None:
        self.pid = pid
        self._to_child = to_child
        self._from_child = from_child
        self._closed = False
        self.returncode: int | None = None

    @classmethod
    def start(cls) -> LogServer:
        """Fork the writer process (before the caller starts any thread)."""
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        _grow_pipe(down_w)
        pid = os.fork()
        if pid == 0:  # the child: never returns
            code = 1
            try:
                os.close(down_w)
                os.close(up_r)
                code = _child_main(down_r, up_w)
            finally:
                os._exit(code)  # no atexit handlers, no flushing of the parent's stdio buffers
        os.close(down_r)
        os.close(up_w)
        return cls(pid, down_w, up_r)

    def close(self, timeout: float = _REPLY_TIMEOUT) -> int | None:
        """Close the pipe (the child finishes what it has and exits) and reap it. Idempotent."""
        if not self._closed:
            self._closed = True
            os.close(self._to_child)
            try:
                self._wait(timeout)
            finally:
                os.close(self._from_child)
        return self.returncode

    def _wait(self, timeout: float) -> None:
        """Reap the child, waiting at most ``timeout`` [s] (polls: waitpid has no timeout)."""
        deadline = time.monotonic() + timeout
        while True:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
                return
            if time.monotonic() >= deadline:
                return  # left running: it ends at the end of its file writes
            select.select([], [], [], 0.005)

    def __enter__(self) -> LogServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ProcessLog:
    """A session log at ``path`` written by ``server``'s process; the writing API of BackgroundLog.

    ``metadata``, ``flush_interval`` [s] and ``compression`` as :class:`SessionLog`. No thread: the
    caller's :meth:`kick` (the loop, after each tick's work) pickles what is queued (one batch) and
    writes it to the pipe without blocking; what the pipe cannot take now waits in a backlog for the
    next kick. ``max_pending`` [messages] queued, or ``max_backlog`` [bytes] waiting (the writer
    process or its disk stalled for many seconds), before new messages are dropped and counted.
    """

    def __init__(
        self,
        server: LogServer,
        path: str | Path,
        *,
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
        flush_interval: float = 1.0,
        compression: str = "zstd",
        max_pending: int = 500_000,
        max_backlog: int = 64 << 20,
    ) -> None:
        self.server = server
        self.path = Path(path)
        self.max_pending = max_pending
        self.max_backlog = max_backlog
        self.dropped = 0
        self.error: BaseException | None = None
        self._counts: Counter[int | str] = Counter()  # handed over, by kind number or topic name
        self._flushes = 0
        self._queue: list[tuple[Any, int, Any]] = []  # (kind, topic or (topic, build), t_ns, payload)
        self._deferred = False  # the queue holds a payload still to be built (write_deferred)
        self._checked: set[str] = set()  # topic names checked for the encoding written
        self._backlog = bytearray()  # encoded, not yet taken by the pipe
        self._send_lock = threading.Lock()  # one writer to the pipe at a time: it keeps the order
        self._reply_lock = threading.Lock()
        self._replies = b""  # an incomplete line from the writer process
        self._answers: deque[dict[str, Any]] = deque()
        self._closed = False
        self._kicks = 0
        os.set_blocking(server._to_child, False)
        options = {
            "path": str(self.path),
            "metadata": {str(k): {str(a): str(b) for a, b in v.items()} for k, v in (metadata or {}).items()},
            "flush_interval": flush_interval,
            "compression": compression,
        }
        data = dumps(options)
        self._send(_HEADER.pack(_OPEN, 0, 0, len(data)) + data)
        reply = self._reply()
        if "error" in reply:
            raise LogError(str(reply["error"]))

    # -- the LogSink API --------------------------------------------------------------------------

    @property
    def counts(self) -> Counter[str]:
        """Messages handed to the writer process, per topic."""
        out: Counter[str] = Counter()
        for key, n in self._counts.items():
            out[_name(key)] += n
        return out

    @property
    def flushes(self) -> int:
        """Chunk flushes the writer process had done at its last answer (flush or close)."""
        return self._flushes

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def pending(self) -> int:
        """Messages queued, not yet handed over."""
        return len(self._queue)

    @property
    def backlog(self) -> int:
        """[bytes] encoded, waiting for room in the pipe."""
        return len(self._backlog)

    def _room(self) -> bool:
        if len(self._queue) < self.max_pending and len(self._backlog) < self.max_backlog:
            return True
        self.dropped += 1
        return False

    def _check(self, topic_name: str, encoding: str | None) -> bool:
        """Whether ``topic_name`` holds what is written (checked as SessionLog checks it, once);
        a wrong one is kept as the error, for the loop, and the message dropped."""
        try:
            check_encoding(topic(topic_name), encoding)
        except Exception as err:
            if self.error is None:
                self.error = err
            return False
        self._checked.add(topic_name)
        return True

    def write_values(self, kind: int, t_ns: int, values: tuple[Any, ...]) -> None:
        """Log ``BUILDERS[kind]``'s payload of ``values`` (plain values: pickled) at ``t_ns`` [ns],
        built and encoded by the writer process."""
        if len(self._queue) < self.max_pending and len(self._backlog) < self.max_backlog:
            self._queue.append((kind, t_ns, values))
        else:
            self.dropped += 1

    def write_records(self, t_ns: int, records: Iterable[Record]) -> None:
        """:func:`~orchard_hil.log.records.write_record` of each of ``records`` at ``t_ns`` [ns]
        (a tick's: one call)."""
        queue, kinds = self._queue, RECORD_KINDS
        for record in records:
            kind = kinds.get(type(record))
            if kind is None:
                self.write(record.TOPIC.name, t_ns, record.payload())
            elif len(queue) < self.max_pending and len(self._backlog) < self.max_backlog:
                queue.append((kind[0], t_ns, kind[1](record)))
            else:
                self.dropped += 1

    def write_call(
        self, topic_name: str, t_ns: int, build: Callable[..., Mapping[str, Any]], args: tuple[Any, ...]
    ) -> None:
        """Log ``build(*args)`` on ``topic_name`` at ``t_ns`` [ns], called by the writer process
        (``build`` a module-level function: pickled by name)."""
        if self._room() and (topic_name in self._checked or self._check(topic_name, JSON)):
            self._queue.append(((topic_name, build), t_ns, args))

    def write(self, topic_name: str, t_ns: int, payload: Mapping[str, Any]) -> None:
        if self._room() and (topic_name in self._checked or self._check(topic_name, JSON)):
            self._queue.append((topic_name, t_ns, payload))

    def write_deferred(self, topic_name: str, t_ns: int, payload: Callable[[], Mapping[str, Any]]) -> None:
        """As :meth:`write`, the payload built at the next :meth:`kick` (after the tick's command)."""
        if self._room() and (topic_name in self._checked or self._check(topic_name, JSON)):
            self._queue.append((topic_name, t_ns, payload))
            self._deferred = True

    def write_raw(self, topic_name: str, t_ns: int, data: bytes) -> None:
        if self._room() and (topic_name in self._checked or self._check(topic_name, None)):
            self._queue.append((topic_name, t_ns, data if type(data) is bytes else bytes(data)))

    def kick(self) -> None:
        """Hand what is queued to the pipe, as far as it takes it now, never waiting (the end of a
        tick); the writer process's error, if it reported one, is then in :attr:`error`."""
        self._drain(wait=False)

    def drain(self) -> None:
        """Hand everything queued to the writer process (in the pipe when this returns), without
        asking it to write its open chunk."""
        self._drain(wait=True)

    def flush(self) -> None:
        """Hand over what is queued and have the writer process write its open chunk (waits for it)."""
        if self._closed:
            return
        self._drain(wait=True)
        self._send(_HEADER.pack(_FLUSH, 0, 0, 0))
        self._take(self._reply())

    def close(self) -> None:
        """Hand over everything, have the process finish the file (waits for it). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._drain(wait=True)
        self._send(_HEADER.pack(_CLOSE, 0, 0, 0))
        reply = self._reply()
        self._take(reply)
        if "error" in reply and reply.get("fatal"):
            raise LogError(str(reply["error"]))

    def __enter__(self) -> ProcessLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the batches and the pipes ----------------------------------------------------------------

    def _drain(self, *, wait: bool) -> None:
        """Pickle what is queued onto the backlog (one batch); write the backlog (all of it when
        ``wait``)."""
        with self._send_lock:
            batch = self._queue
            if batch:
                self._queue = []
                if self._deferred:
                    self._deferred = False
                    batch = self._build_deferred(batch)
                if self.error is None and batch:
                    data = self._pickle(batch)
                    if data:
                        self._backlog += _HEADER.pack(_BATCH, 0, 0, len(data))
                        self._backlog += data
            self._write_backlog(wait)
        self._kicks += 1
        if wait or self._kicks % _POLL_EVERY == 0:
            self._poll_replies()

    def _build_deferred(self, batch: list[tuple[Any, int, Any]]) -> list[tuple[Any, int, Any]]:
        """The batch with every deferred payload built (a callable: not for the pipe)."""
        out = []
        for item in batch:
            if callable(item[2]):
                try:
                    item = (item[0], item[1], item[2]())
                except Exception as err:  # kept for the loop: it stops the robot and reports it
                    if self.error is None:
                        self.error = err
                    continue
            out.append(item)
        return out

    def _pickle(self, batch: list[tuple[Any, int, Any]]) -> bytes:
        """The batch pickled and counted; an item that cannot be pickled is kept as the error
        (the rest goes)."""
        try:
            data = pickle.dumps(batch, _PROTOCOL)
        except Exception:
            kept = []
            for item in batch:
                try:
                    pickle.dumps(item, _PROTOCOL)
                except Exception as err:  # kept for the loop: it stops the robot and reports it
                    if self.error is None:
                        self.error = LogError(f"{_name(item[0])}: cannot hand the message over ({err})")
                    continue
                kept.append(item)
            batch = kept
            data = pickle.dumps(batch, _PROTOCOL)
        self._counts.update([item[0] for item in batch])
        return data

    def _send(self, data: bytes) -> None:
        """Everything queued, then ``data``, in the pipe (waits for room)."""
        with self._send_lock:
            self._backlog += data
            self._write_backlog(True)

    def _write_backlog(self, wait: bool) -> None:
        """Write the backlog to the (non-blocking) pipe: what fits now, or all of it when ``wait``
        (at most ``_REPLY_TIMEOUT`` for room). A vanished writer process is kept as the error."""
        backlog, fd = self._backlog, self.server._to_child
        deadline = time.monotonic() + _REPLY_TIMEOUT
        done = 0
        try:
            with memoryview(backlog) as view:
                while done < len(view):
                    try:
                        done += os.write(fd, view[done:])
                        continue
                    except BlockingIOError:
                        pass
                    remaining = deadline - time.monotonic()
                    if not wait or remaining <= 0 or not select.select([], [fd], [], remaining)[1]:
                        break
        except OSError as err:  # the writer process is gone (EPIPE)
            done = len(backlog)
            if self.error is None:
                reason = os.strerror(err.errno or 0)
                self.error = LogError(f"{self.path}: the log writer process is gone ({reason})")
        del backlog[:done]

    def _poll_replies(self) -> None:
        """Take in what the writer process said on its own (an error), without waiting."""
        if not self._reply_lock.acquire(blocking=False):
            return  # a caller waits for an answer: it reads them
        try:
            if select.select([self.server._from_child], [], [], 0)[0]:
                self._read_some()
        except (EOFError, OSError):
            if self.error is None:
                self.error = LogError(f"{self.path}: the log writer process is gone")
        finally:
            self._reply_lock.release()

    def _read_some(self) -> None:
        """Read from the reply pipe; keep each complete line's error, queue the answers."""
        data = os.read(self.server._from_child, 65536)
        if not data:
            raise EOFError
        *lines, self._replies = (self._replies + data).split(b"\n")
        for line in lines:
            reply: dict[str, Any] = orjson.loads(line)
            if "error" in reply and self.error is None:
                self.error = LogError(str(reply["error"]))
            if "ok" in reply or reply.get("fatal"):
                self._answers.append(reply)

    def _reply(self) -> dict[str, Any]:
        """The next answer of the writer process to open, flush or close (waits up to a timeout)."""
        deadline = time.monotonic() + _REPLY_TIMEOUT
        with self._reply_lock:
            while not self._answers:
                remaining = deadline - time.monotonic()
                try:
                    if remaining <= 0 or not select.select([self.server._from_child], [], [], remaining)[0]:
                        return {"error": f"{self.path}: the log writer process did not answer", "fatal": True}
                    self._read_some()
                except (EOFError, OSError):
                    return {"error": f"{self.path}: the log writer process is gone", "fatal": True}
            return self._answers.popleft()

    def _take(self, reply: Mapping[str, Any]) -> None:
        if "flushes" in reply:
            self._flushes = int(reply["flushes"])

    def __repr__(self) -> str:
        return f"ProcessLog({str(self.path)!r}, pid={self.server.pid}, closed={self._closed})"


# -- the writer process ---------------------------------------------------------------------------


def _child_main(down: int, up: int) -> int:
    """Read records from ``down`` until end of file, write the session log, answer on ``up``."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        null = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1, 2):  # hold none of the host's terminal or pipes (a reader waits for their EOF)
            os.dup2(null, fd)
        os.close(null)
    return _Child(down, up).run()


class _Child:
    def __init__(self, down: int, up: int) -> None:
        self.down, self.up = down, up
        self.log: SessionLog | None = None
        self.topics: dict[int, str] = {}
        self.failed = False  # a write failed: the rest is read and dropped
        self.closed = False

    def answer(self, **reply: Any) -> None:
        data = orjson.dumps(reply) + b"\n"
        with contextlib.suppress(OSError):
            while data:
                data = data[os.write(self.up, data) :]

    def run(self) -> int:
        buf = bytearray()
        size = _HEADER.size
        unpack = _HEADER.unpack_from
        while True:
            # not waiting in read: a writer to a pipe with a waiting reader wakes it, which cost
            # the loop's kick ~4 us a tick more (measured); the pipe holds what comes meanwhile
            time.sleep(_NAP)
            try:
                data = os.read(self.down, 1 << 20)
            except OSError as err:
                if err.errno == errno.EINTR:
                    continue
                data = b""
            if not data:
                break
            buf += data
            pos, end = 0, len(buf)
            while end - pos >= size:
                kind, number, t_ns, length = unpack(buf, pos)
                if end - pos - size < length:
                    break
                start = pos + size
                pos = start + length
                self.handle(kind, number, t_ns, bytes(buf[start:pos]))
            del buf[:pos]
        self.end_of_file()
        return 0

    def handle(self, kind: int, number: int, t_ns: int, data: bytes) -> None:
        log = self.log
        if kind == _BATCH:
            if log is None or self.failed:
                return
            try:
                self.write_batch(log, pickle.loads(data))
            except Exception as err:  # disk full, ...: report once, drop the rest
                self.failed = True
                self.answer(error=str(err))
        elif kind == _OPEN:
            options = orjson.loads(data)
            try:
                self.log = SessionLog(
                    options["path"],
                    metadata=options["metadata"],
                    flush_interval=options["flush_interval"],
                    compression=options["compression"],
                )
            except LogError as err:
                self.answer(error=str(err), fatal=True)
                return
            self.answer(ok="open")
        elif kind == _FLUSH:
            self.finish(flush=True)
        elif kind == _CLOSE:
            self.finish(flush=False)

    @staticmethod
    def write_batch(log: SessionLog, batch: list[tuple[Any, int, Any]]) -> None:
        """Build, encode and write one batch of the host's messages, in order."""
        builders = BUILDERS
        for key, t_ns, payload in batch:
            if type(key) is str and type(payload) is bytes:
                log.write_raw(key, t_ns, payload)
                continue
            try:
                if type(key) is int:
                    topic_name, build = builders[key]
                    data = dumps(build(*payload))
                elif type(key) is tuple:
                    topic_name = key[0]
                    data = dumps(key[1](*payload))
                else:
                    topic_name, data = key, dumps(payload)
            except Exception as err:
                raise LogError(f"{_name(key)}: cannot encode the message ({err})") from err
            log.write_encoded(topic_name, t_ns, data)

    def finish(self, *, flush: bool) -> None:
        log = self.log
        if log is None:
            self.answer(ok="none", flushes=0)
            return
        try:
            if flush:
                log.flush()
            else:
                log.close()
                self.closed = True
        except Exception as err:
            self.failed = True
            self.answer(ok="failed", flushes=log.flushes, error=str(err))
            return
        self.answer(ok="done", flushes=log.flushes)

    def end_of_file(self) -> None:
        """The host closed the pipe: after a close, nothing to do; else it died: keep what came."""
        if self.log is not None and not self.closed:
            with contextlib.suppress(Exception):
                self.log.abandon()
