"""One control tick, deterministic given its inputs: measurements -> EKF -> reference -> controller ->
supervisor -> limits -> command.

The live loop (``orchard_hil.run.session``) and ``orchard-hil replay --rerun`` both drive this class:
the live loop with what the reader threads received since the last tick (with their arrival times),
the re-run with the same inputs read back from the ``/tick/inputs`` channel. No clock, no I/O, no
randomness: the same inputs give the same commands, bit for bit.

Times are session seconds (monotonic time minus the session start).
"""

from __future__ import annotations

import base64
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from orchard_hil.control import Pose
from orchard_hil.control.delay import CommandBuffer, DelayConfig, predict
from orchard_hil.estimation import GnssFix
from orchard_hil.run.limits import LimitsConfig, limit_command
from orchard_hil.run.roundtrip import RoundTripMeter, RoundTripSample, fit_actuator_response
from orchard_hil.run.supervisor import CommandMode, State, Supervisor, SupervisorInputs, Transition
from protocols.messages import ChassisMode, ControlAction, FaultBits


@dataclass(frozen=True, slots=True)
class OdometrySample:
    t: float  # [s] arrival
    v_left: float  # [m/s]
    v_right: float  # [m/s]


@dataclass(frozen=True, slots=True)
class ImuSample:
    t: float  # [s] arrival
    yaw_rate: float  # [rad/s]
    accel_x: float  # [m/s^2]
    accel_y: float  # [m/s^2]


@dataclass(frozen=True, slots=True)
class StatusSample:
    t: float
    mode: int
    faults: int
    battery_voltage: float
    last_command_counter: int


@dataclass(frozen=True, slots=True)
class GnssChunk:
    t: float  # [s] arrival
    data: bytes  # raw NMEA bytes as read


@dataclass(frozen=True)
class TickInputs:
    """Everything one tick consumes. Serialised to ``/tick/inputs`` for bit-exact re-runs."""

    t: float  # [s] session time of the tick (wake-up)
    dt: float  # [s] actual time since the previous tick
    odometry: tuple[OdometrySample, ...] = ()
    imu: tuple[ImuSample, ...] = ()
    status: tuple[StatusSample, ...] = ()
    gnss: tuple[GnssChunk, ...] = ()
    handshake_ok: bool = True
    stop_requested: bool = False
    resume_requested: bool = False

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict; floats survive exactly (JSON writes the shortest round-trip repr)."""
        return {
            "t": self.t,
            "dt": self.dt,
            "odometry": [[s.t, s.v_left, s.v_right] for s in self.odometry],
            "imu": [[s.t, s.yaw_rate, s.accel_x, s.accel_y] for s in self.imu],
            "status": [
                [s.t, s.mode, s.faults, s.battery_voltage, s.last_command_counter] for s in self.status
            ],
            "gnss": [[s.t, base64.b64encode(s.data).decode("ascii")] for s in self.gnss],
            "handshake_ok": self.handshake_ok,
            "stop_requested": self.stop_requested,
            "resume_requested": self.resume_requested,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TickInputs:
        return cls(
            t=d["t"],
            dt=d["dt"],
            odometry=tuple(OdometrySample(*r) for r in d["odometry"]),
            imu=tuple(ImuSample(*r) for r in d["imu"]),
            status=tuple(StatusSample(*r) for r in d["status"]),
            gnss=tuple(GnssChunk(r[0], base64.b64decode(r[1])) for r in d["gnss"]),
            handshake_ok=d["handshake_ok"],
            stop_requested=d["stop_requested"],
            resume_requested=d["resume_requested"],
        )


@dataclass(frozen=True)
class TickOutput:
    """What the loop sends and logs after a tick."""

    v: float  # [m/s] drive command to send
    w: float  # [rad/s]
    control: ControlAction | None  # a control message to send first, if any
    state: State
    transition: Transition | None
    estimate: Any  # the PoseEstimate the controller used (at inputs.t)
    records: list[tuple[str, dict[str, Any]]] = field(default_factory=list)  # (topic, payload) to log
    fixes: list[Any] = field(default_factory=list)  # GNSS fixes parsed this tick (logged as LocationFix)


def chassis_fault_text(status: StatusSample | None, was_enabled: bool) -> str:
    """A one-line description of a chassis condition that must stop the host, or ''."""
    if status is None:
        return ""
    try:
        mode = ChassisMode(status.mode)
    except ValueError:
        return f"unknown chassis mode {status.mode}"
    faults = FaultBits(status.faults & 0xFF)
    if mode is ChassisMode.ESTOP:
        return "chassis in e-stop"
    if mode is ChassisMode.FAULT:
        names = "|".join(str(f.name).lower() for f in FaultBits if f and f in faults) or "unspecified"
        return f"chassis in fault mode ({names})"
    if was_enabled and mode is ChassisMode.IDLE:
        return "chassis left enabled mode" + (" (it rebooted)" if FaultBits.REBOOTED in faults else "")
    return ""


class Tick:
    """The deterministic tick. Construct with the pure parts; call :meth:`step` once per loop tick."""

    def __init__(
        self,
        *,
        estimator: Any,
        gnss_input: Any,
        controller: Any,
        trajectory: Any,
        supervisor: Supervisor,
        limits: LimitsConfig,
        enable_retry: float = 0.25,
        delay: DelayConfig | None = None,
    ) -> None:
        self.estimator = estimator
        self.gnss_input = gnss_input
        self.controller = controller
        self.trajectory = trajectory
        self.supervisor = supervisor
        self.limits = limits
        self.enable_retry = enable_retry
        self.v = 0.0
        self.w = 0.0
        self.status: StatusSample | None = None
        self.last_telemetry = -math.inf
        self.t_track_start: float | None = None
        self._was_enabled = False
        self._last_enable = -math.inf
        self._disabled_sent = False
        # Delay compensation (docs/CONTROL_LAW_DELAY.md): the round trip is always measured, the
        # prediction runs only with [controller.delay] mode fixed or measured.
        self.delay = delay if delay is not None else DelayConfig()
        self.round_trip = RoundTripMeter(self.delay.window)
        self._max_horizon = max(self.delay.seconds, supervisor.config.max_round_trip)  # [s]
        self.commands = CommandBuffer(self._max_horizon + 0.05)
        self._round_trips: list[RoundTripSample] = []
        # wheel speeds commanded (t, left, right) and measured, for the actuator response (Eq. D15)
        self._wheel_commands: deque[tuple[float, float, float]] = deque()
        self._wheel_speeds: deque[tuple[float, float, float]] = deque()
        self._gnss_held: deque[GnssChunk] = deque()  # GNSS data waiting for its time base (Eq. D17)
        self._gnss_last = -math.inf  # [s] the newest time GNSS data was applied at

    def _keep_recent(self, samples: deque[tuple[float, float, float]], t: float) -> None:
        while samples and samples[0][0] < t - self.delay.response_window:
            samples.popleft()

    def delay_summary(self) -> dict[str, float]:
        """The round trip and the actuator response for the run summary (Eq. D14-D16)."""
        rt = self.round_trip.stats()
        out = {
            "command round trip p50 [ms]": rt.median * 1e3,
            "command round trip p95 [ms]": rt.p95 * 1e3,
            "round-trip samples": float(rt.samples),
            "unmatched echoes": float(rt.unmatched),
        }
        if self.delay.active:
            out["prediction horizon [ms]"] = self.horizon() * 1e3
        fit = None
        if self._wheel_commands and self._wheel_speeds:
            cmd = np.array(self._wheel_commands)
            meas = np.array(self._wheel_speeds)
            fit = fit_actuator_response(cmd[:, 0], cmd[:, 1:], meas[:, 0], meas[:, 1:])
        if fit is not None:
            out["actuator dead time [ms]"] = fit.dead_time * 1e3
            out["actuator time constant [ms]"] = fit.time_constant * 1e3
            out["actuator fit explained"] = fit.explained
        return out

    def horizon(self) -> float:
        """The dead time [s] the pose is predicted over now (Eq. D2): 0 with the delay off; the
        configured seconds; or the measured round trip's median (configured seconds until the first
        sample), at most ``max(seconds, supervisor.max_round_trip)``."""
        mode = self.delay.mode
        if mode == "off":
            return 0.0
        if mode == "fixed":
            return self.delay.seconds
        median = self.round_trip.stats().median
        return min(median, self._max_horizon) if math.isfinite(median) else self.delay.seconds

    def _gnss_on_telemetry_time(self, inputs: TickInputs) -> tuple[GnssChunk, ...]:
        """Eq. (D17): with the compensation on, GNSS data (its own port, no chassis link delay) is
        applied ``telemetry_share`` of the dead time after it arrived, so the estimate fuses it with
        the chassis telemetry of the same moment; data due later waits for a later tick."""
        shift = self.delay.telemetry_share * self.horizon() if self.delay.active else 0.0
        if shift <= 0.0 and not self._gnss_held:
            return inputs.gnss
        for c in inputs.gnss:
            self._gnss_last = max(c.t + shift, self._gnss_last)  # in order, as the data came
            self._gnss_held.append(GnssChunk(self._gnss_last, c.data))
        due = []
        while self._gnss_held and self._gnss_held[0].t <= inputs.t:
            due.append(self._gnss_held.popleft())
        return tuple(due)

    def _ingest(self, inputs: TickInputs, fixes: list[Any]) -> None:
        """Feed the measurements to the estimator in arrival order (ties: odometry, imu, gnss)."""
        events: list[tuple[float, int, Any]] = []
        events += [(s.t, 0, s) for s in inputs.odometry]
        events += [(s.t, 1, s) for s in inputs.imu]
        events += [(s.t, 2, s) for s in self._gnss_on_telemetry_time(inputs)]
        events.sort(key=lambda e: (e[0], e[1]))
        est = self.estimator
        for t, kind, s in events:
            if kind == 0:
                est.update_odometry(t, s.v_left, s.v_right)
                self._wheel_speeds.append((t, s.v_left, s.v_right))
                self.last_telemetry = max(self.last_telemetry, t)
            elif kind == 1:
                est.update_gyro(t, s.yaw_rate)
                self.last_telemetry = max(self.last_telemetry, t)
            else:
                for obs in self.gnss_input.feed(s.data, t):
                    est.update_gnss(t, obs)
                    if isinstance(obs, GnssFix):
                        fixes.append(obs)
        for s in inputs.status:
            self.status = s
            self.last_telemetry = max(self.last_telemetry, s.t)
            sample = self.round_trip.status(s.t, s.mode == ChassisMode.ENABLED, s.last_command_counter)
            if sample is not None:
                self._round_trips.append(sample)

    def step(self, inputs: TickInputs) -> TickOutput:
        records: list[tuple[str, dict[str, Any]]] = []
        fixes: list[GnssFix] = []
        self._ingest(inputs, fixes)
        t = inputs.t
        est = self.estimator.estimate(t)
        sup = self.supervisor
        if inputs.resume_requested and sup.state is State.FAULT:
            sup.resume(t)
            self._was_enabled = False
            self._disabled_sent = False
            self.t_track_start = None

        enabled = self.status is not None and self.status.mode == ChassisMode.ENABLED
        if enabled:
            self._was_enabled = True
        fault_text = chassis_fault_text(self.status, self._was_enabled and sup.state is not State.STARTING)

        # Reference and controller (only once tracking has started).
        out = None
        ref = None
        done = False
        prediction = None
        if self.t_track_start is not None:
            t_traj = t - self.t_track_start
            done = t_traj >= self.trajectory.duration
            horizon = self.horizon()
            # Eq. (D6): the reference at the time the command will act
            ref = self.trajectory.sample(min(t_traj + horizon, self.trajectory.duration))
            if est.ready:
                pose = Pose(est.x, est.y, est.theta)
                if horizon > 0.0:  # Eq. (D2-D5): the pose when this tick's command acts
                    d = self.delay
                    prediction = predict(
                        est.x,
                        est.y,
                        est.theta,
                        est.v,
                        est.w,
                        self.commands.commands,
                        t,
                        horizon,
                        d.actuator_time_constant,
                        d.prediction_step,
                    )
                    pose = Pose(prediction.x, prediction.y, prediction.theta)
                out = self.controller.step(pose, ref, inputs.dt)
        v_raw = out.v if out is not None else 0.0
        w_raw = out.w if out is not None else 0.0
        finite = math.isfinite(v_raw) and math.isfinite(w_raw)

        mode, transition = sup.step(
            SupervisorInputs(
                t=t,
                handshake_ok=inputs.handshake_ok,
                chassis_enabled=enabled,
                chassis_fault=fault_text,
                telemetry_age=t - self.last_telemetry,
                estimate_ready=est.ready,
                round_trip=self.round_trip.stats().median,
                sigma_xy=est.sigma_xy,
                sigma_theta=est.sigma_theta,
                gnss_stale=bool(est.stale and "gnss" in est.stale),
                command_finite=finite,
                trajectory_done=done,
                stop_requested=inputs.stop_requested,
                last_speed=max(abs(self.v), abs(self.w)),
            )
        )
        if transition is not None:
            records.append(
                ("/supervisor/state", {"state": transition.state.value, "reason": transition.reason})
            )
            if transition.state is State.TRACKING and transition.previous is State.STARTING:
                self.t_track_start = t
                self.controller.reset()

        control: ControlAction | None = None
        if mode is CommandMode.TRACK and out is not None and finite:
            scale = sup.speed_scale
            lim = limit_command(v_raw * scale, w_raw * scale, self.v, self.w, inputs.dt, self.limits)
            v, w = lim.v, lim.w
            self.controller.applied(v, w)  # the limiter's verdict: limited loops hold (anti-windup)
        elif mode is CommandMode.RAMP:
            lim = limit_command(0.0, 0.0, self.v, self.w, inputs.dt, self.limits)
            v, w = lim.v, lim.w
        else:
            v, w = 0.0, 0.0
        if sup.state is State.STARTING and inputs.handshake_ok and est.ready and not enabled:
            if t - self._last_enable >= self.enable_retry:
                control = (
                    ControlAction.CLEAR_FAULTS
                    if self.status is not None and self.status.faults
                    else ControlAction.ENABLE
                )
                self._last_enable = t
        elif sup.finished and not self._disabled_sent:
            control = ControlAction.DISABLE
            self._disabled_sent = True
        self.v, self.w = v, w
        # the loop sends exactly one drive command per tick, after this tick's control message
        counter = self.round_trip.sent(t, enable=control is ControlAction.ENABLE)
        self.commands.push(t, v, w)
        half = 0.5 * w * self.limits.track_width  # Eq. (1): the wheel speeds asked for
        self._wheel_commands.append((t, v - half, v + half))
        self._keep_recent(self._wheel_commands, t)
        self._keep_recent(self._wheel_speeds, t)

        records.append(("/control/command", {"v": v, "w": w, "v_raw": v_raw, "w_raw": w_raw}))
        records.append(
            (
                "/estimate/quality",
                {
                    "sigma_xy": est.sigma_xy,
                    "sigma_theta": est.sigma_theta,
                    "ready": est.ready,
                    "stale": sorted(est.stale),
                    "rejections": dict(est.rejections),
                },
            )
        )
        records.append(
            (
                "/estimate/state",
                {
                    "x": est.x,
                    "y": est.y,
                    "theta": est.theta,
                    "v": est.v,
                    "w": est.w,
                    "gyro_bias": est.gyro_bias,
                },
            )
        )
        if self._round_trips:
            rt = self.round_trip.stats()
            for sample in self._round_trips:
                records.append(
                    (
                        "/link/round_trip",
                        {
                            "round_trip": sample.seconds,
                            "t_status": sample.t,
                            "t_sent": sample.t_sent,
                            "index": sample.index,
                            "median": rt.median,
                            "p95": rt.p95,
                            "window": rt.window,
                            "unmatched": rt.unmatched,
                        },
                    )
                )
            self._round_trips.clear()
        if prediction is not None:
            records.append(
                (
                    "/control/delay",
                    {
                        "horizon": self.horizon(),
                        "x": prediction.x,
                        "y": prediction.y,
                        "theta": prediction.theta,
                        "v": prediction.v,
                        "w": prediction.w,
                        "counter": counter,
                    },
                )
            )
        if ref is not None:
            records.append(
                ("/reference", {"x": ref.x, "y": ref.y, "theta": ref.theta, "vx": ref.vx, "vy": ref.vy})
            )
        if out is not None and ref is not None:  # (a command is only computed against a reference)
            d = out.diagnostics
            cross, along = path_errors(d.x_e, d.y_e, ref.theta)
            records.append(
                (
                    "/control/tracking",
                    {
                        "x_d": ref.x,
                        "y_d": ref.y,
                        "theta_d_ref": ref.theta,
                        "x_e": d.x_e,
                        "y_e": d.y_e,
                        "theta_e": d.theta_e,
                        "cross_track": cross,
                        "along_track": along,
                    },
                )
            )
            records.append(
                (
                    "/control/sliding",
                    {
                        "s1": d.s1,
                        "s2": d.s2,
                        "s3": d.s3,
                        "p1": d.p1,
                        "p2": d.p2,
                        "p3": d.p3,
                        "theta_d": d.theta_d,
                        "dtheta_d": d.dtheta_d,
                    },
                )
            )
        return TickOutput(v, w, control, sup.state, transition, est, records, fixes)


def path_errors(x_e: float, y_e: float, theta_ref: float) -> tuple[float, float]:
    """The position error in the reference point's own frame: (cross-track, along-track) [m].

    Cross-track is the signed lateral offset, left of the reference heading positive; along-track is
    the offset ahead of the reference point. CONTROLLER.md section 10 asks for both on the robot.
    """
    c, s = math.cos(theta_ref), math.sin(theta_ref)
    return -s * x_e + c * y_e, c * x_e + s * y_e
