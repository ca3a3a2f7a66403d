"""The ProcessLog's writer process builds the payloads from the values the loop hands it: every
message of a session comes out byte for byte as a SessionLog in the host writes it."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from mcap.reader import make_reader

from orchard_hil.log import SessionLog
from orchard_hil.log.process import LogServer, ProcessLog
from orchard_hil.log.records import (
    BUILDERS,
    ChassisStatusRecord,
    EventRecord,
    ImuRecord,
    LoopTimingRecord,
    OdometryRecord,
    write_record,
)
from orchard_hil.log.sink import LogSink
from orchard_hil.run.session import write_tick_inputs, write_tick_output
from orchard_hil.run.tick import TickInputs, TickOutput
from orchard_hil.twin import closed_loop, load

T0_NS = 1_700_000_000_000_000_000


def ns(t: float) -> int:
    return T0_NS + int(round(t * 1e9))


@pytest.fixture(scope="module")
def ticks() -> list[tuple[TickInputs, TickOutput]]:
    """A real closed loop (the Tick against the emulator's World): GNSS epochs, the supervisor's
    transitions, tracking; enough ticks to cross several flush intervals."""
    host, emu = load("ci_short.toml")
    run = closed_loop(host, emu, duration=6.0)
    assert any(i.gnss for i in run.inputs) and any(o.tracking is not None for o in run.outputs)
    return list(zip(run.inputs, run.outputs))


def log_session(log: LogSink, ticks: list[tuple[TickInputs, TickOutput]], kick: bool) -> None:
    """What RunSession writes for these ticks (the same functions), a kick after each tick."""
    for k, (inputs, out) in enumerate(ticks):
        for s in inputs.odometry:
            write_record(log, ns(s.t), OdometryRecord(s.v_left, s.v_right, k & 0xF, "OK"))
        for i in inputs.imu:
            write_record(log, ns(i.t), ImuRecord(i.yaw_rate, i.accel_x, i.accel_y))
        for st in inputs.status:
            write_record(log, ns(st.t), ChassisStatusRecord("ENABLED", st.faults, st.battery_voltage, k))
        for c in inputs.gnss:
            log.write_raw("/raw/gnss/rx", ns(c.t), c.data)
        t_ns = ns(inputs.t)
        write_tick_inputs(log, inputs, t_ns)
        write_tick_output(log, out, t_ns, ns)
        log.write_raw("/raw/chassis/tx", t_ns, bytes([k & 0xFF, 0, 7]))
        if k % 100 == 0:
            log.write("/link/counters", t_ns, {"frames_in": k, "rejected": {"crc": 0}})
            write_record(log, t_ns, EventRecord("info", f"tick {k}"))
        write_record(log, t_ns, LoopTimingRecord(inputs.dt, 1e-4 * (k % 7), -1e-6, k, 0, math.nan))
        if kick:
            log.kick()  # type: ignore[attr-defined]


def messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as f:
        return [
            (channel.topic, m.log_time, m.sequence, m.data)
            for _, channel, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def test_the_writer_process_writes_the_messages_a_session_log_writes(
    tmp_path: Path, ticks: list[tuple[TickInputs, TickOutput]]
) -> None:
    meta = {"session": {"command": "same file"}}
    with SessionLog(tmp_path / "host.mcap", metadata=meta) as log:
        log_session(log, ticks, kick=False)
    with LogServer.start() as server, ProcessLog(server, tmp_path / "process.mcap", metadata=meta) as plog:
        log_session(plog, ticks, kick=True)
        plog.flush()
        assert plog.error is None and plog.dropped == 0
        counts = plog.counts
    host, child = messages(tmp_path / "host.mcap"), messages(tmp_path / "process.mcap")
    assert len(child) == len(host) and child == host
    built = {topic for topic, _ in BUILDERS} | {"/tick/inputs"}
    topics = {m[0] for m in host}
    assert {"/pose", "/tf", "/gnss/fix", "/tick/inputs", "/control/tracking"} <= topics & built
    assert counts == {t: sum(1 for m in host if m[0] == t) for t in topics}


def test_a_value_the_writer_cannot_encode_comes_back_as_the_error(tmp_path: Path) -> None:
    with LogServer.start() as server, ProcessLog(server, tmp_path / "s.mcap") as log:
        write_record(log, 1, EventRecord("info", "fine"))
        write_record(log, 2, EventRecord("info", object()))  # type: ignore[arg-type]
        log.write("/events", 3, {"level": "info", "text": "after"})
        log.flush()
        assert log.error is not None and "/events" in str(log.error)
