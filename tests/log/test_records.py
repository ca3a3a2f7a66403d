"""Typed log records: each fits its registered topic's schema and reads back as the same record."""

from __future__ import annotations

import pytest

from orchard_hil.log import SessionLog, payload_problems, read_session
from orchard_hil.log.records import (
    ChassisStatusRecord,
    CommandRecord,
    EstimateQualityRecord,
    EstimateStateRecord,
    EventRecord,
    FlatRecord,
    ImuRecord,
    LoopTimingRecord,
    OdometryRecord,
    ReferenceRecord,
    SlidingRecord,
    SupervisorStateRecord,
    TrackingRecord,
    read_records,
    write_record,
)
from orchard_hil.log.topics import TOPICS

RECORDS: list[FlatRecord] = [
    CommandRecord(0.5, -0.1, 0.7, -0.2),
    EstimateQualityRecord(0.02, 0.01, True, ("gnss", "gyro"), {"gnss": 3}),
    EstimateStateRecord(1.0, 2.0, 0.3, 0.5, 0.01, 1e-4),
    ReferenceRecord(1.0, 2.0, 0.3, 0.5, 0.0),
    TrackingRecord(1.0, 2.0, 0.3, 0.01, -0.02, 0.003, -0.019, 0.012),
    SlidingRecord(0.1, 0.2, 0.3, 0.6, 0.6, 0.6, 0.31, 0.02),
    SupervisorStateRecord("tracking", "handshake done"),
    EventRecord("warning", "scheduler: SCHED_OTHER (SCHED_FIFO refused: Invalid argument)"),
    LoopTimingRecord(0.01, 8e-5, 1e-5, 0, 2),
    OdometryRecord(0.5, 0.52, 7, "OK"),
    ImuRecord(0.01, 0.1, -0.05),
    ChassisStatusRecord("ENABLED", 0, 24.1, 9),
]


@pytest.mark.parametrize("record", RECORDS, ids=lambda r: type(r).__name__)
def test_a_record_fits_its_topic_and_reads_back(record):
    assert record.TOPIC is TOPICS[record.TOPIC.name]
    assert payload_problems(record.TOPIC.name, record.payload()) == []
    assert type(record).from_payload(record.payload()) == record


def test_records_written_to_a_log_read_back_by_type(tmp_path):
    path = tmp_path / "records.mcap"
    with SessionLog(path) as log:
        for k, record in enumerate(RECORDS):
            write_record(log, 1_000 + k, record)
    session = read_session(path)
    for k, record in enumerate(RECORDS):
        assert list(read_records(session, type(record))) == [(1_000 + k, record)]
