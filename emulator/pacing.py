"""A fixed-rate tick with absolute deadlines that never bursts after a stall.

Deadline k is ``start + k / rate``: sleeping to it does not accumulate drift. When a wake-up comes
more than a period late (the machine stalled), the missed deadlines are skipped, not run back to
back: the next deadline is the first one still in the future, and the skipped ticks are counted.
The clock and the sleep are passed in, so the pacing is tested on a simulated clock.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PacerStats:
    """ticks run, deadlines skipped after stalls, stalls seen, the worst wake-up lateness [s]."""

    ticks: int
    skipped: int
    stalls: int
    max_late: float


class Pacer:
    """``wait()`` sleeps until the next deadline and returns the time it woke [s]."""

    def __init__(
        self,
        rate: float,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.period = 1.0 / rate  # [s]
        self._clock = clock
        self._sleep = sleep
        self.start = clock()
        self._k = 0
        self._ticks = self._skipped = self._stalls = 0
        self._max_late = 0.0

    def wait(self) -> float:
        """Sleep to the next deadline; after a stall, realign to the next future deadline."""
        self._k += 1
        deadline = self.start + self._k * self.period
        now = self._clock()
        if deadline > now:
            self._sleep(deadline - now)
            now = self._clock()
        late = now - deadline
        self._max_late = max(self._max_late, late)
        if late > self.period:
            missed = math.floor(late / self.period)
            self._k += missed
            self._skipped += missed
            self._stalls += 1
        self._ticks += 1
        return now

    @property
    def stats(self) -> PacerStats:
        return PacerStats(self._ticks, self._skipped, self._stalls, self._max_late)


def realtime_threads(priority: int) -> str:
    """Every thread of this process at SCHED_FIFO ``priority`` (with SCHED_RESET_ON_FORK); a
    one-line account of what was granted. Never raises; ``priority`` 0 asks for nothing."""
    if priority <= 0:
        return "SCHED_OTHER"
    policy = getattr(os, "SCHED_FIFO", None)
    if policy is None or not hasattr(os, "sched_setscheduler"):
        return "SCHED_OTHER (SCHED_FIFO not available on this platform)"
    flags = policy | getattr(os, "SCHED_RESET_ON_FORK", 0)
    done, refused = [], []
    for thread in threading.enumerate():
        if not thread.native_id:
            continue
        try:
            os.sched_setscheduler(thread.native_id, flags, os.sched_param(priority))
            done.append(thread.name)
        except OSError as err:
            refused.append(f"{thread.name}: {err.strerror}")
    if refused:
        return f"SCHED_FIFO {priority} refused for {'; '.join(refused)}"
    return f"SCHED_FIFO {priority}: {', '.join(done)}"
