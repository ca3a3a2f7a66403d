"""The background session-log writer: nothing lost on close, errors kept for the loop, bounded queue."""

from __future__ import annotations

from orchard_hil.log import SessionLog, read_session
from orchard_hil.log.background import BackgroundLog


def test_everything_written_reaches_the_file_in_order(tmp_path):
    path = tmp_path / "s.mcap"
    with SessionLog(path) as log, BackgroundLog(log) as bg:
        for k in range(5000):
            bg.write(
                "/control/command",
                1_000 + k * 10_000_000,
                {"v": k * 0.001, "w": 0.0, "v_raw": 0.0, "w_raw": 0.0},
            )
            bg.write_raw("/raw/chassis/tx", 1_000 + k * 10_000_000, bytes([k & 0xFF]))
            if k % 15 == 0:
                bg.kick()
    s = read_session(path)
    v = [m.payload["v"] for m in s.iter_messages("/control/command")]
    assert v == [k * 0.001 for k in range(5000)]
    assert [m.payload for m in s.iter_messages("/raw/chassis/tx")][:3] == [b"\x00", b"\x01", b"\x02"]
    assert not s.truncated


def test_a_write_error_is_kept_not_raised_in_the_loop(tmp_path):
    path = tmp_path / "s.mcap"
    log = SessionLog(path)
    bg = BackgroundLog(log)
    bg.write("/not/a/topic", 1, {"x": 1})
    bg.flush()
    assert bg.error is not None and "/not/a/topic" in str(bg.error)
    bg.close()


def test_a_full_queue_drops_and_counts(tmp_path):
    with SessionLog(tmp_path / "s.mcap") as log:
        bg = BackgroundLog(log, max_pending=10, idle_drain=60.0)
        for k in range(25):
            bg.write("/events", k, {"level": "info", "text": str(k)})
        assert bg.dropped >= 15 - 1 and bg.pending <= 10
        bg.close()
    assert read_session(tmp_path / "s.mcap").count("/events") == 25 - bg.dropped
