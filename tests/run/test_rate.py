"""The fixed-rate schedule on a simulated clock: absolute deadlines, no drift, stalls skipped."""

from __future__ import annotations

import pytest

from orchard_hil.run.rate import FixedRateSchedule, LoopStats, percentile, request_realtime


class SimClock:
    """A simulated clock: sleep advances time by the request plus an oversleep; reads cost ``tick``."""

    def __init__(self, oversleep: float = 0.0, tick: float = 1e-6) -> None:
        self.t = 100.0
        self.oversleep = oversleep
        self.tick = tick
        self.stalls: dict[int, float] = {}
        self.sleeps = 0

    def now(self) -> float:
        self.t += self.tick
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps += 1
        self.t += s + self.oversleep + self.stalls.pop(self.sleeps, 0.0)


def test_deadlines_do_not_drift_despite_oversleep():
    clock = SimClock(oversleep=0.0003)  # wakes 0.3 ms late each sleep: spin absorbs it
    sched = FixedRateSchedule(0.01, clock.now, clock.sleep, spin=0.0005)
    timings = [sched.wait() for _ in range(1000)]
    first, last = timings[0], timings[-1]
    assert last.deadline - first.deadline == pytest.approx(999 * 0.01, abs=1e-9)
    assert max(t.wake_error for t in timings) < 1e-4
    assert sum(t.skipped for t in timings) == 0
    assert [t.index for t in timings] == list(range(1000))


def test_a_stall_skips_deadlines_instead_of_bursting():
    clock = SimClock()
    clock.stalls[10] = 0.055  # the 10th sleep stalls 55 ms: five and a half periods
    sched = FixedRateSchedule(0.01, clock.now, clock.sleep)
    timings = [sched.wait() for _ in range(20)]
    after = timings[10]
    assert after.skipped == 5
    # the tick after the stall runs for the latest passed deadline, then the schedule resumes on the grid
    assert after.wake_error < 0.01
    gaps = [b.woke - a.woke for a, b in zip(timings, timings[1:])]
    assert min(gaps) > 0.005, "no two ticks back to back (no burst)"
    assert timings[-1].deadline == pytest.approx(timings[0].deadline + (19 + 5) * 0.01, abs=1e-9)
    assert after.dt == pytest.approx(0.065, abs=1e-3)  # the controller is told the real dt


def test_stats_and_percentiles():
    stats = LoopStats()
    clock = SimClock()
    sched = FixedRateSchedule(0.01, clock.now, clock.sleep)
    for k in range(50):
        stats.record(sched.wait(), compute=0.02 if k == 3 else 0.001, period=0.01)
    summary = stats.summary()
    assert summary["ticks"] == 50 and summary["overruns"] == 1 and summary["skipped"] == 0
    assert percentile([1, 2, 3, 4], 50) == 2 and percentile([1, 2, 3, 4], 99) == 4


def test_bad_period_rejected():
    with pytest.raises(ValueError):
        FixedRateSchedule(0.0, lambda: 0.0, lambda s: None)


def test_a_refused_realtime_request_says_it_was_not_granted():
    # beyond SCHED_FIFO's priorities (1-99) the kernel refuses with EINVAL whoever asks: the text
    # names SCHED_FIFO without a "not", which a string test once took for granted
    granted, text = request_realtime(100)
    assert not granted and "SCHED_FIFO refused" in text, text
    granted, text = request_realtime(0)
    assert not granted and text.startswith("SCHED_OTHER"), text
