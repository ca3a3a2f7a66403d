"""A fixed-rate loop with absolute deadlines: no drift, no bursts after a stall.

Tick k is due at ``t0 + k * period``. The loop sleeps until shortly before the deadline and spins for
the last fraction of a millisecond (``spin``), because ``time.sleep`` on a loaded Linux box wakes late
by a scheduler quantum. A tick whose deadline has already passed by a whole period or more is *skipped*
(counted, never run twice to catch up): running a burst of ticks back to back after a stall would send
the chassis a burst of commands computed from the same stale measurements.

The clock is injected (``now``, ``sleep``), so the schedule is tested on a simulated clock; the live
loop passes ``time.monotonic`` and ``time.sleep``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class TickTiming:
    """Timing of one executed tick, all in seconds."""

    index: int  # k: the deadline index this tick ran for
    deadline: float  # [s] t0 + k * period
    woke: float  # [s] when the loop woke for it
    dt: float  # [s] actual time since the previous executed tick (period for the first)
    wake_error: float  # [s] woke - deadline (>= 0 in practice)
    skipped: int  # deadlines skipped just before this tick (a stall)


@dataclass
class LoopStats:
    """Running statistics of a fixed-rate loop (kept as sums so they cost O(1) per tick)."""

    ticks: int = 0
    skipped: int = 0
    overruns: int = 0  # ticks whose compute time exceeded the period
    wake_errors: list[float] = field(default_factory=list)  # [s], one per tick, for p50/p99
    compute_times: list[float] = field(default_factory=list)  # [s]
    period_errors: list[float] = field(default_factory=list)  # [s] dt - period per tick

    def record(self, timing: TickTiming, compute: float, period: float) -> None:
        self.ticks += 1
        self.skipped += timing.skipped
        if compute > period:
            self.overruns += 1
        self.wake_errors.append(timing.wake_error)
        self.compute_times.append(compute)
        if timing.index > 0:
            self.period_errors.append(timing.dt - period)

    def summary(self) -> dict[str, float]:
        """Mean period error, p50/p99 wake error and compute time [s], counts."""
        return {
            "ticks": self.ticks,
            "skipped": self.skipped,
            "overruns": self.overruns,
            "mean_period_error": _mean(self.period_errors),
            "wake_error_p50": percentile(self.wake_errors, 50),
            "wake_error_p99": percentile(self.wake_errors, 99),
            "compute_p50": percentile(self.compute_times, 50),
            "compute_p99": percentile(self.compute_times, 99),
        }


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs) if xs else math.nan


def percentile(xs: Sequence[float], q: float) -> float:
    """The q-th percentile (nearest-rank on sorted data); NaN for no data."""
    if not xs:
        return math.nan
    ordered = sorted(xs)
    rank = min(len(ordered) - 1, max(0, math.ceil(q / 100.0 * len(ordered)) - 1))
    return ordered[rank]


class FixedRateSchedule:
    """Absolute-deadline schedule: ``wait()`` returns the timing of the next tick to run.

    Parameters: ``period`` [s]; ``now``/``sleep`` the clock; ``spin`` [s] the time before a deadline
    after which the loop busy-waits instead of sleeping; ``start`` [s] the time of tick 0 (default:
    the first call to ``wait``); ``idle``: called with the deadline before the sleep, to do work
    ahead of the tick (it returns early enough; the sleep and the spin take the rest).
    """

    def __init__(
        self,
        period: float,
        now: Callable[[], float],
        sleep: Callable[[float], None],
        spin: float = 0.0005,
        start: float | None = None,
        idle: Callable[[float], None] | None = None,
    ) -> None:
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"period must be > 0, got {period}")
        self.period = period
        self._now = now
        self._sleep = sleep
        self._spin = spin
        self._idle = idle
        self._t0 = start
        self._k = 0
        self._last_woke: float | None = None

    @property
    def next_deadline(self) -> float:
        if self._t0 is None:
            return math.nan
        return self._t0 + self._k * self.period

    def wait(self) -> TickTiming:
        """Block until the next deadline (skipping any already missed by a whole period)."""
        if self._t0 is None:
            self._t0 = self._now()
        deadline = self._t0 + self._k * self.period
        if self._idle is not None:
            self._idle(deadline)
        now = self._now()
        remaining = deadline - now
        if remaining > self._spin:
            self._sleep(remaining - self._spin)
        now = self._now()
        while now < deadline:
            now = self._now()
        skipped = 0
        late = now - deadline
        if late >= self.period:
            # A stall: the deadlines between are gone. Run once for the latest one that has passed.
            skipped = int(late // self.period)
            self._k += skipped
            deadline = self._t0 + self._k * self.period
        dt = self.period if self._last_woke is None else now - self._last_woke
        timing = TickTiming(
            index=self._k, deadline=deadline, woke=now, dt=dt, wake_error=now - deadline, skipped=skipped
        )
        self._last_woke = now
        self._k += 1
        return timing


def request_realtime(priority: int, tid: int = 0) -> tuple[bool, str]:
    """Ask for SCHED_FIFO (with SCHED_RESET_ON_FORK, so children do not inherit it) for the calling
    thread, or for the thread ``tid`` of this process (Linux schedules threads by their native id).
    Returns whether it was granted and a one-line description for the session log; never raises."""
    if priority <= 0:
        return False, "SCHED_OTHER (real-time scheduling disabled in config)"
    policy = getattr(os, "SCHED_FIFO", None)
    if policy is None or not hasattr(os, "sched_setscheduler"):
        return False, "SCHED_OTHER (SCHED_FIFO not available on this platform)"
    flags = policy | getattr(os, "SCHED_RESET_ON_FORK", 0)
    try:
        os.sched_setscheduler(tid, flags, os.sched_param(priority))
    except PermissionError:
        return False, "SCHED_OTHER (SCHED_FIFO not permitted: run as root or grant CAP_SYS_NICE / rtprio)"
    except OSError as err:
        return False, f"SCHED_OTHER (SCHED_FIFO refused: {err.strerror})"
    return True, f"SCHED_FIFO priority {priority} (reset on fork)"
