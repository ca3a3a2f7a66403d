"""The live view (``orchard-hil run --live``): the session log's channels streamed to Foxglove as they
are written, through foxglove-sdk's WebSocket server.

:class:`LiveTee` stands where the :class:`~orchard_hil.log.SessionLog` stands: the session calls
``write``/``write_raw`` on it, it forwards every call to the SessionLog first (the file is the record
of the session; the live view is a courtesy) and then offers the same message to the viewers.

Channels and schemas are those of :data:`orchard_hil.log.topics.TOPICS`, with the same JSON Schema
bytes as the MCAP file, so Foxglove draws ``/pose``, ``/tf``, ``/gnss/fix`` and the paths exactly as
it draws them from the file. Every JSON topic is advertised when the server starts, so a viewer can
subscribe before the first message. Log times are the session log's (ns since the Unix epoch).

The tick is never slowed by a viewer:

- a topic no viewer subscribes to costs a set lookup (the server's listener keeps the set): the
  payload is not encoded;
- the SDK keeps a bounded backlog per viewer (``backlog`` messages) and drops the oldest message
  when a viewer falls behind; a write never waits for a socket. foxglove-sdk 0.30 does not report
  those drops to the sender, so they show only as gaps in the viewer;
- an error from the SDK is counted (:attr:`LiveStats.errors`, the first one kept) and the session
  goes on: losing the viewer must not stop the robot.

Raw ``/raw/...`` topics (the link's bytes) are not streamed: they are in the file (base64 JSON beside
their decoding, which Foxglove shows) for replay, and streaming every read would crowd each
viewer's backlog. They are counted in :attr:`LiveStats.skipped_raw`.

Latched topics (:data:`LATCHED`: ``/path/reference``, written once at the start, before any viewer
can have subscribed): the last message is kept and sent again to each viewer when it subscribes,
to that viewer only (foxglove-sdk's ``sink_id``: the subscribing client's id), counted in
:attr:`LiveStats.resent`.

:meth:`LiveTee.close_server` stops the server and waits at most ``stop_timeout`` [s]: with a viewer
that stopped reading, foxglove-sdk's ``stop()`` was seen to block indefinitely, and the session log
must still be closed after it.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from orchard_hil.errors import OrchardHilError
from orchard_hil.log.sink import LogSink
from orchard_hil.log.topics import JSON, TOPICS
from orchard_hil.log.writer import dumps

SERVER_NAME = "orchard-hil"
#: topics written once (or rarely) whose last message every new viewer gets on subscribing
LATCHED = frozenset({"/path/reference"})


class LiveViewError(OrchardHilError):
    """The live view cannot start.

    Examples: foxglove-sdk is not installed, the port is taken by another program, the host name
    does not resolve to an address of this machine.
    """


@dataclass
class LiveStats:
    """What the live view did with the messages written through it (counts of messages).

    Exact for one writing thread (the session's loop); the SessionLog itself stays thread-safe.
    """

    sent: int = 0  # handed to the server for at least one subscribed viewer
    unsubscribed: int = 0  # not encoded: no viewer subscribed to the topic
    skipped_raw: int = 0  # /raw/... topics, never streamed
    resent: int = 0  # latched messages sent again to a viewer that subscribed after them
    errors: int = 0  # the SDK raised; counted and dropped
    first_error: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "sent": self.sent,
            "unsubscribed": self.unsubscribed,
            "skipped_raw": self.skipped_raw,
            "resent": self.resent,
            "errors": self.errors,
            "first_error": self.first_error,
        }


def _import_foxglove() -> Any:
    try:
        import foxglove
    except ImportError as err:
        raise LiveViewError(
            f"--live needs the foxglove-sdk package (pip install foxglove-sdk): {err}"
        ) from err
    return foxglove


class _Listener:
    """foxglove-sdk server listener: which topics have viewers (called on the SDK's threads).

    ``active`` is the set of topics with at least one subscription; the writer only tests
    membership (atomic under the GIL), so a topic nobody watches costs a set lookup.
    """

    def __init__(self, on_subscribed: Callable[[str, int], None] | None = None) -> None:
        self._cond = threading.Condition()
        self._subscriptions: dict[str, int] = {}
        self.active: set[str] = set()
        self._on_subscribed = on_subscribed  # (topic, client id), after the count is updated

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self._cond:
            n = self._subscriptions[channel.topic] = self._subscriptions.get(channel.topic, 0) + 1
            if n == 1:
                self.active.add(channel.topic)
            self._cond.notify_all()
        if self._on_subscribed is not None:
            self._on_subscribed(channel.topic, client.id)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self._cond:
            n = self._subscriptions[channel.topic] = max(0, self._subscriptions.get(channel.topic, 0) - 1)
            if n == 0:
                self.active.discard(channel.topic)
            self._cond.notify_all()

    def count(self, topic: str) -> int:
        with self._cond:
            return self._subscriptions.get(topic, 0)

    def wait(self, topic: str, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self._subscriptions.get(topic, 0) > 0, timeout)


class LiveTee:
    """A SessionLog that also streams its JSON channels to Foxglove on ``ws://host:port``.

    ``host`` is 127.0.0.1 unless the operator asks otherwise; ``port`` 0 lets the OS choose (see
    :attr:`port`). ``backlog`` [messages] per viewer before the SDK drops the oldest;
    ``stop_timeout`` [s] bounds :meth:`close_server`. Raises :class:`LiveViewError` with one line if
    foxglove-sdk is missing or the server cannot start.
    """

    def __init__(
        self,
        log: LogSink,
        host: str = "127.0.0.1",
        port: int = 8765,
        *,
        backlog: int = 1024,
        stop_timeout: float = 2.0,
    ) -> None:
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise LiveViewError(f"live port: must be in [0, 65535] (0: any free port), got {port!r}")
        if backlog < 1:
            raise LiveViewError(f"live backlog: must be >= 1 [messages], got {backlog}")
        if not stop_timeout > 0:
            raise LiveViewError(f"live stop_timeout: must be > 0 [s], got {stop_timeout}")
        foxglove = _import_foxglove()
        self.log = log
        self.host = host
        self.stop_timeout = stop_timeout
        self.stats = LiveStats()
        self._latched: dict[str, tuple[bytes, int]] = {}  # topic -> (payload, log time [ns])
        self._listener = _Listener(self._resend)
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        for t in TOPICS.values():
            if t.encoding != JSON:
                continue
            schema = foxglove.Schema(
                name=t.schema_name, encoding="jsonschema", data=dumps(t.schema) if t.schema else b""
            )
            channel = foxglove.Channel(
                t.name,
                schema=schema,
                message_encoding=JSON,
                context=self._context,
                metadata={"description": t.description},
            )
            self._channels[t.name] = channel.base
        try:
            self._server = foxglove.start_server(
                name=SERVER_NAME,
                host=host,
                port=port,
                context=self._context,
                server_listener=self._listener,
                message_backlog_size=backlog,
                session_id=Path(log.path).stem,
            )
        except (RuntimeError, ValueError, OSError, TypeError, OverflowError) as err:
            raise LiveViewError(f"live: cannot serve Foxglove on ws://{host}:{port} ({err})") from err
        self.port: int = self._server.port
        self._serving = True

    # -- the SessionLog API ---------------------------------------------------------------------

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

    def write(self, topic_name: str, t_ns: int, payload: Mapping[str, Any]) -> None:
        """SessionLog.write, then the same message to the viewers subscribed to ``topic_name``."""
        self.log.write(topic_name, t_ns, payload)
        stats = self.stats
        data: bytes | None = None
        if topic_name in LATCHED:
            data = dumps(payload)
            self._latched[topic_name] = (data, int(t_ns))
        if topic_name not in self._listener.active or not self._serving:
            stats.unsubscribed += 1
            return
        try:
            self._channels[topic_name].log(data if data is not None else dumps(payload), int(t_ns))
        except Exception as err:  # the viewer is a courtesy: count, keep the first, drive on
            stats.errors += 1
            if not stats.first_error:
                stats.first_error = f"{topic_name}: {type(err).__name__}: {err}"
            return
        stats.sent += 1

    def _resend(self, topic_name: str, client_id: int) -> None:
        """A viewer subscribed to ``topic_name`` (on the SDK's thread): send it the latched message."""
        latched = self._latched.get(topic_name)
        if latched is None or not self._serving:
            return
        try:
            self._channels[topic_name].log(latched[0], latched[1], sink_id=client_id)
        except Exception as err:  # the viewer is a courtesy: count, keep the first
            self.stats.errors += 1
            self.stats.first_error = self.stats.first_error or f"{topic_name}: {type(err).__name__}: {err}"
            return
        self.stats.resent += 1

    def write_raw(self, topic_name: str, t_ns: int, data: bytes) -> None:
        """SessionLog.write_raw; raw bytes are not streamed live (counted in ``skipped_raw``)."""
        self.log.write_raw(topic_name, t_ns, data)
        self.stats.skipped_raw += 1

    def flush(self) -> None:
        self.log.flush()

    def close(self) -> None:
        """Stop the server, then close the session log (both idempotent)."""
        try:
            self.close_server()
        finally:
            self.log.close()

    def __enter__(self) -> LiveTee:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # -- the server -----------------------------------------------------------------------------

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def subscribers(self, topic_name: str) -> int:
        """How many viewer subscriptions ``topic_name`` has now."""
        return self._listener.count(topic_name)

    def wait_for_subscriber(self, topic_name: str, timeout: float) -> bool:
        """Block until a viewer subscribes to ``topic_name`` or ``timeout`` [s] passes; True if one did."""
        return self._listener.wait(topic_name, timeout)

    def close_server(self) -> bool:
        """Stop streaming and stop the server. Returns False if the SDK's stop did not return within
        ``stop_timeout`` (it is left to finish in the background). Idempotent; never raises."""
        if not self._serving:
            return True
        self._serving = False
        done = threading.Event()

        def stop() -> None:
            try:
                self._server.stop()
            except Exception as err:  # nothing left to serve: note it and let the session finish
                self.stats.errors += 1
                self.stats.first_error = self.stats.first_error or f"stop: {type(err).__name__}: {err}"
            finally:
                done.set()

        threading.Thread(target=stop, name="live-stop", daemon=True).start()
        return done.wait(self.stop_timeout)

    def __repr__(self) -> str:
        return f"LiveTee({self.url}, log={str(self.path)!r}, serving={self._serving})"
