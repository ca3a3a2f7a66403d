"""Chassis physics against the kinematic model of docs/CONTROL_LAW.md Eq. (1), (2), (6), (12)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from emulator import physics
from emulator.config import ChassisConfig, DisturbanceConfig

DT = 0.001  # [s]
#: a drive without lag or limits in the way, for comparing against pure kinematics
IDEAL = ChassisConfig(motor_time_constant=1e-6, max_wheel_speed=100.0, max_wheel_accel=1e9)

finite = st.floats(-5.0, 5.0, allow_nan=False)


def run(
    config: ChassisConfig,
    v: float,
    w: float,
    duration: float,
    pose: tuple[float, float, float] = (0, 0, 0),
    d: float = 0.0,
    at_speed: bool = True,
) -> list[physics.ChassisState]:
    """States after each step when driving the wheel setpoints of (v, w) for ``duration`` [s],
    the wheels already at those speeds (``at_speed``) or starting from rest."""
    left, right = physics.wheel_speeds(v, w, config.track_width)
    state = physics.ChassisState(*pose, *((left, right) if at_speed else (0.0, 0.0)))
    states = []
    for _ in range(round(duration / DT)):
        state, _ = physics.step(state, left, right, d, DT, config)
        states.append(state)
    return states


def test_eq1_body_velocity_inverts_wheel_speeds() -> None:
    left, right = physics.wheel_speeds(0.8, 0.5, 0.6)
    assert (left, right) == pytest.approx((0.65, 0.95))
    assert physics.body_velocity(left, right, 0.6) == pytest.approx((0.8, 0.5))


@given(v=finite, w=finite, track=st.floats(0.2, 2.0))
def test_wheel_speeds_and_body_velocity_are_inverse(v: float, w: float, track: float) -> None:
    assert physics.body_velocity(*physics.wheel_speeds(v, w, track), track) == pytest.approx((v, w), abs=1e-9)


def test_straight_line_follows_heading() -> None:
    theta0 = 0.7
    states = run(IDEAL, 0.5, 0.0, 4.0, (1.0, 2.0, theta0))
    end = states[-1]
    assert end.theta == pytest.approx(theta0, abs=1e-12)
    assert end.x == pytest.approx(1.0 + 2.0 * math.cos(theta0), abs=1e-9)
    assert end.y == pytest.approx(2.0 + 2.0 * math.sin(theta0), abs=1e-9)


def test_circle_has_radius_v_over_w_about_a_fixed_centre() -> None:
    v, w = 0.6, 0.3  # [m/s], [rad/s] -> r = 2 m (Eq. 2)
    states = run(IDEAL, v, w, 2 * math.pi / w)  # one full turn
    r = v / w
    centres = np.array([(s.x - r * math.sin(s.theta), s.y + r * math.cos(s.theta)) for s in states])
    assert np.ptp(centres, axis=0) == pytest.approx([0.0, 0.0], abs=1e-9)
    radii = np.hypot(*(np.array([(s.x, s.y) for s in states]) - centres.mean(axis=0)).T)
    assert radii == pytest.approx(r, abs=1e-9)
    assert math.hypot(states[-1].x, states[-1].y) < v * DT  # back where it started (to a step)


def test_turning_in_place_keeps_position() -> None:
    states = run(IDEAL, 0.0, 1.0, 1.0)
    assert abs(states[-1].x) < 1e-12 and abs(states[-1].y) < 1e-12
    assert states[-1].theta == pytest.approx(1.0, abs=1e-9)


def test_motor_lag_step_response_is_first_order() -> None:
    tau = 0.1  # [s]
    config = dataclasses.replace(IDEAL, motor_time_constant=tau)
    states = run(config, 1.0, 0.0, 0.5, at_speed=False)
    for t in (0.05, 0.1, 0.2, 0.4):
        k = round(t / DT) - 1
        assert states[k].v_left == pytest.approx(1.0 - math.exp(-t / tau), abs=1e-9)
        assert states[k].v_right == states[k].v_left


def test_wheel_speed_limit_saturates() -> None:
    config = dataclasses.replace(IDEAL, max_wheel_speed=0.8, motor_time_constant=0.02)
    states = run(config, 2.0, 0.0, 0.5, at_speed=False)
    assert max(s.v_left for s in states) == pytest.approx(0.8)


def test_acceleration_limit_bounds_the_slope() -> None:
    config = dataclasses.replace(IDEAL, max_wheel_accel=2.0, motor_time_constant=0.01)
    states = run(config, 1.0, 0.0, 1.0, at_speed=False)
    speeds = np.array([s.v_left for s in states])
    assert np.diff(speeds).max() <= 2.0 * DT + 1e-12
    assert speeds[round(0.25 / DT) - 1] == pytest.approx(0.5, abs=1e-9)  # ramping at exactly the limit
    assert speeds[-1] == pytest.approx(1.0, abs=1e-6)


@given(speed=finite, setpoint=finite, dt=st.floats(1e-4, 0.05), tau=st.floats(0.01, 1.0))
def test_motor_response_never_overshoots(speed: float, setpoint: float, dt: float, tau: float) -> None:
    new = physics.motor_response(speed, setpoint, dt, tau, max_accel=3.0, max_speed=10.0)
    lo, hi = sorted((speed, setpoint))
    assert lo - 1e-12 <= new <= hi + 1e-12
    assert abs(new - speed) <= 3.0 * dt + 1e-12


@settings(max_examples=200)
@given(v=finite, w=finite, theta=st.floats(-math.pi, math.pi), dt=st.floats(1e-4, 0.5))
@example(v=1.0, w=-5.960464477539063e-08, theta=1.0, dt=0.34773580149079325)  # a nearly straight arc
def test_arc_integration_composes(v: float, w: float, theta: float, dt: float) -> None:
    """Eq. (6) integrated exactly: two half steps land where one full step does."""
    one = physics.integrate_pose(0.0, 0.0, theta, v, w, dt)
    half = physics.integrate_pose(0.0, 0.0, theta, v, w, dt / 2)
    two = physics.integrate_pose(*half, v, w, dt / 2)
    assert two[:2] == pytest.approx(one[:2], abs=1e-9)
    assert abs(physics.wrap_angle(two[2] - one[2])) < 1e-9
    assert -math.pi < one[2] <= math.pi


def test_slip_reduces_yaw_rate() -> None:
    config = dataclasses.replace(IDEAL, turn_slip=0.25)
    states = run(config, 0.0, 1.0, 1.0)
    assert states[-1].theta == pytest.approx(0.75, abs=1e-9)


def test_disturbance_enters_the_heading_only_in_its_window() -> None:
    d = DisturbanceConfig(amplitude=0.5, frequency=1.0, start=35.0, end=45.0)
    assert physics.disturbance(34.9, d) == 0.0 and physics.disturbance(45.1, d) == 0.0
    assert physics.disturbance(35.25, d) == pytest.approx(0.5)
    # theta' = w + d (Eq. 12): a constant d turns a robot that is told to go straight
    states = run(IDEAL, 0.5, 0.0, 1.0, d=0.2)
    assert states[-1].theta == pytest.approx(0.2, abs=1e-9)


@given(a=st.floats(-100.0, 100.0))
def test_wrap_angle_range(a: float) -> None:
    wrapped = physics.wrap_angle(a)
    assert -math.pi < wrapped <= math.pi
    assert math.isclose(math.cos(wrapped), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(wrapped), math.sin(a), abs_tol=1e-9)
