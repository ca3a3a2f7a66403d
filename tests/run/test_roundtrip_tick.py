"""Delay compensation in the tick, in the in-process closed loop (the real tick against the World).

The closed loop delivers a tick's commands ``command_delay`` ticks later, and the World can hold
commands and telemetry on the chassis side (``[emulator.chassis] command_latency``,
``telemetry_latency``): delays the tick sees only through the chassis' counter echo. The real-time
versions (ptys, slcan, the emulator's ``--latency``) are tests/run/test_roundtrip_e2e.py and
benchmarks/latency_study.py.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchard_hil.log.reader import read_session
from orchard_hil.log.topics import payload_problems
from orchard_hil.metrics import project_onto_path
from orchard_hil.run.main import build_tick
from orchard_hil.run.roundtrip import AGE_RESOLUTION
from orchard_hil.run.supervisor import State
from orchard_hil.run.tick import ECHO_ONLY_TEXT, TickInputs
from orchard_hil.twin import ClosedLoopRun, RunOptions, closed_loop, load
from protocols.messages import COMMAND_AGE_UNKNOWN

REPO = Path(__file__).resolve().parents[2]
LAG = {"controller.delay.actuator_time_constant": 0.08}  # the emulated chassis' motor lag [s]


def with_latency(emu, out: float, back: float):
    """``emu`` with its chassis holding host messages ``out`` and telemetry ``back`` [s]."""
    chassis = dataclasses.replace(emu.chassis, command_latency=out, telemetry_latency=back)
    return dataclasses.replace(emu, chassis=chassis)


def scores(run: ClosedLoopRun, transient: float = 4.0) -> tuple[float, float]:
    """(true cross-track RMS [m], heading error RMS [rad] as the check takes it) after the transient."""
    tracking = [k for k, o in enumerate(run.outputs) if o.state in (State.TRACKING, State.DEGRADED)]
    t0 = run.inputs[tracking[0]].t
    keep = [k for k in tracking if run.inputs[k].t >= t0 + transient]
    xy = np.array([(run.truth[k].x, run.truth[k].y) for k in keep])
    cross = project_onto_path(run.trajectory.path_points(0.05), xy)[1]
    tracked = [run.outputs[k].tracking for k in keep]
    he = [r.theta_e for r in tracked if r is not None]
    return float(np.sqrt(np.mean(cross**2))), float(np.sqrt(np.mean(np.square(he))))


def as_protocol_1_1(inputs: TickInputs) -> TickInputs:
    """``inputs`` as a chassis of protocol 1.1 would have given them: Status without command age."""
    status = tuple(dataclasses.replace(s, command_age=COMMAND_AGE_UNKNOWN) for s in inputs.status)
    return dataclasses.replace(inputs, status=status)


def test_delay_off_sends_the_same_commands_whatever_its_other_keys():
    host, emu = load("ci_short.toml")
    off, _ = load(
        "ci_short.toml",
        **{"controller.delay.mode": "off", "controller.delay.seconds": 0.2, **LAG},
    )
    a = closed_loop(host, emu, duration=6.0)
    b = closed_loop(off, emu, duration=6.0)
    assert a.commands == b.commands


@pytest.mark.parametrize("ticks", [1, 5, 20])
def test_the_round_trip_is_the_delay_out_within_half_a_tick(ticks):
    """The chassis gets a command ``ticks`` periods after it was sent and echoes it in its next Status:
    the Status arrives in (ticks, ticks + 1] periods after the command it echoes, and the sample, the
    middle of the bracket (Eq. D14), within half a period of the ``ticks`` periods: also beyond 16
    periods, where the 4-bit counter wraps (20 ticks), as the echo is anchored at ENABLE."""
    host, emu = load("ci_short.toml")
    run = closed_loop(host, emu, duration=6.0, command_delay=ticks)
    h = 1.0 / host.loop.rate_hz
    records = [r for o in run.outputs for r in o.round_trips]
    assert len(records) >= 40  # a Status every 0.1 s while enabled
    assert all(ticks * h - 1e-9 < r.t_status - r.t_sent <= (ticks + 1) * h + 1e-9 for r in records)
    # with the chassis' command age (Eq. D19) every sample is the delay within the age's rounding
    assert all(abs(r.round_trip - ticks * h) <= 0.5 * AGE_RESOLUTION + 1e-9 for r in records)
    stats = run.tick.round_trip.stats()
    assert (stats.unmatched, stats.rejected, stats.echo_only) == (0, 0, 0)
    assert abs(stats.median - ticks * h) <= 0.5 * AGE_RESOLUTION + 1e-9
    if ticks != 20:
        return
    # the same inputs as a 1.1 chassis sends them (no age): the echo alone, within half a period
    # (Eq. D14), said once in the log (once, on the case that wraps the counter: a re-run costs)
    tick, _ = build_tick(host)
    outputs = [tick.step(as_protocol_1_1(i)) for i in run.inputs]
    echo = [r for o in outputs for r in o.round_trips]
    assert len(echo) == len(records)
    assert all(abs(r.round_trip - ticks * h) <= 0.5 * h + 1e-9 for r in echo)
    assert tick.round_trip.stats().echo_only == len(echo)
    warned = [e for o in outputs for e in o.events if e.text == ECHO_ONLY_TEXT]
    assert len(warned) == 1 and not any(e.text == ECHO_ONLY_TEXT for o in run.outputs for e in o.events)
    assert tick.delay_summary()["round trips from the echo alone"] == len(echo)


def test_the_round_trip_is_both_ways_and_the_loops_tick_out():
    """50 ms each way on the chassis side, and the loop's own tick on the way out (the closed loop
    delivers a tick's command at the next tick): 110 ms, measured within half a tick."""
    host, emu = load("ci_short.toml")
    run = closed_loop(host, with_latency(emu, 0.05, 0.05), duration=6.0)
    stats = run.tick.round_trip.stats()
    h = 1.0 / host.loop.rate_hz
    assert stats.samples >= 40 and stats.unmatched == 0 and stats.rejected == 0
    assert abs(stats.median - (0.1 + h)) <= 0.5 * AGE_RESOLUTION + 1e-9


def test_compensation_keeps_tracking_with_50_ms_each_way():
    """50 ms each way on the 80 ms lag chassis: the law as written swings; predicted over the
    measured round trip with the lag lead, GNSS on the telemetry's time base, it keeps the heading
    RMS under 0.1 rad and the true cross-track RMS under twice the figure without the delay."""
    host, emu = load("ci_short.toml")
    comp, _ = load("ci_short.toml", **{"controller.delay.mode": "measured", **LAG})
    slow = with_latency(emu, 0.05, 0.05)
    base_xte, _ = scores(closed_loop(host, emu, duration=26.0))
    off_xte, off_he = scores(closed_loop(host, slow, duration=26.0))
    on = closed_loop(comp, slow, duration=26.0)
    on_xte, on_he = scores(on)
    assert on.final_state is State.STOPPED
    assert off_he > 0.2  # the failure the compensation is for
    assert on_he < 0.1 and on_xte < 2 * base_xte, (on_he, on_xte, base_xte)
    assert math.isclose(on.tick.horizon(), on.tick.round_trip.stats().median)


def test_a_round_trip_above_the_bound_degrades_the_loop():
    host, emu = load("ci_short.toml", **{"supervisor.max_round_trip": 0.15})
    run = closed_loop(host, emu, duration=8.0, command_delay=20)
    reasons = [tr.reason for tr in run.tick.supervisor.transitions if tr.state is State.DEGRADED]
    assert reasons and reasons[0].startswith("command round trip 2")
    assert "above 150 ms" in reasons[0]


def test_rerun_of_a_compensated_session_is_bit_exact(tmp_path):
    """The tick assigns the counters and keeps the sent commands itself: a re-run of the logged
    inputs measures the same round trips and predicts the same poses, so the commands are identical.
    4 s: tracking from 0.4 s, the pose predicted over the measured round trip (not the 0.1 s start
    value: the horizon below) for most of it, ~35 samples, the 20-sample window full."""
    host, emu = load("ci_short.toml", **{"controller.delay.mode": "measured", **LAG})
    path = tmp_path / "delay.mcap"
    closed_loop(host, emu, RunOptions(duration=4.0, command_delay=5, log_path=path))
    session = read_session(path)
    rt = list(session.iter_messages("/link/round_trip"))
    delay = list(session.iter_messages("/control/delay"))
    assert rt and delay
    assert not payload_problems("/link/round_trip", rt[-1].payload)
    assert not payload_problems("/control/delay", delay[-1].payload)
    assert delay[-1].payload["horizon"] == pytest.approx(0.06, abs=0.0101)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "orchard_hil",
            "replay",
            str(path),
            "--rerun",
            "--out",
            str(tmp_path / "re.mcap"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert json.loads(out.stdout)["identical"] is True
