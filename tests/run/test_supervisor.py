"""The safety supervisor's transitions, one scenario each (docs/CONTROL_LAW.md section 12)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from orchard_hil.run.supervisor import CommandMode, State, Supervisor, SupervisorConfig, SupervisorInputs
from protocols.configfile import ConfigError, from_dict

GOOD = SupervisorInputs(
    t=0.0,
    handshake_ok=True,
    chassis_enabled=True,
    chassis_fault="",
    telemetry_age=0.01,
    estimate_ready=True,
    sigma_xy=0.02,
    sigma_theta=0.01,
    gnss_stale=False,
    command_finite=True,
    trajectory_done=False,
    stop_requested=False,
    last_speed=1.0,
)


def tracking(cfg: SupervisorConfig | None = None) -> Supervisor:
    sup = Supervisor(cfg or SupervisorConfig())
    mode, tr = sup.step(GOOD)
    assert mode is CommandMode.TRACK and tr is not None and sup.state is State.TRACKING
    return sup


def at(t: float, **changes) -> SupervisorInputs:
    return dataclasses.replace(GOOD, t=t, **changes)


def test_starting_waits_for_everything_then_times_out():
    sup = Supervisor(SupervisorConfig(start_timeout=2.0))
    mode, _ = sup.step(at(1.0, estimate_ready=False))
    assert mode is CommandMode.HOLD and sup.state is State.STARTING
    _, tr = sup.step(at(2.5, estimate_ready=False, chassis_enabled=False))
    assert sup.state is State.FAULT and "ready estimate" in tr.reason and "chassis enabled" in tr.reason


def test_late_telemetry_degrades_then_recovers():
    sup = tracking()
    sup.step(at(1.0, telemetry_age=0.2))
    assert sup.state is State.DEGRADED and sup.speed_scale == 0.5
    sup.step(at(1.1, telemetry_age=0.01))
    assert sup.state is State.TRACKING and sup.speed_scale == 1.0


def test_silent_telemetry_stops_and_ends_in_fault():
    sup = tracking()
    mode, tr = sup.step(at(1.0, telemetry_age=0.6))
    assert tr is not None
    assert mode is CommandMode.RAMP and sup.state is State.STOPPING and "silent" in tr.reason
    sup.step(at(1.5, telemetry_age=1.1, last_speed=0.3))
    assert sup.state is State.STOPPING
    mode, _ = sup.step(at(2.0, telemetry_age=1.6, last_speed=0.0))
    assert sup.state is State.FAULT and mode is CommandMode.ZERO


def test_fault_needs_operator_resume():
    sup = tracking()
    sup.step(at(1.0, command_finite=False))
    assert sup.state is State.FAULT
    for k in range(100):  # no timer leaves FAULT
        sup.step(at(2.0 + k))
    assert sup.state is State.FAULT
    sup.resume(200.0)
    assert sup.state is State.STARTING
    sup.step(at(200.1))
    assert sup.state is State.TRACKING


@pytest.mark.parametrize(
    "change, reason",
    [
        ({"sigma_xy": 0.9}, "position uncertainty"),
        ({"sigma_theta": math.nan}, "heading uncertainty"),
        ({"estimate_ready": False}, "not ready"),
    ],
)
def test_uncertain_estimate_stops(change, reason):
    sup = tracking()
    grace = sup.config.uncertainty_grace
    _, tr = sup.step(at(1.0, **change))
    if reason != "not ready":  # an uncertain estimate must persist for the grace time
        assert tr is None and sup.state is State.TRACKING
        sup.step(at(1.0 + grace / 2, **change))
        assert sup.state is State.TRACKING
        _, tr = sup.step(at(1.0 + grace, **change))
    assert tr is not None
    assert sup.state is State.STOPPING and reason in tr.reason


def test_one_uncertain_tick_is_not_a_fault():
    sup = tracking()
    sup.step(at(1.0, sigma_theta=0.25))  # a stalled tick: dead reckoning grew the std
    sup.step(at(1.01))  # the delayed gyro and wheels brought it back
    sup.step(at(1.2, sigma_theta=0.25))
    assert sup.state is State.TRACKING


def test_gnss_loss_policy():
    sup = tracking()
    sup.step(at(1.0, gnss_stale=True))
    assert sup.state is State.DEGRADED
    sup = tracking(SupervisorConfig(on_gnss_loss="stop"))
    sup.step(at(1.0, gnss_stale=True))
    assert sup.state is State.STOPPING


def test_normal_end_and_operator_stop_end_in_stopped():
    for change in ({"trajectory_done": True}, {"stop_requested": True}):
        sup = tracking()
        sup.step(at(1.0, **change))
        assert sup.state is State.STOPPING
        sup.step(at(1.5, **change, last_speed=0.0))
        assert sup.state is State.STOPPED and sup.finished


def test_chassis_fault_is_immediate():
    sup = tracking()
    mode, tr = sup.step(at(1.0, chassis_fault="e-stop pressed"))
    assert tr is not None
    assert sup.state is State.FAULT and mode is CommandMode.ZERO and "e-stop" in tr.reason


def test_config_cross_check():
    with pytest.raises(ConfigError, match="telemetry_stop_after"):
        from_dict(
            SupervisorConfig, {"telemetry_degraded_after": 0.5, "telemetry_stop_after": 0.2}, "supervisor"
        )


def test_a_slow_round_trip_degrades_like_late_telemetry_and_recovers():
    sup = tracking(SupervisorConfig(max_round_trip=0.2))
    sup.step(at(1.0, round_trip=math.nan))  # not measured yet: no verdict
    assert sup.state is State.TRACKING
    _, tr = sup.step(at(2.0, round_trip=0.25))
    assert sup.state is State.DEGRADED and sup.speed_scale == 0.5
    assert tr is not None and tr.reason == "command round trip 250 ms above 200 ms"
    sup.step(at(3.0, round_trip=0.15))
    assert sup.state is State.TRACKING
