"""A session log written by a process of its own, fed through a pipe: the host keeps only the JSON
encoding of each message, the MCAP writing (records, chunk indexes, CRCs, zstd, file writes) is
done by another interpreter with its own GIL.

With :class:`~orchard_hil.log.background.BackgroundLog` a writer thread of the host spends
~14 us per message under the host's GIL (~15 messages a tick); here the host spends ~2-4 us per
message (build, encode, pack) on the loop thread, after the tick's command is out, and one
``os.write`` a tick (compared live: ``benchmarks/bench_live_tick.py --log-writer thread process``).

- :meth:`LogServer.start` forks the writer process. Call it before any thread is started (the
  child runs only the forking thread; forking first, it inherits no lock another thread holds).
  It ignores SIGINT and SIGTERM (a Ctrl-C reaches the whole process group; the host then closes
  the log, and the child must be there to finish it) and ends when its pipe reaches end of file.
- :class:`ProcessLog` opens the session log in it (errors come back as :class:`LogError`, at
  once) and has :class:`BackgroundLog`'s writing API: the loop appends to a queue during the
  tick; its ``kick`` after the tick's command builds and encodes the payloads and writes them to
  the pipe, non-blocking (what does not fit waits for the next kick). No thread of the host
  takes the GIL for the log: a writer thread at 1 kHz got the GIL only when the loop slept and
  fell seconds behind (thousands of queued records, which the collector then walked).
- Crash: the host killed (kill -9), the pipe reaches end of file in the child, which writes every
  message it has received and closes the file without its footer (``truncated`` when read, as a
  killed SessionLog reads; what is lost is at most what sat in the host's queue: one tick, or
  the backlog when the pipe was full).
  Both killed together: the open chunk is lost, as with a SessionLog in the host (at most about
  ``flush_interval`` of log time).
- A write error in the child (disk full) comes back on the reply pipe and is kept in
  :attr:`ProcessLog.error`, as BackgroundLog keeps its thread's error.

Wire format, host to child: records of ``<BHqI`` (kind, topic number, log time [ns], length)
and ``length`` bytes; the first use of a topic sends its name (``_TOPIC``). Child to host: one
JSON object per line (``{"ok": ..., "flushes": n}`` or ``{"error": "..."}``).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import select
import signal
import struct
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import orjson

from orchard_hil.log.errors import LogError
from orchard_hil.log.topics import JSON, topic
from orchard_hil.log.writer import SessionLog, check_encoding, dumps

_HEADER = struct.Struct("<BHqI")
_OPEN, _TOPIC, _JSON, _RAW, _FLUSH, _CLOSE = range(6)
_Q_JSON, _Q_RAW, _Q_DEFERRED = 0, 1, 2
_PIPE_SIZE = 1 << 20  # [bytes] asked of the kernel for each pipe (a burst of a few seconds of log)
_F_SETPIPE_SZ = 1031  # fcntl.F_SETPIPE_SZ (Linux), not exported by fcntl before Python 3.10 on all builds
_REPLY_TIMEOUT = 30.0  # [s] for the child to answer open, flush and close (a stalled disk)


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
    caller's :meth:`kick` (the loop, after each tick's work) encodes what is queued and writes it
    to the pipe without blocking; what the pipe cannot take now waits in a backlog for the next
    kick. ``max_pending`` [messages] queued, or ``max_backlog`` [bytes] waiting (the writer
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
        #: messages handed to the writer process, per topic
        self.counts: Counter[str] = Counter()
        self._flushes = 0
        self._queue: deque[tuple[int, str, int, Any]] = deque()
        self._backlog = bytearray()  # encoded, not yet taken by the pipe
        self._topics: dict[str, int] = {}
        self._send_lock = threading.Lock()  # one writer to the pipe at a time: it keeps the order
        self._reply_lock = threading.Lock()
        self._replies = b""  # an incomplete line from the writer process
        self._answers: deque[dict[str, Any]] = deque()
        self._closed = False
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
    def flushes(self) -> int:
        """Chunk flushes the writer process had done at its last answer (flush or close)."""
        return self._flushes

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def pending(self) -> int:
        """Messages queued, not yet encoded."""
        return len(self._queue)

    @property
    def backlog(self) -> int:
        """[bytes] encoded, waiting for room in the pipe."""
        return len(self._backlog)

    def _full(self) -> bool:
        if len(self._queue) >= self.max_pending or len(self._backlog) >= self.max_backlog:
            self.dropped += 1
            return True
        return False

    def write(self, topic_name: str, t_ns: int, payload: Mapping[str, Any]) -> None:
        if not self._full():
            self._queue.append((_Q_JSON, topic_name, t_ns, payload))

    def write_deferred(self, topic_name: str, t_ns: int, payload: Callable[[], Mapping[str, Any]]) -> None:
        """As :meth:`write`, the payload built at the next :meth:`kick` (after the tick's command)."""
        if not self._full():
            self._queue.append((_Q_DEFERRED, topic_name, t_ns, payload))

    def write_raw(self, topic_name: str, t_ns: int, data: bytes) -> None:
        if not self._full():
            self._queue.append((_Q_RAW, topic_name, t_ns, data))

    def kick(self) -> None:
        """Encode what is queued and give the pipe what it takes now, never waiting (the end of a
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

    # -- encoding and the pipes -------------------------------------------------------------------

    def _drain(self, *, wait: bool) -> None:
        """Encode what is queued onto the backlog; write the backlog (all of it when ``wait``)."""
        with self._send_lock:
            queue, counts, backlog = self._queue, self.counts, self._backlog
            pack = _HEADER.pack
            while queue:
                kind, name, t_ns, payload = queue.popleft()
                if self.error is not None:
                    continue
                number = self._topics.get(name)
                try:
                    if number is None:
                        number = self._define(name, _RAW if kind == _Q_RAW else _JSON)
                    if kind == _Q_RAW:
                        backlog += pack(_RAW, number, t_ns, len(payload))
                        backlog += payload
                    else:
                        data = dumps(payload() if kind == _Q_DEFERRED else payload)
                        backlog += pack(_JSON, number, t_ns, len(data))
                        backlog += data
                except Exception as err:  # kept for the loop: it stops the robot and reports it
                    self.error = err
                    continue
                counts[name] += 1
            self._write_backlog(wait)
        self._poll_replies()

    def _define(self, name: str, kind: int) -> int:
        """The number of topic ``name`` (checked as SessionLog checks it), its definition sent."""
        check_encoding(topic(name), JSON if kind == _JSON else None)
        number = self._topics[name] = len(self._topics) + 1
        data = name.encode()
        self._backlog += _HEADER.pack(_TOPIC, number, 0, len(data))
        self._backlog += data
        return number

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
        if kind in (_JSON, _RAW):
            if log is None or self.failed:
                return
            try:
                if kind == _JSON:
                    log.write_encoded(self.topics[number], t_ns, data)
                else:
                    log.write_raw(self.topics[number], t_ns, data)
            except Exception as err:  # disk full, ...: report once, drop the rest
                self.failed = True
                self.answer(error=str(err))
        elif kind == _TOPIC:
            self.topics[number] = data.decode()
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
