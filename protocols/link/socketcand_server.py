"""The server side of socketcand's TCP protocol: a CAN bus offered on 127.0.0.1 to python-can's
``socketcand`` interface, so a host reaches the chassis (the emulator) over TCP as it would reach
a remote robot's bus through a real socketcand daemon.

Protocol (rawmode only, one client at a time; a new client replaces the old one)::

    server: < hi >            client: < open can0 >     server: < ok >
    client: < rawmode >       server: < ok >
    client: < send 123 3 11 22 ab >                       (id hex, length hex, bytes hex)
    server: < frame 123 1700000000.123456 1122AB >        (id hex, time [s], data hex)

Anything else from the client is counted by reason (``socketcand_syntax``, ``socketcand_state``,
``extended_id``) and answered with ``< error ... >``; the parser never raises.
"""

from __future__ import annotations

import collections
import select
import socket
import time

from protocols.errors import LinkError
from protocols.link.base import Clock, Link, RawRead, Tap, TxDropped
from protocols.link.config import LinkConfig
from protocols.signing import Verifier

MAX_MESSAGE = 256  # [bytes] longest "< ... >" kept; a longer run without ">" is discarded


class SocketcandParser:
    """The server's half of the conversation, as a pure state machine (no sockets)."""

    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.state = "greeted"  # -> "open" -> "raw"
        self.rejected: collections.Counter[str] = collections.Counter()
        self._buf = b""

    def feed(self, chunk: bytes) -> tuple[list[tuple[int, bytes]], bytes]:
        """The frames the client sent and the reply bytes for it."""
        frames: list[tuple[int, bytes]] = []
        reply = bytearray()
        self._buf += chunk
        while True:
            start = self._buf.find(b"<")
            if start < 0:
                self._buf = b""
                break
            end = self._buf.find(b">", start)
            if end < 0:
                self._buf = self._buf[start:]
                if len(self._buf) > MAX_MESSAGE:
                    self.rejected["socketcand_syntax"] += 1
                    self._buf = b""
                break
            words = self._buf[start + 1 : end].split()
            self._buf = self._buf[end + 1 :]
            reply += self._message(words, frames)
        return frames, bytes(reply)

    def _message(self, words: list[bytes], frames: list[tuple[int, bytes]]) -> bytes:
        if words == [b"open", self.channel.encode()] and self.state == "greeted":
            self.state = "open"
            return b"< ok >"
        if words == [b"rawmode"] and self.state == "open":
            self.state = "raw"
            return b"< ok >"
        if words[:1] == [b"send"]:
            if self.state != "raw":
                self.rejected["socketcand_state"] += 1
                return b"< error not in rawmode >"
            try:
                can_id, length = int(words[1], 16), int(words[2], 16)
                data = bytes(int(b, 16) for b in words[3:])
            except (IndexError, ValueError):
                self.rejected["socketcand_syntax"] += 1
                return b"< error bad send >"
            if len(data) != length or length > 8 or any(len(b) > 2 for b in words[3:]):
                self.rejected["socketcand_syntax"] += 1
                return b"< error bad send >"
            if len(words[1]) > 3 or can_id > 0x7FF:
                self.rejected["extended_id"] += 1
                return b""
            frames.append((can_id, data))
            return b""
        self.rejected[
            "socketcand_state" if words[:1] in ([b"open"], [b"rawmode"]) else "socketcand_syntax"
        ] += 1
        return b"< error unknown command >"


class SocketcandServer(Link):
    """A Link (the chassis side) serving one CAN channel on a TCP port via socketcand's protocol.

    ``port_string`` is what the host passes to ``open_link``. Frames sent while no client is in
    rawmode are dropped and counted as ``tx_dropped["bus_closed"]``. With a ``verifier`` only
    commands signed as SPEC.md 4.4 are delivered.
    """

    VERIFIES = True

    def __init__(
        self,
        channel: str = "can0",
        host: str = "127.0.0.1",
        port: int = 0,
        config: LinkConfig = LinkConfig(),
        tap: Tap | None = None,
        clock: Clock = time.monotonic,
        verifier: Verifier | None = None,
    ) -> None:
        self.channel = channel
        try:
            self._listener = socket.create_server((host, port))
        except OSError as err:
            raise LinkError(f"socketcand server on {host}:{port}: {err.strerror or err}") from err
        self.host, self.tcp_port = self._listener.getsockname()[:2]
        self.port_string = f"socketcand:{self.host}:{self.tcp_port}/{channel}"
        self._client: socket.socket | None = None
        self._parser = SocketcandParser(channel)
        self._rejected_before: collections.Counter[str] = collections.Counter()
        try:
            super().__init__(f"socketcand server {self.host}:{self.tcp_port}", config, tap, clock, verifier)
        except BaseException:
            self._listener.close()
            raise
        self._start()

    @property
    def client_ready(self) -> bool:
        """True once a client opened the channel in rawmode."""
        return self._client is not None and self._parser.state == "raw"

    def _open_raw(self) -> None:
        """The listening socket is open from the constructor on."""

    def _close_raw(self) -> None:
        self._drop_client()
        self._listener.close()

    def _drop_client(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            client.close()
        self._rejected_before.update(self._parser.rejected)
        self._parser = SocketcandParser(self.channel)

    def _read_raw(self, timeout: float) -> RawRead | None:
        sockets = [self._listener] + ([self._client] if self._client is not None else [])
        ready, _, _ = select.select(sockets, [], [], timeout)
        if self._listener in ready:
            client, _ = self._listener.accept()
            client.settimeout(self._config.write_timeout)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._tx_lock:
                self._drop_client()  # one client at a time: the newest wins
                self._client = client
                self._send_reply(b"< hi >")
            return None
        if self._client is None or self._client not in ready:
            return None
        try:
            chunk = self._client.recv(65536)
        except OSError:
            chunk = b""
        if not chunk:  # the client went away; keep listening
            with self._tx_lock:
                self._drop_client()
            return None
        frames, reply = self._parser.feed(chunk)
        if reply:
            with self._tx_lock:
                self._send_reply(reply)
        return RawRead(chunk, frames)

    def _send_reply(self, reply: bytes) -> None:
        client = self._client
        assert client is not None  # a reply answers what the client just sent
        try:
            client.sendall(reply)
            self._call_tap("tx", reply)
        except OSError:
            self._count_drop("reply_timeout")

    def _write_raw(self, can_id: int, data: bytes) -> bytes:
        client = self._client
        if client is None or not self.client_ready:
            raise TxDropped("bus_closed")
        t = time.time()  # socketcand stamps frames with the wall clock [s]
        wire = b"< frame %03X %d.%06d %s >" % (
            can_id,
            int(t),
            int((t % 1) * 1e6),
            data.hex().upper().encode(),
        )
        try:
            client.sendall(wire)
        except OSError as err:  # a timeout mid-message leaves the stream unusable: drop the client
            self._drop_client()
            raise TxDropped("timeout") from err
        return wire

    def _wire_rejected(self) -> dict[str, int]:
        return dict(self._rejected_before + self._parser.rejected)


def serve_socketcand(
    channel: str = "can0",
    *,
    host: str = "127.0.0.1",
    port: int = 0,
    config: LinkConfig = LinkConfig(),
    tap: Tap | None = None,
    verifier: Verifier | None = None,
) -> SocketcandServer:
    """Serve the chassis protocol as a CAN bus on ``host:port`` (0: any free port) for python-can's
    ``socketcand`` interface; the host opens ``server.port_string``. Only loopback unless ``host``
    says otherwise: a chassis bus must not be reachable from the network by accident."""
    return SocketcandServer(channel, host, port, config, tap, verifier=verifier)
