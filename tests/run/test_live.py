"""The live view: a real foxglove-sdk WebSocket server on 127.0.0.1 and a real WebSocket client.

The client below speaks RFC 6455 over a plain socket (the ``websockets`` package is not a dependency
of the project) and the Foxglove WebSocket protocol on top, offering the subprotocols the Foxglove
app offers (foxglove-sdk 0.30 accepts ``foxglove.sdk.v1`` only): it reads serverInfo and advertise,
subscribes to a channel and reads Message Data frames (opcode 0x01: u32 subscription id, u64 log
time, payload). Every server a test starts is stopped in a fixture's finally.
"""

from __future__ import annotations

import base64
import importlib.util
import json
import os
import socket
import struct
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from orchard_hil.errors import OrchardHilError
from orchard_hil.log import SessionLog, pose_in_frame, read_session
from orchard_hil.log.topics import TOPICS
from orchard_hil.run.live import LiveTee, LiveViewError

needs_sdk = pytest.mark.skipif(
    importlib.util.find_spec("foxglove") is None, reason="foxglove-sdk (the 'live' extra) is not installed"
)

LOOPBACK = "127.0.0.1"
WAIT = 10.0  # [s] generous: the machine stalls for up to ~140 ms several times a second
T0_NS = 1_700_000_000_000_000_000  # [ns] a log time like the session's (Unix epoch based)


class FoxgloveClient:
    """A minimal Foxglove WebSocket viewer over a blocking socket (client frames masked)."""

    def __init__(
        self,
        port: int,
        subprotocol: str = "foxglove.sdk.v1, foxglove.websocket.v1",
        rcvbuf: int | None = None,
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(WAIT)
        self.sock.connect((LOOPBACK, port))
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: {LOOPBACK}:{port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                f"Sec-WebSocket-Protocol: {subprotocol}\r\n\r\n"
            ).encode()
        )
        self._buf = b""
        while b"\r\n\r\n" not in self._buf:
            self._fill()
        head, self._buf = self._buf.split(b"\r\n\r\n", 1)
        self.response = head.decode("latin-1")
        self.channels: dict[str, dict[str, Any]] = {}
        self.server_info: dict[str, Any] | None = None

    def close(self) -> None:
        self.sock.close()

    def _fill(self) -> None:
        data = self.sock.recv(65536)
        if not data:
            raise EOFError("server closed the connection")
        self._buf += data

    def _take(self, n: int) -> bytes:
        while len(self._buf) < n:
            self._fill()
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x80 | opcode])
        head += bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def frame(self) -> tuple[int, bytes]:
        """The next text (1) or binary (2) message; answers pings, raises EOFError on close."""
        while True:
            b0, b1 = self._take(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._take(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._take(8))[0]
            payload = self._take(n)
            opcode = b0 & 0x0F
            if opcode == 0x9:
                self._send(0xA, payload)
            elif opcode == 0x8:
                raise EOFError("server sent close")
            elif opcode in (0x1, 0x2):
                return opcode, payload

    def read_until_advertised(self, topics: set[str]) -> None:
        while not topics <= set(self.channels):
            opcode, payload = self.frame()
            if opcode != 0x1:
                continue
            msg = json.loads(payload)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch

    def subscribe(self, topic: str, subscription_id: int) -> None:
        channel_id = self.channels[topic]["id"]
        self._send(
            0x1,
            json.dumps(
                {"op": "subscribe", "subscriptions": [{"id": subscription_id, "channelId": channel_id}]}
            ).encode(),
        )

    def message(self) -> tuple[int, int, bytes]:
        """The next Message Data: (subscription id, log time [ns], payload)."""
        while True:
            opcode, payload = self.frame()
            if opcode == 0x2 and payload[0] == 0x01:
                sub, t_ns = struct.unpack_from("<IQ", payload, 1)
                return sub, t_ns, payload[13:]


@pytest.fixture
def live(tmp_path: Path):
    log = SessionLog(tmp_path / "live.mcap")
    tee = LiveTee(log, host=LOOPBACK, port=0)
    try:
        yield tee
    finally:
        tee.close_server()
        log.close()


@pytest.fixture
def viewer(live: LiveTee):
    client = FoxgloveClient(live.port)
    try:
        yield client
    finally:
        client.close()


@needs_sdk
def test_a_written_pose_reaches_a_subscribed_viewer_and_the_file(
    live: LiveTee, viewer: FoxgloveClient
) -> None:
    assert " 101 " in viewer.response.splitlines()[0]
    assert "sec-websocket-protocol: foxglove.sdk.v1" in viewer.response.lower()
    viewer.read_until_advertised({"/pose"})
    assert viewer.server_info is not None and viewer.server_info["name"] == "orchard-hil"
    viewer.subscribe("/pose", 7)
    assert live.wait_for_subscriber("/pose", WAIT)
    pose = pose_in_frame(T0_NS, 1.25, -0.5, 0.3)
    live.write("/pose", T0_NS, pose)
    sub, t_ns, payload = viewer.message()
    assert (sub, t_ns) == (7, T0_NS)
    assert json.loads(payload) == pose
    assert live.stats.sent == 1 and live.stats.errors == 0

    live.close_server()
    live.log.close()
    session = read_session(live.path)
    logged = session.messages("/pose")
    assert [(m.t_ns, m.payload) for m in logged] == [(T0_NS, pose)]


@needs_sdk
def test_channels_carry_the_session_logs_schemas_and_raw_topics_stay_off_the_wire(
    live: LiveTee, viewer: FoxgloveClient
) -> None:
    json_topics = {name for name, t in TOPICS.items() if t.encoding == "json"}
    viewer.read_until_advertised(json_topics)
    assert set(viewer.channels) == json_topics  # no /raw/...
    for name in ("/pose", "/tf", "/gnss/fix", "/path/reference", "/control/command"):
        ch, t = viewer.channels[name], TOPICS[name]
        assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == (
            "json",
            "jsonschema",
            t.schema_name,
        )
        assert json.loads(ch["schema"]) == t.schema
    assert viewer.channels["/pose"]["schemaName"] == "foxglove.PoseInFrame"


@needs_sdk
def test_topics_without_a_viewer_are_counted_not_sent_and_everything_reaches_the_file(
    live: LiveTee, viewer: FoxgloveClient
) -> None:
    viewer.read_until_advertised({"/control/command", "/pose"})
    viewer.subscribe("/control/command", 1)
    assert live.wait_for_subscriber("/control/command", WAIT)
    n = 50
    for k in range(n):
        t_ns = T0_NS + k * 10_000_000
        live.write(
            "/control/command", t_ns, {"v": 0.01 * k, "w": -0.02 * k, "v_raw": 0.0, "w_raw": float("nan")}
        )
        live.write("/pose", t_ns, pose_in_frame(t_ns, 0.1 * k, 0.0, 0.0))
        live.write_raw("/raw/chassis/tx", t_ns, bytes([k, 1, 2]))
    got = [viewer.message() for _ in range(n)]
    assert [g[1] for g in got] == [T0_NS + k * 10_000_000 for k in range(n)]
    last = json.loads(got[-1][2])
    assert last["v"] == pytest.approx(0.49) and last["w_raw"] is None  # NaN travels as null, as in the file
    assert (live.stats.sent, live.stats.unsubscribed, live.stats.skipped_raw) == (n, n, n)
    assert live.subscribers("/control/command") == 1 and live.subscribers("/pose") == 0
    live.close_server()
    live.log.close()
    session = read_session(live.path)
    assert (session.count("/control/command"), session.count("/pose"), session.count("/raw/chassis/tx")) == (
        n,
        n,
        n,
    )


@needs_sdk
def test_a_viewer_that_stops_reading_never_blocks_the_writer(tmp_path: Path) -> None:
    """Writes to a stuck viewer complete (the SDK drops its oldest messages); close still returns."""
    log = SessionLog(tmp_path / "slow.mcap")
    tee = LiveTee(log, host=LOOPBACK, port=0, backlog=16, stop_timeout=2.0)
    client = FoxgloveClient(tee.port, rcvbuf=4096)
    try:
        client.read_until_advertised({"/control/command"})
        client.subscribe("/control/command", 3)
        assert tee.wait_for_subscriber("/control/command", WAIT)
        n = 20_000
        filler = "x" * 400  # [bytes] a few MB in all: more than the socket buffers hold
        done = threading.Event()

        def write_all() -> None:
            for k in range(n):
                tee.write(
                    "/control/command",
                    T0_NS + k,
                    {"v": 0.0, "w": 0.0, "v_raw": 0.0, "w_raw": 0.0, "note": filler},
                )
            done.set()

        writer = threading.Thread(target=write_all, daemon=True)
        writer.start()
        assert done.wait(60.0), "writes blocked on a viewer that does not read"
        assert tee.stats.sent == n and tee.stats.errors == 0
        # The viewer reads again: what it gets is in order and ends with the newest message.
        times: list[int] = []
        while not times or times[-1] != T0_NS + n - 1:
            times.append(client.message()[1])
        assert times == sorted(times)
        assert len(times) < n, "expected the SDK to drop messages for a viewer 20000 messages behind"
    finally:
        client.close()
        tee.close_server()
        log.close()
    assert read_session(tmp_path / "slow.mcap").count("/control/command") == n


@needs_sdk
def test_close_server_is_bounded_and_idempotent_and_writes_still_reach_the_file(
    live: LiveTee, viewer: FoxgloveClient
) -> None:
    viewer.read_until_advertised({"/pose"})
    viewer.subscribe("/pose", 1)
    assert live.wait_for_subscriber("/pose", WAIT)
    live.close_server()
    assert live.close_server() is True
    live.write("/pose", T0_NS, pose_in_frame(T0_NS, 0.0, 0.0, 0.0))
    assert live.stats.sent == 0
    live.log.close()
    assert read_session(live.path).count("/pose") == 1


@needs_sdk
def test_a_taken_port_is_a_one_line_error(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as other:
        other.bind((LOOPBACK, 0))
        other.listen(1)
        port = other.getsockname()[1]
        with SessionLog(tmp_path / "taken.mcap") as log, pytest.raises(LiveViewError) as err:
            LiveTee(log, host=LOOPBACK, port=port)
    assert isinstance(err.value, OrchardHilError)
    assert f"ws://{LOOPBACK}:{port}" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("port", [70000, -1])
def test_a_port_out_of_range_is_a_one_line_error(tmp_path: Path, port: int) -> None:
    with SessionLog(tmp_path / "port.mcap") as log:
        with pytest.raises(LiveViewError, match=r"live port: must be in \[0, 65535\]"):
            LiveTee(log, port=port)


def test_without_foxglove_sdk_live_fails_with_one_line_naming_the_package(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)  # what `import foxglove` meets where it is absent
    with SessionLog(tmp_path / "nofox.mcap") as log, pytest.raises(LiveViewError) as err:
        LiveTee(log)
    assert "foxglove-sdk" in str(err.value) and "\n" not in str(err.value)
    assert isinstance(err.value, OrchardHilError)


@needs_sdk
def test_the_reference_path_is_sent_again_to_each_viewer_that_subscribes_after_it(live: LiveTee) -> None:
    """/path/reference is written once, before any viewer can subscribe: each new subscriber gets it,
    and only that subscriber (a viewer already holding it gets nothing twice)."""
    from orchard_hil.log import poses_in_frame

    path = poses_in_frame(T0_NS, [(0.0, 0.0, 0.0), (6.0, 0.0, 0.0), (6.0, 2.0, 3.14)])
    live.write("/path/reference", T0_NS, path)
    first, second = FoxgloveClient(live.port), FoxgloveClient(live.port)
    try:
        for viewer in (first, second):
            viewer.read_until_advertised({"/path/reference", "/pose"})
        first.subscribe("/path/reference", 1)
        first.subscribe("/pose", 2)
        assert first.message() == (1, T0_NS, json.dumps(path, separators=(",", ":")).encode())
        assert live.wait_for_subscriber("/pose", WAIT)
        second.subscribe("/path/reference", 5)
        sub, t_ns, payload = second.message()
        assert (sub, t_ns, json.loads(payload)) == (5, T0_NS, path)
        pose = pose_in_frame(T0_NS + 10, 1.0, 2.0, 0.5)
        live.write("/pose", T0_NS + 10, pose)
        sub, t_ns, payload = first.message()  # the pose, not the path a second time
        assert (sub, t_ns, json.loads(payload)) == (2, T0_NS + 10, pose)
        assert live.stats.resent == 2 and live.stats.errors == 0
    finally:
        first.close()
        second.close()
