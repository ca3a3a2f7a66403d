"""Skid-steer chassis physics: pure functions of numbers, no clock, no I/O.

The body moves by CONTROLLER.md Eq. (1) (wheel speeds -> v, w) and Eq. (6) (unicycle kinematics in
ENU), with the heading disturbance of Eq. (12) added to the yaw rate. Each side's wheel speed follows
its setpoint through a first-order motor lag, limited in speed and acceleration; an optional slip
factor takes a fraction of the kinematic yaw rate away, as a skid-steer base does on grass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from emulator.config import ChassisConfig, DisturbanceConfig


def wrap_angle(a: float) -> float:
    """``a`` [rad] wrapped to (-pi, pi]."""
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


def body_velocity(v_left: float, v_right: float, track_width: float) -> tuple[float, float]:
    """Eq. (1): v = (v_r + v_l) / 2 [m/s], w = (v_r - v_l) / L [rad/s]."""
    return 0.5 * (v_right + v_left), (v_right - v_left) / track_width


def wheel_speeds(v: float, w: float, track_width: float) -> tuple[float, float]:
    """The inverse of Eq. (1): (v_left, v_right) [m/s] = (v - w L / 2, v + w L / 2)."""
    half = 0.5 * w * track_width
    return v - half, v + half


def motor_response(
    speed: float, setpoint: float, dt: float, time_constant: float, max_accel: float, max_speed: float
) -> float:
    """One side's wheel speed [m/s] after ``dt`` [s] following ``setpoint`` [m/s].

    First-order lag discretised exactly over the step (speed' = (target - speed) / tau, so the
    step moves a fraction 1 - exp(-dt / tau) of the way), the change limited to max_accel * dt,
    the target to +-max_speed. Never overshoots the target.
    """
    target = min(max(setpoint, -max_speed), max_speed)
    change = (target - speed) * -math.expm1(-dt / time_constant)
    limit = max_accel * dt
    change = min(max(change, -limit), limit)
    return speed + change


def integrate_pose(
    x: float, y: float, theta: float, v: float, w: float, dt: float
) -> tuple[float, float, float]:
    """Eq. (6) integrated exactly over ``dt`` [s] for constant v [m/s] and yaw rate w [rad/s].

    The robot follows an arc of radius v / w (Eq. 2): it moves along the chord of length
    v dt sinc(w dt / 2) in the direction of the mid-step heading, which is exact for any w and
    well conditioned as w -> 0 (the straight line). Returns (x [m], y [m], theta [rad] wrapped
    to (-pi, pi]).
    """
    half = 0.5 * w * dt  # [rad]
    sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-4 else math.sin(half) / half
    chord = v * dt * sinc  # [m]
    mid = theta + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), wrap_angle(theta + 2.0 * half)


def disturbance(t: float, config: DisturbanceConfig) -> float:
    """Eq. (12): d(t) [rad/s] = M sin(2 pi f t) inside [start, end], else 0."""
    if config.amplitude == 0.0 or not config.start <= t <= config.end:
        return 0.0
    return config.amplitude * math.sin(2.0 * math.pi * config.frequency * t)


@dataclass(frozen=True, slots=True)
class ChassisState:
    """The true state of the base: pose in ENU [m, m, rad] and wheel surface speeds [m/s]."""

    x: float
    y: float
    theta: float
    v_left: float = 0.0
    v_right: float = 0.0


@dataclass(frozen=True, slots=True)
class Motion:
    """What one physics step did: mean body speed v [m/s], true yaw rate w [rad/s] (slip and d
    included), forward acceleration [m/s^2] and the wheel travel of each side [m]."""

    v: float
    w: float
    accel: float
    left_travel: float
    right_travel: float


def step(
    state: ChassisState,
    setpoint_left: float,
    setpoint_right: float,
    d: float,
    dt: float,
    config: ChassisConfig,
) -> tuple[ChassisState, Motion]:
    """Advance the base by ``dt`` [s] with wheel setpoints [m/s] and heading disturbance d [rad/s].

    The wheels follow :func:`motor_response`; the pose integrates the mean of the wheel speeds
    before and after the step through Eq. (1) and (6), the yaw rate being (1 - slip) w + d.
    """
    lag, amax, vmax = config.motor_time_constant, config.max_wheel_accel, config.max_wheel_speed
    v_left = motor_response(state.v_left, setpoint_left, dt, lag, amax, vmax)
    v_right = motor_response(state.v_right, setpoint_right, dt, lag, amax, vmax)
    mean_left = 0.5 * (state.v_left + v_left)
    mean_right = 0.5 * (state.v_right + v_right)
    v, w_kinematic = body_velocity(mean_left, mean_right, config.track_width)
    w = (1.0 - config.turn_slip) * w_kinematic + d
    x, y, theta = integrate_pose(state.x, state.y, state.theta, v, w, dt)
    v_before = 0.5 * (state.v_left + state.v_right)
    v_after = 0.5 * (v_left + v_right)
    motion = Motion(
        v=v,
        w=w,
        accel=(v_after - v_before) / dt if dt > 0 else 0.0,
        left_travel=mean_left * dt,
        right_travel=mean_right * dt,
    )
    return ChassisState(x, y, theta, v_left, v_right), motion
