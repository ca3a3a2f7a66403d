"""Session logs generated for the log tests with the real SessionLog."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from orchard_hil.log import SessionLog, pose_in_frame, session_metadata

TICK_NS = 10_000_000  # [ns] 100 Hz


def write_session(path: Path, ticks: int, *, flush_interval: float = 1.0, close: bool = True) -> SessionLog:
    """A small deterministic session: command, pose and raw bytes every tick."""
    log = SessionLog(
        path,
        metadata=session_metadata(
            {"loop": {"rate": 100.0}},
            command="test",
            protocol={"major": "1", "minor": "0", "fingerprint": "0x01"},
        ),
        flush_interval=flush_interval,
    )
    for k in range(ticks):
        t_ns = k * TICK_NS
        t = t_ns * 1e-9
        log.write(
            "/control/command",
            t_ns,
            {
                "v": 0.5 + 0.1 * math.sin(t),
                "w": 0.2 * math.cos(t),
                "v_raw": 0.5,
                "w_raw": 0.2,
                "counter": k % 16,
            },
        )
        log.write("/pose", t_ns, pose_in_frame(t_ns, t, math.sin(t), 0.1 * t))
        log.write_raw("/raw/chassis/tx", t_ns, bytes([k % 256, 0, 1, 2]))
    if close:
        log.close()
    return log


@pytest.fixture
def session_writer():
    """The :func:`write_session` helper, for tests that need their own session shape."""
    return write_session


@pytest.fixture
def small_session(tmp_path: Path) -> Path:
    path = tmp_path / "small.mcap"
    write_session(path, 500)
    return path
