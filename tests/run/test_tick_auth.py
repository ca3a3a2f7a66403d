"""A chassis that latched AUTH (it dropped host frames that failed authentication) is surfaced on
the host: one logged event per latch, and the reason the start times out names it."""

from __future__ import annotations

import dataclasses

from orchard_hil.run.main import build_tick
from orchard_hil.run.supervisor import State
from orchard_hil.run.tick import AUTH_NOTE, StatusSample, TickInputs
from orchard_hil.twin import load
from orchard_hil.twin.runner import CONFIGS
from protocols.messages import ChassisMode, FaultBits


def _run(faults: list[int], start_timeout: float = 1.0):
    host, _ = load("ci_short.toml")
    host = dataclasses.replace(
        host, supervisor=dataclasses.replace(host.supervisor, start_timeout=start_timeout)
    )
    tick, _ = build_tick(host, CONFIGS)
    events, t = [], 0.0
    for bits in faults:
        t += 0.01
        status = StatusSample(t, int(ChassisMode.IDLE), bits, 24.0, 0)
        out = tick.step(TickInputs(t=t, dt=0.01, status=(status,)))
        events += [r.payload() for r in out.records if r.TOPIC.name == "/events"]
    return tick, events


def test_a_latched_auth_bit_is_one_event_and_names_itself_in_the_start_timeout():
    auth = int(FaultBits.AUTH | FaultBits.REBOOTED)
    tick, events = _run([auth] * 150)
    assert events == [{"level": "error", "text": AUTH_NOTE}]
    sup = tick.supervisor
    assert sup.state is State.FAULT
    assert sup.reason.startswith("start timed out after 1 s waiting for") and sup.reason.endswith(AUTH_NOTE)


def test_the_event_comes_again_after_the_bit_was_cleared_and_latched_anew():
    auth = int(FaultBits.AUTH)
    _, events = _run([auth] * 10 + [0] * 10 + [auth] * 10, start_timeout=5.0)
    assert len(events) == 2


def test_without_auth_no_event_and_the_plain_reason():
    tick, events = _run([int(FaultBits.REBOOTED)] * 150)
    assert events == [] and "AUTH" not in tick.supervisor.reason
