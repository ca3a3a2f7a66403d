"""The whole robot on a simulated clock: physics, firmware, encoders, IMU and GNSS receiver.

No I/O and no wall clock: the caller hands in host messages with :meth:`World.receive`, advances
time with :meth:`World.step` and collects what the chassis and the receiver sent with
:meth:`World.outputs`. The real-time server does exactly this against a pty; fast tests and the
estimator's scoring do it in-process. Every random draw comes from generators spawned from
``config.seed``, so a run is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from emulator import physics
from emulator.config import EmulatorConfig
from emulator.firmware import Firmware, Limits, Schedule
from emulator.gnss import GnssReceiver
from emulator.sensors import Encoders, ImuModel
from protocols.messages import Message, Version


@dataclass(frozen=True, slots=True)
class Truth:
    """The true state at ``t`` [s]: pose (x, y [m], theta [rad]) in ENU, wheel speeds and body
    velocity [m/s], true yaw rate w [rad/s] (slip and disturbance included), disturbance d [rad/s]."""

    t: float
    x: float
    y: float
    theta: float
    v_left: float
    v_right: float
    v: float
    w: float
    disturbance: float


def build_version(config: EmulatorConfig) -> Version:
    """The Version this chassis reports: the protocol build's, or the configured fingerprint."""
    from protocols.codec import version_message

    version = version_message()
    if config.firmware.fingerprint is None:
        return version
    return Version(major=version.major, minor=version.minor, fingerprint=config.firmware.fingerprint)


class World:
    """The emulated robot. ``t`` [s] starts at 0 and advances only through :meth:`step`."""

    def __init__(
        self,
        config: EmulatorConfig,
        *,
        version: Version | None = None,
        yaw_disturbance: Callable[[float], float] | None = None,
    ) -> None:
        self.config = config
        #: an extra yaw-rate disturbance d(t) [rad/s] added to Eq. (12)'s (a log's residual, replayed)
        self.yaw_disturbance = yaw_disturbance
        imu_seed, gnss_seed = np.random.SeedSequence(config.seed).spawn(2)
        chassis = config.chassis
        self._h = 1.0 / chassis.physics_rate  # [s] fixed physics step
        self.t = 0.0  # [s]
        pose = config.initial_pose
        self._state = physics.ChassisState(pose.x, pose.y, physics.wrap_angle(pose.theta))
        self._motion = physics.Motion(0.0, 0.0, 0.0, 0.0, 0.0)
        self._d = 0.0  # [rad/s] disturbance in the last step
        limits = Limits(
            max_v=config.firmware.max_v,
            max_w=config.firmware.max_w,
            max_wheel_speed=chassis.max_wheel_speed,
            track_width=chassis.track_width,
        )
        self.firmware = Firmware(config.firmware, limits, version or build_version(config), t=0.0)
        self.encoders = Encoders(config.encoders)
        self.imu = ImuModel(config.imu, np.random.default_rng(imu_seed))
        self.gnss = GnssReceiver(config.gnss, config.datum, config.faults, np.random.default_rng(gnss_seed))
        fw = config.firmware
        self._odometry = Schedule(fw.odometry_rate)
        self._imu = Schedule(fw.imu_rate)
        self._status = Schedule(fw.status_rate)
        self._reboot_pending = config.faults.reboot_at is not None
        self._was_running = True
        self._outputs: list[Message | bytes] = []

    def receive(self, message: Message, counter: int = 0, fresh: bool = True) -> None:
        """A host -> chassis message arriving at the current ``t`` (``counter``: its E2E rolling
        counter; ``fresh=False`` for a repeated or out-of-sequence one: the firmware drops such a
        drive command)."""
        self.firmware.receive(message, self.t, counter, fresh)

    def step(self, dt: float) -> None:
        """Advance the simulated clock by ``dt`` [s] in fixed physics steps (the last one shorter)."""
        remaining = dt
        while remaining > 1e-12:
            h = min(self._h, remaining)
            self._substep(h)
            remaining -= h

    def _substep(self, h: float) -> None:
        t_new = self.t + h
        faults = self.config.faults
        if self._reboot_pending and faults.reboot_at is not None and t_new >= faults.reboot_at:
            self._reboot_pending = False
            self.firmware.reboot(t_new)
        setpoint_left, setpoint_right = self.firmware.update(t_new, h)
        state = self._state
        if self.firmware.brake:  # e-stop or restart: the wheels are braked at once
            state = physics.ChassisState(state.x, state.y, state.theta, 0.0, 0.0)
        self._d = physics.disturbance(self.t + 0.5 * h, self.config.disturbance)
        if self.yaw_disturbance is not None:
            self._d += self.yaw_disturbance(self.t + 0.5 * h)
        self._state, self._motion = physics.step(
            state, setpoint_left, setpoint_right, self._d, h, self.config.chassis
        )
        self.encoders.advance(self._motion.left_travel, self._motion.right_travel)
        self.t = t_new
        self._emit()

    def _emit(self) -> None:
        t, fw = self.t, self.firmware
        running = fw.running
        if running and not self._was_running:
            self.encoders.restart(t)
        self._was_running = running
        odometry, imu, status = self._odometry.due(t), self._imu.due(t), self._status.due(t)
        if running:
            out = self._outputs
            out.extend(fw.take_outbox())
            out.extend(self.encoders.read(t) for _ in odometry)
            out.extend(self.imu.read(self._motion.w, self._motion.v, self._motion.accel) for _ in imu)
            out.extend(fw.status() for _ in status)
        s = self._state
        self._outputs.extend(self.gnss.poll(t, s.x, s.y, s.theta, self._motion.v))

    def outputs(self) -> list[Message | bytes]:
        """Telemetry messages and NMEA epochs (bytes) that became due since the last call, in order."""
        out, self._outputs = self._outputs, []
        return out

    @property
    def truth(self) -> Truth:
        """The true state now."""
        s, m = self._state, self._motion
        return Truth(
            t=self.t,
            x=s.x,
            y=s.y,
            theta=s.theta,
            v_left=s.v_left,
            v_right=s.v_right,
            v=0.5 * (s.v_left + s.v_right),
            w=m.w,
            disturbance=self._d,
        )
