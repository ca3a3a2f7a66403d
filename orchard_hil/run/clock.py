"""The clock a live session runs on: the wall clock for ``orchard-hil run``, a simulated one offline.

:class:`orchard_hil.run.session.RunSession` asks its clock for the fixed-rate schedule, the time and
the scheduler policy. The live run uses :class:`WallClock` (``time.monotonic``, ``time.sleep``,
SCHED_FIFO); the closed-loop runner of ``orchard_hil.twin`` passes a clock whose ``sleep`` advances a
simulated chassis instead, so the same session code writes the same log on a simulated clock.
"""

from __future__ import annotations

import time
from typing import Protocol

from orchard_hil.run.rate import FixedRateSchedule, TickTiming, request_realtime


class Schedule(Protocol):
    """What the loop waits on once per tick."""

    def wait(self) -> TickTiming: ...


class LoopClock(Protocol):
    """Time, the tick schedule and the scheduler policy of one session."""

    def now(self) -> float:
        """[s] the session's monotonic clock."""
        ...

    def schedule(self, period: float, spin: float) -> Schedule:
        """The fixed-rate schedule of ``period`` [s] (``spin`` [s]: busy-wait before a deadline)."""
        ...

    def request_realtime(self, priority: int) -> tuple[bool, str]:
        """Ask for real-time scheduling; (granted, the one-line description logged on ``/events``)."""
        ...


class WallClock:
    """The live clock: ``time.monotonic``, ``time.sleep`` and SCHED_FIFO."""

    def now(self) -> float:
        return time.monotonic()

    def schedule(self, period: float, spin: float) -> Schedule:
        return FixedRateSchedule(period, time.monotonic, time.sleep, spin=spin)

    def request_realtime(self, priority: int) -> tuple[bool, str]:
        return request_realtime(priority)


__all__ = ["LoopClock", "Schedule", "WallClock"]
