"""A session log written from a thread of its own, so the fixed-rate tick only queues its records.

Encoding a JSON payload and adding it to the MCAP chunk costs ~5 us a message; a 100 Hz tick logs
~15 messages, which would be half of its compute budget. :class:`BackgroundLog` has the writing
API of :class:`~orchard_hil.log.writer.SessionLog` but only appends to a queue; a writer thread
drains the queue when the loop calls :meth:`kick` at the end of its tick (so the writer runs while
the loop sleeps, not while it computes) and at least every ``idle_drain`` seconds.

Nothing is lost on a clean close (:meth:`close` drains everything first). A queue beyond
``max_pending`` messages (the disk stalled for many seconds) drops and counts new messages rather
than grow without bound or block the loop. A write error in the thread is kept in :attr:`error`
for the loop to act on (stop the robot: a session must not go on unlogged).
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from orchard_hil.log.writer import SessionLog

_JSON, _RAW, _DEFERRED = 0, 1, 2


class BackgroundLog:
    def __init__(self, log: SessionLog, *, max_pending: int = 500_000, idle_drain: float = 0.05) -> None:
        self.log = log
        self.max_pending = max_pending
        self.idle_drain = idle_drain
        self.dropped = 0
        self.error: BaseException | None = None
        self._queue: deque[tuple[int, str, int, Any]] = deque()
        self._wake = threading.Event()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="session-log-writer", daemon=True)
        self._thread.start()

    @property
    def path(self) -> Path:
        return self.log.path

    @property
    def counts(self) -> Counter[str]:
        return self.log.counts

    @property
    def flushes(self) -> int:
        return self.log.flushes

    @property
    def closed(self) -> bool:
        return self.log.closed

    def flush(self) -> None:
        """Write what is queued, then the open chunk (from the caller's thread, under the log's lock)."""
        self._drain()
        self.log.flush()

    @property
    def pending(self) -> int:
        return len(self._queue)

    def write(self, topic: str, t_ns: int, payload: Mapping[str, Any]) -> None:
        if len(self._queue) >= self.max_pending:
            self.dropped += 1
            return
        self._queue.append((_JSON, topic, t_ns, payload))

    def write_deferred(self, topic: str, t_ns: int, payload: Callable[[], Mapping[str, Any]]) -> None:
        """As :meth:`write`, the payload built by the writer thread (off the loop's tick)."""
        if len(self._queue) >= self.max_pending:
            self.dropped += 1
            return
        self._queue.append((_DEFERRED, topic, t_ns, payload))

    def write_raw(self, topic: str, t_ns: int, data: bytes) -> None:
        if len(self._queue) >= self.max_pending:
            self.dropped += 1
            return
        self._queue.append((_RAW, topic, t_ns, data))

    def kick(self) -> None:
        """Let the writer drain now (call at the end of a tick)."""
        self._wake.set()

    def _drain(self) -> None:
        queue, log = self._queue, self.log
        while queue:
            kind, topic, t_ns, payload = queue.popleft()
            if self.error is not None:
                continue
            try:
                if kind == _JSON:
                    log.write(topic, t_ns, payload)
                elif kind == _DEFERRED:
                    log.write(topic, t_ns, payload())
                else:
                    log.write_raw(topic, t_ns, payload)
            except Exception as err:  # kept for the loop: it stops the robot and reports it
                self.error = err

    def _run(self) -> None:
        while not self._stop:
            self._wake.wait(self.idle_drain)
            self._wake.clear()
            self._drain()
        self._drain()

    def close(self) -> None:
        """Drain everything, stop the thread, close the session log. Idempotent."""
        if not self._stop:
            self._stop = True
            self._wake.set()
            self._thread.join()
        self.log.close()

    def __enter__(self) -> BackgroundLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
