"""Skid-steer chassis physics: pure functions of numbers, no clock, no I/O.

The body moves by docs/CONTROL_LAW.md Eq. (1) (wheel speeds -> v, w) and Eq. (6) (unicycle kinematics in
ENU), with the heading disturbance of Eq. (12) added to the yaw rate, generalised to the
instantaneous-centre-of-rotation (ICR) kinematics of a skidding base (Mandow et al. 2007; Martinez
et al. 2005): docs/CHASSIS_MODEL.md Eq. (C1) the yaw rate sees an effective track width chi L,
Eq. (C2) the ICR offset and Eq. (C3) the turn skid give the body a lateral velocity, Eq. (C4) the
pose integrates the body velocity exactly. Each side's wheel speed follows its setpoint through a
deadband and a gain (Eq. (C5)), a first-order motor lag limited in speed and acceleration; the pure
delays (dead time, latencies) are :class:`DeadTime` lines the World steps. With the defaults every
extra term is exactly zero or one, so the arithmetic is today's unicycle bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from emulator.config import ChassisConfig, DisturbanceConfig, Drive

#: standard gravity [m/s^2]
GRAVITY = 9.80665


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


def icr_body_velocity(
    v_left: float, v_right: float, config: ChassisConfig, d: float = 0.0
) -> tuple[float, float, float]:
    """Body velocity of the skid-steer base from its wheel surface speeds [m/s], Eq. (C1)-(C3).

    v_x = (v_r + v_l) / 2 [m/s]; w = (1 - turn_slip) (v_r - v_l) / (chi L) + d [rad/s];
    v_y = -x_ICR w - lateral_slip v_x w [m/s] (+left). With chi = 1 and no skid this is Eq. (1).
    Returns (v_x, v_y, w).
    """
    v = 0.5 * (v_right + v_left)
    w = (1.0 - config.turn_slip) * ((v_right - v_left) / (config.track_width_factor * config.track_width)) + d
    lateral = -config.icr_offset * w - config.lateral_slip * v * w
    return v, lateral, w


def drive_target(setpoint: float, drive: Drive) -> float:
    """Eq. (C5): what a side's speed loop is asked for [m/s]: 0 inside the deadband
    (|setpoint| < deadband: static friction holds the wheel), else gain * setpoint."""
    if abs(setpoint) < drive.deadband:
        return 0.0
    return drive.gain * setpoint


class DeadTime:
    """A pure delay of ``delay`` [s] on a piecewise-constant signal: :meth:`push` the value that holds
    from ``t`` on, :meth:`value_at` reads the value that held at ``t - delay`` (``initial`` before
    the first push). Exact for any step sizes: values are held, never interpolated."""

    def __init__(self, delay: float, initial: float = 0.0) -> None:
        self.delay = delay
        self._held = initial
        self._queue: deque[tuple[float, float]] = deque()

    def push(self, t: float, value: float) -> None:
        """``value`` holds from ``t`` [s] on (times must not decrease)."""
        self._queue.append((t, value))

    def value_at(self, t: float) -> float:
        """The value that held at ``t - delay`` [s] (1 ns tolerance against summed steps)."""
        edge = t - self.delay + 1e-9
        queue = self._queue
        while queue and queue[0][0] <= edge:
            self._held = queue.popleft()[1]
        return self._held


def roughness_step(value: float, rms: float, bandwidth: float, dt: float, noise: float) -> float:
    """One exact step of first-order low-pass white noise (Ornstein-Uhlenbeck), Eq. (C7):
    x' = a x + sqrt(1 - a^2) rms n, a = exp(-2 pi f_c dt); stationary std ``rms``, corner
    frequency ``bandwidth`` f_c [Hz], ``noise`` n a standard normal draw."""
    a = math.exp(-2.0 * math.pi * bandwidth * dt)
    return a * value + math.sqrt(1.0 - a * a) * rms * noise


def grade_along(theta: float, grade: float, azimuth: float) -> float:
    """The uphill grade [-] along the heading ``theta`` [rad] on ground of slope ``grade`` towards
    ``azimuth`` [rad], Eq. (C6)."""
    if grade == 0.0:
        return 0.0
    return grade * math.cos(theta - azimuth)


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
    x: float, y: float, theta: float, v: float, w: float, dt: float, lateral: float = 0.0
) -> tuple[float, float, float]:
    """Eq. (6) / (C4) integrated exactly over ``dt`` [s] for constant body velocity: forward v
    [m/s], ``lateral`` v_y [m/s, +left] and yaw rate w [rad/s].

    The robot follows an arc (radius v / w for v_y = 0, Eq. 2): it moves by the body velocity
    rotated to the mid-step heading times dt sinc(w dt / 2), which is exact for any w and well
    conditioned as w -> 0 (the straight line). Returns (x [m], y [m], theta [rad] wrapped to
    (-pi, pi]).
    """
    half = 0.5 * w * dt  # [rad]
    sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-4 else math.sin(half) / half
    chord = v * dt * sinc  # [m]
    mid = theta + half
    if lateral == 0.0:
        return x + chord * math.cos(mid), y + chord * math.sin(mid), wrap_angle(theta + 2.0 * half)
    side = lateral * dt * sinc  # [m]
    c, s = math.cos(mid), math.sin(mid)
    return x + chord * c - side * s, y + chord * s + side * c, wrap_angle(theta + 2.0 * half)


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
    """What one physics step did: forward speed over ground v [m/s], true yaw rate w [rad/s] (slip
    and d included), forward acceleration of the wheels [m/s^2], the wheel travel of each side [m]
    and the body's lateral velocity [m/s, +left]."""

    v: float
    w: float
    accel: float
    left_travel: float
    right_travel: float
    lateral: float = 0.0


def step(
    state: ChassisState,
    setpoint_left: float,
    setpoint_right: float,
    d: float,
    dt: float,
    config: ChassisConfig,
    *,
    drives: tuple[Drive, Drive] | None = None,
    speed_disturbance: float = 0.0,
    speed_loss: float = 0.0,
) -> tuple[ChassisState, Motion]:
    """Advance the base by ``dt`` [s] with wheel setpoints [m/s] and yaw disturbance d [rad/s].

    The setpoints pass :func:`drive_target` and :func:`motor_response` of each side's ``drives``
    (resolved from ``config`` when not given); the pose integrates the mean of the wheel speeds
    before and after the step through Eq. (C1)-(C4). ``speed_loss`` [-] takes that fraction of
    the forward speed over ground away (the grade, Eq. (C6)) and ``speed_disturbance`` [m/s] adds
    to it (roughness, Eq. (C7)); the encoders see neither.
    """
    left, right = drives or (config.drive("left"), config.drive("right"))
    v_left = motor_response(
        state.v_left,
        drive_target(setpoint_left, left),
        dt,
        left.time_constant,
        left.max_accel,
        left.max_speed,
    )
    v_right = motor_response(
        state.v_right,
        drive_target(setpoint_right, right),
        dt,
        right.time_constant,
        right.max_accel,
        right.max_speed,
    )
    mean_left = 0.5 * (state.v_left + v_left)
    mean_right = 0.5 * (state.v_right + v_right)
    v, lateral, w = icr_body_velocity(mean_left, mean_right, config, d)
    if speed_loss != 0.0:
        v = v * (1.0 - speed_loss)
    if speed_disturbance != 0.0:
        v = v + speed_disturbance
    x, y, theta = integrate_pose(state.x, state.y, state.theta, v, w, dt, lateral)
    v_before = 0.5 * (state.v_left + state.v_right)
    v_after = 0.5 * (v_left + v_right)
    motion = Motion(
        v=v,
        w=w,
        accel=(v_after - v_before) / dt if dt > 0 else 0.0,
        left_travel=mean_left * dt,
        right_travel=mean_right * dt,
        lateral=lateral,
    )
    return ChassisState(x, y, theta, v_left, v_right), motion
