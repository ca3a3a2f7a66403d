"""``[emulator.server] realtime_priority``: the emulator's threads at SCHED_FIFO when permitted."""

from __future__ import annotations

import os
import threading

import pytest

from emulator.pacing import realtime_threads


def test_priority_0_asks_for_nothing() -> None:
    assert realtime_threads(0) == "SCHED_OTHER"


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no sched_setscheduler on this platform")
def test_every_thread_is_set_or_the_refusal_is_said_never_raised() -> None:
    """A helper thread beside the test's own; afterwards every thread of the test process is set
    back to SCHED_OTHER (SCHED_RESET_ON_FORK only spares its children)."""
    stop = threading.Event()
    helper = threading.Thread(target=stop.wait, name="helper")
    helper.start()
    try:
        text = realtime_threads(5)
        policies = {t.name: os.sched_getscheduler(t.native_id or 0) & 0xFF for t in (helper,)}
    finally:
        stop.set()
        helper.join()
        for t in threading.enumerate():  # back to the default for the rest of the session
            if t.native_id:
                os.sched_setscheduler(t.native_id, os.SCHED_OTHER, os.sched_param(0))
    if text.startswith("SCHED_FIFO 5:"):
        assert "helper" in text and policies["helper"] == os.SCHED_FIFO
    else:
        assert text.startswith("SCHED_FIFO 5 refused for") and "helper" in text
