"""Report figures against figures computed here, independently, from the logged channels.

The reference figures read the file with the plain ``mcap`` reader and ``json`` and integrate with
explicit loops, so a mistake in orchard_hil's reader, alignment or metrics shows up as a mismatch.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from orchard_hil.log import read_session
from orchard_hil.replay import format_comparison, format_report, metric_values, report_json, report_session


@pytest.fixture(scope="module")
def report(tracking_session: Path):
    return report_session(read_session(tracking_session))


def test_tracking_figures_match_an_independent_computation(
    tracking_session: Path, report, independent, tracking_matches
) -> None:
    expected = independent.tracking(tracking_session)
    assert expected["samples"] == 1150 and expected["settling_x"] is not None  # not vacuous: it settles in x
    # the two cross-track figures differ: to the reference point of each instant, and to the path
    assert expected["cross_track_rms"] is not None and expected["tracking_error_rms"] is not None
    assert expected["cross_track_rms"] != pytest.approx(expected["tracking_error_rms"])
    tracking_matches(report, expected)


def test_loop_link_estimator_and_events_match_the_channels(
    tracking_session: Path, report, independent
) -> None:
    timing = [p for _, p in independent.logged(tracking_session, "/loop/timing")]
    err = np.abs(np.array([p["period"] for p in timing]) - 0.01)
    lp = report.loop
    assert lp.ticks == 1200 and lp.nominal_from == "config" and lp.nominal_period == pytest.approx(0.01)
    assert lp.overruns == 3 and lp.skipped == 1
    assert lp.period_error_p50 == pytest.approx(float(np.percentile(err, 50)))
    assert lp.period_error_p99 == pytest.approx(float(np.percentile(err, 99)))
    assert lp.rate_hz == pytest.approx(1199 / 11.99, rel=1e-6)
    lk = report.link
    last = independent.logged(tracking_session, "/link/counters")[-1][1]
    assert (lk.frames_in, lk.frames_out, lk.crc_errors, lk.lost) == (
        last["frames_in"],
        last["frames_out"],
        3,
        1,
    )
    assert lk.odometry_verdicts == {"OK": 1199, "LOST": 1}
    assert (lk.tx_dropped, lk.disconnects, lk.reconnects) == ({"disconnected": 2}, 1, 1)
    es = report.estimator
    assert (es.ticks, es.not_ready_ticks, es.stale_ticks) == (120, 2, {"gnss": 6})
    assert es.rejections == {"gnss": 5, "odometry": 0}
    start = min(independent.log_times(tracking_session))
    sup = independent.logged(tracking_session, "/supervisor/state")
    assert report.transitions == [((ns - start) * 1e-9, p["state"], p["reason"]) for ns, p in sup]
    assert [s for _, s, _ in report.transitions] == [
        "starting",
        "tracking",
        "degraded",
        "tracking",
        "stopped",
    ]
    assert [(b, m) for _, b, m in report.faults] == [(0, "ENABLED"), (16, "ENABLED"), (0, "ENABLED")]
    assert report.faults[1][0] == pytest.approx(
        (independent.logged(tracking_session, "/chassis/status")[60][0] - start) * 1e-9
    )
    assert report.duration == pytest.approx((max(independent.log_times(tracking_session)) - start) * 1e-9)
    assert report.channels["/control/command"] == 1200 and not report.truncated


def test_text_and_json_say_the_same(report) -> None:
    text = format_report(report)
    for needle in (
        "complete file",
        "degraded",
        "telemetry silent 0.12 s",
        "command_limit",
        "SCHED_FIFO not permitted",
        "CRC errors 3",
        "frames lost (E2E) 1",
        "gnss 6 ticks",
        "overruns 3, skipped ticks 1",
        "iae_position",
    ):
        assert needle in text, needle
    j = report_json(report)
    json.dumps(j, allow_nan=False)
    assert j["tracking"]["metrics"]["iae_position"] == report.tracking.metrics["iae_position"]
    assert j["faults"][1]["names"] == ["command_limit"]
    assert j["transitions"][2]["state"] == "degraded"


def test_two_sessions_side_by_side(report, other_gain_session: Path) -> None:
    other = report_session(read_session(other_gain_session))
    a, b = metric_values(report), metric_values(other)
    assert a["iae_position"] != b["iae_position"]
    table = format_comparison(report, other, labels=("gain 2", "gain 4"))
    lines = {line.split()[0]: line for line in table.splitlines()[1:]}
    assert "gain 2" in table.splitlines()[0] and "gain 4" in table.splitlines()[0]
    assert (
        f"{a['iae_position']:.4g}" in lines["iae_position"]
        and f"{b['iae_position']:.4g}" in lines["iae_position"]
    )
    same = format_comparison(report, report)
    assert "+0.0%" in same.splitlines()[1]


def test_a_truncated_session_reports_what_was_recovered(tracking_session: Path, tmp_path: Path) -> None:
    data = tracking_session.read_bytes()
    full = report_session(read_session(tracking_session))
    previous = 0
    for frac in (0.05, 0.3, 0.55, 0.8, 0.97):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        r = report_session(read_session(cut))
        assert r.truncated and "FILE CUT SHORT" in format_report(r)
        samples = r.tracking.samples if r.tracking else 0
        assert full.tracking is not None and previous <= samples <= full.tracking.samples
        previous = samples
        json.dumps(report_json(r), allow_nan=False)
    assert previous > 0
