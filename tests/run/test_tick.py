"""The deterministic tick, closed around the emulator's World on a simulated clock."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from orchard_hil.run.main import build_tick
from orchard_hil.run.supervisor import State
from orchard_hil.run.tick import TickInputs, path_errors
from orchard_hil.twin import closed_loop, load
from orchard_hil.twin.runner import CONFIGS
from protocols.messages import ControlAction


@pytest.fixture(scope="module")
def ci_run():
    host, emu = load("ci_short.toml")
    return closed_loop(host, emu, duration=40.0)


def true_distance_to_path(run, t_from: float) -> np.ndarray:
    path = run.trajectory.path_points(0.01)
    out = []
    for (t, x, y, _), o in zip(run.truth, run.outputs):
        if o.state in (State.TRACKING, State.DEGRADED) and t >= t_from:
            out.append(float(np.min(np.hypot(path[:, 0] - x, path[:, 1] - y))))
    return np.array(out)


def test_tracks_the_short_scenario_to_its_end(ci_run):
    sup = ci_run.tick.supervisor
    assert sup.state is State.STOPPED and "end of trajectory" in sup.reason
    states = [tr.state for tr in sup.transitions]
    assert states[:2] == [State.TRACKING, State.STOPPING]
    host, _ = load("ci_short.toml")
    t_track = sup.transitions[0].t
    d = true_distance_to_path(ci_run, t_track + host.check.transient)
    rms = float(np.sqrt(np.mean(d**2)))
    assert rms < host.check.max_cross_track_rms, f"true distance to path RMS {rms:.3f} m"
    t, x, y, _ = ci_run.truth[-1]
    end = ci_run.trajectory.sample(ci_run.trajectory.duration)
    assert math.hypot(x - end.x, y - end.y) < host.check.max_final_position_error


def test_enable_then_disable_sent(ci_run):
    controls = [o.control for o in ci_run.outputs if o.control is not None]
    assert controls[0] is ControlAction.ENABLE and controls[-1] is ControlAction.DISABLE
    assert ci_run.outputs[-1].v == 0.0 and ci_run.outputs[-1].w == 0.0


def test_same_inputs_same_commands_bit_for_bit(ci_run):
    """Feeding the logged inputs (through their JSON form) to a fresh tick reproduces every command."""
    host, _ = load("ci_short.toml")
    tick, _ = build_tick(host, CONFIGS)
    for inputs, logged in zip(ci_run.inputs, ci_run.outputs):
        again = tick.step(TickInputs.from_json(json.loads(json.dumps(inputs.to_json()))))
        assert (again.v, again.w) == (logged.v, logged.w)


def test_silent_telemetry_stops_the_robot_and_faults():
    host, emu = load("ci_short.toml")
    run = closed_loop(host, emu, duration=20.0, silence_after=6.0)
    sup = run.tick.supervisor
    assert sup.state is State.FAULT
    # late telemetry degrades first; the stop comes no later than the lost-link time, either for the
    # silence itself or because dead reckoning without gyro and wheels has grown the uncertainty
    states = [tr.state for tr in sup.transitions]
    assert states[1:] == [State.DEGRADED, State.STOPPING, State.FAULT]
    stop = next(tr for tr in sup.transitions if tr.state is State.STOPPING)
    assert 6.0 < stop.t <= 6.0 + host.supervisor.telemetry_stop_after + 0.02
    assert "telemetry silent" in stop.reason or "uncertainty" in stop.reason
    assert (run.outputs[-1].v, run.outputs[-1].w) == (0.0, 0.0)


def test_operator_stop_ramps_to_rest():
    host, emu = load("ci_short.toml")
    run = closed_loop(host, emu, duration=20.0, stop_at=5.0)
    sup = run.tick.supervisor
    assert sup.state is State.STOPPED and "operator stop" in sup.reason
    speeds = [abs(o.v) for o in run.outputs if o.state is State.STOPPING]
    assert speeds and all(b <= a + 1e-12 for a, b in zip(speeds, speeds[1:])), "monotonic ramp down"


def test_nan_from_a_sensor_is_dropped_not_acted_on():
    host, emu = load("ci_short.toml")
    run = closed_loop(host, emu, duration=8.0, corrupt_odometry_at=5.0)
    assert all(math.isfinite(o.v) and math.isfinite(o.w) for o in run.outputs)
    assert run.tick.supervisor.state in (State.TRACKING, State.DEGRADED)
    dropped = run.outputs[-1].estimate.dropped
    assert sum(dropped.values()) >= 1


def test_path_errors_signs():
    # reference heading north; robot 0.1 m east of it (right of the path) and 0.2 m ahead
    cross, along = path_errors(0.1, 0.2, math.pi / 2)
    assert cross == pytest.approx(-0.1) and along == pytest.approx(0.2)
