"""The whole robot on a simulated clock: physics, firmware, encoders, IMU and GNSS receiver.

No I/O and no wall clock: the caller hands in host messages with :meth:`World.receive`, advances
time with :meth:`World.step` and collects what the chassis and the receiver sent with
:meth:`World.outputs`. The real-time server does exactly this against a pty; fast tests and the
estimator's scoring do it in-process. Every random draw comes from generators spawned from
``config.seed``, so a run is reproducible.

The chassis-side latencies (``[emulator.chassis] command_latency``, ``telemetry_latency``) and each
side's dead time are delay lines on this simulated clock, so an in-process closed loop sees them as
a real chassis's would; the real-time server's ``[emulator.faults] latency`` is the transport's, on
top. The terrain's roughness and the IMU vibration draw from their own generators (spawned after the
IMU's and the GNSS's, and drawn only when on), so a run without them has today's random streams.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from emulator import physics
from emulator.config import EmulatorConfig, FaultConfig
from emulator.faults import DelayLine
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
        speed_disturbance: Callable[[float], float] | None = None,
    ) -> None:
        self.config = config
        #: an extra yaw-rate disturbance d(t) [rad/s] added to Eq. (12)'s (a log's residual, replayed)
        self.yaw_disturbance = yaw_disturbance
        #: an extra ground-speed disturbance [m/s] beside the roughness's, unseen by the encoders
        self.speed_disturbance = speed_disturbance
        # spawn children are keyed by index: the first two are the streams a run has always had
        imu_seed, gnss_seed, terrain_seed, vibration_seed = np.random.SeedSequence(config.seed).spawn(4)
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
        self._drives = (chassis.drive("left"), chassis.drive("right"))
        self._dead = tuple(physics.DeadTime(d.dead_time) for d in self._drives)
        self._delayed = any(d.dead_time > 0.0 for d in self._drives)
        self._commands: DelayLine[tuple[Message, int, bool]] = DelayLine()
        self._telemetry: DelayLine[Message] = DelayLine()
        terrain = config.terrain
        self._terrain_rng = np.random.default_rng(terrain_seed) if terrain.rough else None
        self._vibration_rng = np.random.default_rng(vibration_seed) if terrain.vibrating else None
        self._rough_w = 0.0  # [rad/s] roughness yaw rate now (Eq. (C7))
        self._rough_v = 0.0  # [m/s] roughness speed over ground now
        self._grade = 0.0  # [-] uphill grade along the heading in the last step

    def set_faults(self, faults: FaultConfig) -> None:
        """From now on these faults (the server's ``times_from = "host"``: armed at the host's first
        frame); a reboot already done is not done again."""
        self.config = dataclasses.replace(self.config, faults=faults)
        self.gnss.faults = faults
        self._reboot_pending = faults.reboot_at is not None and self.firmware.counts["reboots"] == 0

    def receive(self, message: Message, counter: int = 0, fresh: bool = True) -> None:
        """A host -> chassis message arriving at the current ``t`` (``counter``: its E2E rolling
        counter; ``fresh=False`` for a repeated or out-of-sequence one: the firmware drops such a
        drive command). With a ``command_latency`` the firmware acts on it that much later."""
        latency = self.config.chassis.command_latency
        if latency > 0.0:
            self._commands.push(self.t + latency, (message, counter, fresh))
        else:
            self.firmware.receive(message, self.t, counter, fresh)

    def step(self, dt: float) -> None:
        """Advance the simulated clock by ``dt`` [s] in fixed physics steps (the last one shorter)."""
        remaining = dt
        while remaining > 1e-12:
            h = min(self._h, remaining)
            self._substep(h)
            remaining -= h

    def _substep(self, h: float) -> None:
        if len(self._commands):  # delayed host messages act from the step that starts when due
            for message, counter, fresh in self._commands.pop_due(self.t + 1e-9):
                self.firmware.receive(message, self.t, counter, fresh)
        t_new = self.t + h
        faults = self.config.faults
        if self._reboot_pending and faults.reboot_at is not None and t_new >= faults.reboot_at:
            self._reboot_pending = False
            self.firmware.reboot(t_new)
        setpoint_left, setpoint_right = self.firmware.update(t_new, h)
        if self._delayed:  # each side's dead time: the setpoint of dead_time ago
            left, right = self._dead
            left.push(t_new, setpoint_left)
            right.push(t_new, setpoint_right)
            setpoint_left, setpoint_right = left.value_at(t_new), right.value_at(t_new)
        state = self._state
        if self.firmware.brake:  # e-stop or restart: the wheels are braked at once
            state = physics.ChassisState(state.x, state.y, state.theta, 0.0, 0.0)
            setpoint_left = setpoint_right = 0.0
        self._d = physics.disturbance(self.t + 0.5 * h, self.config.disturbance)
        if self.yaw_disturbance is not None:
            self._d += self.yaw_disturbance(self.t + 0.5 * h)
        terrain = self.config.terrain
        d = self._d
        if self._terrain_rng is not None:
            n_w, n_v = self._terrain_rng.standard_normal(2)
            f_c = terrain.roughness_bandwidth
            self._rough_w = physics.roughness_step(self._rough_w, terrain.yaw_rate_rms, f_c, h, float(n_w))
            self._rough_v = physics.roughness_step(self._rough_v, terrain.speed_rms, f_c, h, float(n_v))
            d = d + self._rough_w
        grade = physics.grade_along(state.theta, terrain.grade, terrain.grade_azimuth)
        self._grade = grade
        dv = self._rough_v
        if self.speed_disturbance is not None:
            dv += self.speed_disturbance(self.t + 0.5 * h)
        self._state, self._motion = physics.step(
            state,
            setpoint_left,
            setpoint_right,
            d,
            h,
            self.config.chassis,
            drives=self._drives,
            speed_disturbance=dv,
            speed_loss=terrain.grade_slip * grade,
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
        latency = self.config.chassis.telemetry_latency
        if running:
            sent: list[Message] = []
            sent.extend(fw.take_outbox())
            sent.extend(self.encoders.read(t) for _ in odometry)
            sent.extend(self._imu_sample() for _ in imu)
            sent.extend(fw.status() for _ in status)
            if latency > 0.0:
                for message in sent:
                    self._telemetry.push(t + latency, message)
            else:
                self._outputs.extend(sent)
        if latency > 0.0 and len(self._telemetry):
            self._outputs.extend(self._telemetry.pop_due(t + 1e-9))
        s = self._state
        self._outputs.extend(self.gnss.poll(t, s.x, s.y, s.theta, self._motion.v))

    def _imu_sample(self) -> Message:
        m = self._motion
        accel = m.accel
        if self._grade != 0.0:  # the accelerometer feels gravity along the slope
            accel += physics.GRAVITY * self._grade / (1.0 + self._grade * self._grade) ** 0.5
        vibration = None
        if self._vibration_rng is not None:
            terrain = self.config.terrain
            n = self._vibration_rng.standard_normal(3)
            speed = abs(m.v)
            vibration = (
                terrain.vibration_gyro * speed * float(n[0]),
                terrain.vibration_accel * speed * float(n[1]),
                terrain.vibration_accel * speed * float(n[2]),
            )
        return self.imu.read(m.w, m.v, accel, vibration)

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
