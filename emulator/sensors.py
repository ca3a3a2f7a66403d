"""The chassis sensors: quantised wheel encoders and an IMU with gyro scale, bias and white noise.

Seeded: every random draw comes from the numpy Generator passed in.
"""

from __future__ import annotations

import math

import numpy as np

from emulator.config import EncoderConfig, ImuConfig
from protocols.messages import Imu, WheelOdometry


class Encoders:
    """Two quadrature encoders. Travel accumulates exactly; a reading counts whole encoder edges,
    so the measured speed over an odometry period is quantised to 1 / (counts_per_metre * period)."""

    def __init__(self, config: EncoderConfig) -> None:
        self._per_metre = config.counts_per_metre  # [1/m]
        self._travel = [0.0, 0.0]  # [m] left, right since start
        self._last_counts = [0, 0]
        self._last_t: float | None = None

    def advance(self, left_travel: float, right_travel: float) -> None:
        """Add the wheel travel [m] of one physics step."""
        self._travel[0] += left_travel
        self._travel[1] += right_travel

    def counts(self) -> tuple[int, int]:
        """The encoder counters now (left, right) [-]."""
        return (math.floor(self._travel[0] * self._per_metre), math.floor(self._travel[1] * self._per_metre))

    def read(self, t: float) -> WheelOdometry:
        """Wheel speeds [m/s] measured from the counts since the previous reading at ``t`` [s]."""
        counts = self.counts()
        if self._last_t is None or t <= self._last_t:
            speeds: tuple[float, ...] = (0.0, 0.0)
        else:
            period = t - self._last_t
            speeds = tuple((c - c0) / self._per_metre / period for c, c0 in zip(counts, self._last_counts))
        self._last_counts = list(counts)
        self._last_t = t
        return WheelOdometry(v_left=speeds[0], v_right=speeds[1])

    def restart(self, t: float) -> None:
        """Counters re-read after a reboot: the next reading measures from ``t``."""
        self._last_counts = list(self.counts())
        self._last_t = t


class ImuModel:
    """Yaw rate = scale * true rate + bias + white noise; accel_x = forward acceleration, accel_y =
    v w (the centripetal acceleration, +left), each with white noise. ``vibration`` adds the extra
    noise of a rough ride (docs/CHASSIS_MODEL.md Eq. (C8)), drawn by the caller from its own stream."""

    def __init__(self, config: ImuConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng

    def read(
        self,
        yaw_rate: float,
        v: float,
        accel: float,
        vibration: tuple[float, float, float] | None = None,
    ) -> Imu:
        """An IMU sample for the true yaw rate [rad/s], speed [m/s] and forward acceleration [m/s^2];
        ``vibration``: extra (gyro [rad/s], accel_x, accel_y [m/s^2]) noise added to the sample."""
        c = self.config
        n_gyro, n_ax, n_ay = self._rng.standard_normal(3)
        sample = Imu(
            yaw_rate=c.yaw_rate_scale * yaw_rate + c.yaw_rate_bias + c.yaw_rate_noise * float(n_gyro),
            accel_x=accel + c.accel_noise * float(n_ax),
            accel_y=v * yaw_rate + c.accel_noise * float(n_ay),
        )
        if vibration is None:
            return sample
        return Imu(
            yaw_rate=sample.yaw_rate + vibration[0],
            accel_x=sample.accel_x + vibration[1],
            accel_y=sample.accel_y + vibration[2],
        )
