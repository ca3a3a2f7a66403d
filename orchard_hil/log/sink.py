"""The one interface every session-log writer offers: :class:`LogSink`.

:class:`~orchard_hil.log.SessionLog` writes the MCAP file; :class:`~orchard_hil.log.background.BackgroundLog`
queues for a writer thread in front of one; :class:`~orchard_hil.run.live.LiveTee` also streams to
Foxglove. The run loop and the link's raw-bytes hook take any of them as a ``LogSink``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol, runtime_checkable


class LogSink(Protocol):
    """Messages in, one MCAP session log out (what reaches the file, when, is the sink's business)."""

    @property
    def path(self) -> Path: ...

    @property
    def counts(self) -> Counter[str]: ...

    @property
    def flushes(self) -> int: ...

    @property
    def closed(self) -> bool: ...

    def write(self, topic: str, t_ns: int, payload: Mapping[str, Any], /) -> None:
        """Log the JSON-able ``payload`` on ``topic`` at log time ``t_ns`` [ns]."""
        ...

    def write_raw(self, topic: str, t_ns: int, data: bytes, /) -> None:
        """Log ``data`` verbatim on the raw-bytes ``topic`` at log time ``t_ns`` [ns]."""
        ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class DeferringSink(LogSink, Protocol):
    """A sink that builds a payload on its writer's side (a BackgroundLog's thread, a ProcessLog's
    writer): the loop hands it the function that builds it, not the payload."""

    def write_deferred(self, topic: str, t_ns: int, payload: Callable[[], Mapping[str, Any]], /) -> None:
        """Log ``payload()`` on ``topic`` at log time ``t_ns`` [ns], built when the writer takes it."""
        ...


@runtime_checkable
class ValuesSink(LogSink, Protocol):
    """A sink whose writer process builds payloads from plain values (a ProcessLog): the loop hands
    it a :data:`~orchard_hil.log.records.BUILDERS` kind number and that builder's arguments."""

    def write_values(self, kind: int, t_ns: int, values: tuple[Any, ...], /) -> None:
        """Log ``BUILDERS[kind]``'s payload of ``values`` at log time ``t_ns`` [ns]."""
        ...


class QueuedSink(LogSink, Protocol):
    """A sink whose writing happens off the caller's thread (a BackgroundLog, a ProcessLog): the
    loop kicks it after each tick and acts on its :attr:`error` (stop the robot)."""

    @property
    def error(self) -> BaseException | None: ...

    @property
    def dropped(self) -> int: ...

    def kick(self) -> None:
        """Let the writer take what is queued now (the end of a tick)."""
        ...
