"""SessionLog -> read_session round trips: payloads, metadata, schemas, sequences, errors."""

from __future__ import annotations

import json
import math
import tempfile
import threading
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.log import (
    TOPICS,
    LogError,
    NotMcap,
    SessionLog,
    UnknownTopic,
    frame_transform,
    location_fix,
    payload_problems,
    pose_in_frame,
    poses_in_frame,
    read_session,
)
from orchard_hil.log.schemas import quaternion_yaw, yaw_quaternion

TICK_NS = 10_000_000  # [ns] of the generated sessions


def test_round_trip_payloads_counts_and_metadata(small_session: Path) -> None:
    s = read_session(small_session)
    assert not s.truncated and s.problem == "" and s.bad_chunks == 0
    assert s.message_count == 1500
    assert {t: c.count for t, c in s.channels.items()} == {
        "/control/command": 500,
        "/pose": 500,
        "/raw/chassis/tx": 500,
    }
    assert s.duration == pytest.approx(499 * TICK_NS * 1e-9)
    assert s.config == {"loop": {"rate": 100.0}}
    assert s.metadata["protocol"]["fingerprint"] == "0x01"
    assert "numpy" in s.metadata["versions"] and s.metadata["session"]["command"] == "test"
    cmds = s.messages("/control/command")
    assert [m.sequence for m in cmds] == list(range(1, 501))
    assert [m.t_ns for m in cmds] == [k * TICK_NS for k in range(500)]
    t = 123 * TICK_NS * 1e-9
    assert cmds[123].payload == {
        "v": 0.5 + 0.1 * math.sin(t),
        "w": 0.2 * math.cos(t),
        "v_raw": 0.5,
        "w_raw": 0.2,
        "counter": 123 % 16,
    }
    raw = s.messages("/raw/chassis/tx")
    assert raw[300].payload == bytes([300 % 256, 0, 1, 2])
    cols = s.columns("/control/command", ["v", "counter"])
    assert cols["t"][-1] == pytest.approx(4.99) and cols["counter"][17] == 1.0


def test_well_known_topics_carry_foxglove_schema_names(tmp_path: Path) -> None:
    path = tmp_path / "fox.mcap"
    with SessionLog(path) as log:
        log.write("/pose", 0, pose_in_frame(0, 1.0, 2.0, 0.5))
        log.write("/gnss/fix", 0, location_fix(0, 48.1, 11.5, 520.0, 0.02, 0.03, 0.05))
        log.write("/tf", 0, frame_transform(0, 1.0, 2.0, 0.5))
        log.write("/path/reference", 0, poses_in_frame(0, [(0.0, 0.0, 0.0), (1.0, 1.0, 0.7)]))
        log.write("/path/driven", 0, poses_in_frame(0, []))
    s = read_session(path)
    names = {t: c.schema_name for t, c in s.channels.items()}
    assert names == {
        "/pose": "foxglove.PoseInFrame",
        "/gnss/fix": "foxglove.LocationFix",
        "/tf": "foxglove.FrameTransform",
        "/path/reference": "foxglove.PosesInFrame",
        "/path/driven": "foxglove.PosesInFrame",
    }
    assert all(c.encoding == "json" for c in s.channels.values())
    fix = s.messages("/gnss/fix")[0].payload
    assert fix["position_covariance"][4] == pytest.approx(0.03**2) and fix["position_covariance_type"] == 2
    for m in s.iter_messages():
        assert payload_problems(m.topic, m.payload) == []


def test_every_topic_has_a_titled_object_schema() -> None:
    for t in TOPICS.values():
        assert t.schema is not None and t.schema["type"] == "object" and t.schema_name
        json.dumps(t.schema)  # serialisable as the MCAP schema record
        assert (t.encoding == "raw") is t.name.startswith("/raw/")  # raw bytes kept as base64 JSON


@given(st.floats(-math.pi, math.pi, exclude_min=True))
def test_yaw_quaternion_round_trips(theta: float) -> None:
    q = yaw_quaternion(theta)
    assert q["z"] ** 2 + q["w"] ** 2 == pytest.approx(1.0)
    assert quaternion_yaw(q) == pytest.approx(theta, abs=1e-12)


_values = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.integers(-(2**53), 2**53),
    st.booleans(),
    st.text(max_size=20),
    st.none(),
    st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=4),
)


@settings(max_examples=30)
@given(
    st.lists(st.dictionaries(st.text(min_size=1, max_size=12), _values, max_size=6), min_size=1, max_size=20)
)
def test_any_json_payload_round_trips_exactly(payloads: list[dict]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "h.mcap"
        with SessionLog(path, flush_interval=1e-9) as log:  # a chunk per message: exercises chunk boundaries
            for k, p in enumerate(payloads):
                log.write("/tick/inputs", k, p)
        back = read_session(path).messages("/tick/inputs")
    assert [m.payload for m in back] == payloads
    assert [m.t_ns for m in back] == list(range(len(payloads)))


def test_non_finite_values_are_logged_as_null_and_read_as_nan(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    with SessionLog(path) as log:
        log.write(
            "/control/command",
            5,
            {"v": float("nan"), "w": float("inf"), "v_raw": 0.0, "w_raw": 0.0, "counter": 0},
        )
    s = read_session(path)
    assert s.messages("/control/command")[0].payload["v"] is None
    cols = s.columns("/control/command", ["v", "w", "v_raw"])
    assert math.isnan(cols["v"][0]) and math.isnan(cols["w"][0]) and cols["v_raw"][0] == 0.0


def test_misuse_is_a_clear_error(tmp_path: Path) -> None:
    log = SessionLog(tmp_path / "e.mcap")
    with pytest.raises(UnknownTopic, match="/control/comand: not a session-log topic"):
        log.write("/control/comand", 0, {})
    with pytest.raises(LogError, match="use write_raw"):
        log.write("/raw/gnss/rx", 0, {})
    with pytest.raises(LogError, match="use write for it"):
        log.write_raw("/pose", 0, b"x")
    log.close()
    log.close()  # idempotent
    with pytest.raises(LogError, match="after the session log was closed"):
        log.write("/events", 1, {"level": "info", "text": "late"})
    assert read_session(tmp_path / "e.mcap").message_count == 0
    with pytest.raises(LogError, match="flush_interval"):
        SessionLog(tmp_path / "f.mcap", flush_interval=0)


def test_reading_what_is_not_a_session_log(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no such session log"):
        read_session(tmp_path / "missing.mcap")
    (tmp_path / "text.mcap").write_text("hello, not mcap\n")
    with pytest.raises(NotMcap, match="not an MCAP file"):
        read_session(tmp_path / "text.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(NotMcap, match="empty"):
        read_session(tmp_path / "empty.mcap")
    with pytest.raises(LogError, match="is a directory"):
        read_session(tmp_path)
    with pytest.raises(LogError, match="cannot create"):
        SessionLog(tmp_path / "text.mcap" / "below.mcap")


def test_concurrent_writers_lose_nothing(tmp_path: Path) -> None:
    path = tmp_path / "threads.mcap"
    n = 2000
    with SessionLog(path, flush_interval=0.05) as log:

        def rx() -> None:
            for k in range(n):
                log.write_raw("/raw/chassis/rx", k * 1000, b"\x01\x02")

        reader = threading.Thread(target=rx)
        reader.start()
        for k in range(n):
            log.write(
                "/loop/timing",
                k * 1000,
                {"period": 0.01, "compute": 1e-4, "wake_error": 0.0, "overruns": 0, "skipped": 0},
            )
        reader.join(timeout=30)
    s = read_session(path)
    assert s.count("/raw/chassis/rx") == n and s.count("/loop/timing") == n
    assert [m.sequence for m in s.messages("/raw/chassis/rx")] == list(range(1, n + 1))


def test_flush_is_driven_by_log_time(tmp_path: Path, session_writer) -> None:
    path = tmp_path / "open.mcap"
    log = session_writer(path, 250, flush_interval=1.0, close=False)  # 2.49 s of log time
    try:
        assert log.flushes == 2
        # what is on disk while the log is still open: everything up to the flush at t = 2.0 s
        s = read_session(path)
        assert s.truncated
        assert s.count("/control/command") == 201 and s.count("/pose") == 200
    finally:
        log.close()
    assert read_session(path).count("/pose") == 250
