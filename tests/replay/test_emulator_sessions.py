"""Replay on a session the real host wrote against the emulator, in separate processes over ptys.

``orchard-hil emulate --check`` runs ``python3 -m emulator`` and ``orchard-hil run`` against it on the
CI scenario (one shared run, tests/conftest.py), which writes the session log; the report's figures are then
checked against figures computed here from the logged channels with the plain mcap reader.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from orchard_hil.log import read_session
from orchard_hil.replay import format_report, report_session


@pytest.fixture(scope="module")
def emulated_session(ci_check_session) -> Path:
    """The log of the shared real run (tests/conftest.py: ``orchard-hil emulate --check``, the host
    against ``python3 -m emulator`` over ptys). It may end stopped or, on a stalled machine, in a
    fault: either way it must end cleanly and leave a whole log, which is what is replayed here."""
    log, run = ci_check_session
    assert "Traceback" not in run.stderr + run.stdout, run.stderr
    assert log.exists(), run.stderr
    return log


@pytest.mark.e2e
@pytest.mark.realtime
def test_report_on_a_run_against_the_emulator(emulated_session: Path, independent, tracking_matches) -> None:
    session = read_session(emulated_session)
    report = report_session(session)
    assert not report.truncated and report.bad_chunks == 0
    for topic in (
        "/control/command",
        "/chassis/odometry",
        "/chassis/imu",
        "/chassis/status",
        "/loop/timing",
        "/link/counters",
        "/supervisor/state",
        "/raw/chassis/rx",
        "/raw/chassis/tx",
        "/raw/gnss/rx",
        "/tick/inputs",
        "/estimate/quality",
    ):
        assert report.channels.get(topic, 0) > 0, topic
    if report.channels.get("/control/tracking"):
        for topic in ("/pose", "/gnss/fix", "/tf", "/path/reference", "/control/sliding", "/reference"):
            assert report.channels.get(topic, 0) > 0, topic
        tracking_matches(report, independent.tracking(emulated_session))
    else:
        assert report.tracking is None
    timing = [p for _, p in independent.logged(emulated_session, "/loop/timing")]
    assert report.loop is not None and report.link is not None
    assert report.loop.ticks == len(timing) and report.loop.nominal_from == "config"
    assert (report.loop.overruns, report.loop.skipped) == (timing[-1]["overruns"], timing[-1]["skipped"])
    last = independent.logged(emulated_session, "/link/counters")[-1][1]
    assert (report.link.frames_in, report.link.frames_out) == (last["frames_in"], last["frames_out"])
    states = [p["state"] for _, p in independent.logged(emulated_session, "/supervisor/state")]
    assert [s for _, s, _ in report.transitions] == states and states[-1] in ("stopped", "fault")
    assert "tracking" in format_report(report)
