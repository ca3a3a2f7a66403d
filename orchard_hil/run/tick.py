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
import dataclasses
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from operator import attrgetter
from typing import Any

import numpy as np

from orchard_hil.control import Controller, ControlOutput, Pose
from orchard_hil.control.delay import CommandBuffer, DelayConfig, Prediction, predict
from orchard_hil.estimation import GnssFix, PoseEstimate
from orchard_hil.estimation.interfaces import Estimator, GnssSource
from orchard_hil.log.records import (
    CommandRecord,
    DelayRecord,
    EstimateQualityRecord,
    EstimateStateRecord,
    EventRecord,
    Record,
    ReferenceRecord,
    RoundTripRecord,
    SlidingRecord,
    SupervisorStateRecord,
    TrackingRecord,
)
from orchard_hil.run.limits import LimitsConfig, limit_command
from orchard_hil.run.roundtrip import RoundTripMeter, RoundTripSample, fit_actuator_response
from orchard_hil.run.supervisor import CommandMode, State, Supervisor, SupervisorInputs, Transition
from orchard_hil.trajectory import ReferenceSample, Trajectory
from protocols.messages import COMMAND_AGE_UNKNOWN, ChassisMode, ControlAction, FaultBits, known_command_age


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
    # [s] as received (SPEC.md 8.4): COMMAND_AGE_UNKNOWN (0.255) when not known, from a 1.1 chassis
    # and in logs written before it was logged
    command_age: float = COMMAND_AGE_UNKNOWN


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
    versions: tuple[float, ...] = ()  # [s] arrival of each Version after the handshake (Eq. D12a)

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict (schema ``orchard_hil.log.schemas.TICK_INPUTS``: one object per sample, so
        Foxglove types every field); floats survive exactly (JSON writes the shortest round-trip repr)."""
        return {
            "t": self.t,
            "dt": self.dt,
            "odometry": [{"t": s.t, "v_left": s.v_left, "v_right": s.v_right} for s in self.odometry],
            "imu": [
                {"t": s.t, "yaw_rate": s.yaw_rate, "accel_x": s.accel_x, "accel_y": s.accel_y}
                for s in self.imu
            ],
            "status": [
                {
                    "t": s.t,
                    "mode": s.mode,
                    "faults": s.faults,
                    "battery_voltage": s.battery_voltage,
                    "last_command_counter": s.last_command_counter,
                    "command_age": s.command_age,
                }
                for s in self.status
            ],
            "gnss": [{"t": s.t, "data": base64.b64encode(s.data).decode("ascii")} for s in self.gnss],
            "handshake_ok": self.handshake_ok,
            "stop_requested": self.stop_requested,
            "resume_requested": self.resume_requested,
            "versions": list(self.versions),
        }

    def rows(self) -> tuple[Any, ...]:
        """The inputs as plain tuples, field by field (each sample a tuple of its fields): what the
        loop hands a log's writer process, which builds :meth:`to_json` of it (:func:`rows_json`)."""
        return (
            self.t,
            self.dt,
            tuple(map(_ODOMETRY, self.odometry)),
            tuple(map(_IMU, self.imu)),
            tuple(map(_STATUS, self.status)),
            tuple(map(_GNSS, self.gnss)),
            self.handshake_ok,
            self.stop_requested,
            self.resume_requested,
            self.versions,
        )

    @classmethod
    def from_rows(cls, *rows: Any) -> TickInputs:
        """The inverse of :meth:`rows`."""
        t, dt, odometry, imu, status, gnss, handshake_ok, stop_requested, resume_requested, versions = rows
        return cls(
            t,
            dt,
            tuple(OdometrySample(*r) for r in odometry),
            tuple(ImuSample(*r) for r in imu),
            tuple(StatusSample(*r) for r in status),
            tuple(GnssChunk(*r) for r in gnss),
            handshake_ok,
            stop_requested,
            resume_requested,
            versions,
        )

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TickInputs:
        """The inverse of :meth:`to_json`; also reads the rows-as-lists form of older logs."""

        def rows(kind: Any, items: list[Any]) -> tuple[Any, ...]:
            return tuple(kind(**r) if isinstance(r, dict) else kind(*r) for r in items)

        def gnss(r: Any) -> GnssChunk:
            t, data = (r["t"], r["data"]) if isinstance(r, dict) else (r[0], r[1])
            return GnssChunk(t, base64.b64decode(data))

        return cls(
            t=d["t"],
            dt=d["dt"],
            odometry=rows(OdometrySample, d["odometry"]),
            imu=rows(ImuSample, d["imu"]),
            status=rows(StatusSample, d["status"]),
            gnss=tuple(gnss(r) for r in d["gnss"]),
            handshake_ok=d["handshake_ok"],
            stop_requested=d["stop_requested"],
            resume_requested=d["resume_requested"],
            versions=tuple(d.get("versions", ())),
        )


def _fields(cls: type) -> Callable[[Any], tuple[Any, ...]]:
    return attrgetter(*(f.name for f in dataclasses.fields(cls)))


_ODOMETRY, _IMU, _STATUS, _GNSS = map(_fields, (OdometrySample, ImuSample, StatusSample, GnssChunk))


def rows_json(*rows: Any) -> dict[str, Any]:
    """``TickInputs.from_rows(*rows).to_json()``: the ``/tick/inputs`` payload a log's writer
    process builds from :meth:`TickInputs.rows`."""
    return TickInputs.from_rows(*rows).to_json()


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~8x in the tick
class TickOutput:
    """What the loop sends and logs after a tick: the command, and the tick's typed log records."""

    v: float  # [m/s] drive command to send
    w: float  # [rad/s]
    control: ControlAction | None  # a control message to send first, if any
    state: State
    transition: Transition | None
    estimate: PoseEstimate  # the estimate the controller used (at inputs.t)
    command: CommandRecord
    quality: EstimateQualityRecord
    estimate_state: EstimateStateRecord
    supervisor: SupervisorStateRecord | None = None  # on a transition
    reference: ReferenceRecord | None = None  # once tracking has started
    tracking: TrackingRecord | None = None  # on ticks the controller ran
    sliding: SlidingRecord | None = None  # on ticks the controller ran
    fixes: tuple[GnssFix, ...] = ()  # GNSS fixes parsed this tick (logged as LocationFix)
    events: tuple[EventRecord, ...] = ()  # for the operator (the chassis latched AUTH)
    round_trips: tuple[RoundTripRecord, ...] = ()  # round trips measured this tick (Eq. D14)
    delay: DelayRecord | None = None  # the prediction the controller was given (Eq. D2-D6)

    @property
    def records(self) -> list[Record]:
        """The tick's records in the order they are logged."""
        out: list[Record] = []
        if self.supervisor is not None:
            out.append(self.supervisor)
        out += self.events
        out += (self.command, self.quality, self.estimate_state)
        if self.reference is not None:
            out.append(self.reference)
        if self.tracking is not None:
            out.append(self.tracking)
        if self.sliding is not None:
            out.append(self.sliding)
        out += self.round_trips
        if self.delay is not None:
            out.append(self.delay)
        return out


_ENABLED = int(ChassisMode.ENABLED)
_AUTH = int(FaultBits.AUTH)
# enum members compared on every tick, as module names (a ``State.X`` lookup costs ~0.25 us on 3.11)
_STARTING, _FAULT, _TRACK, _RAMP = State.STARTING, State.FAULT, CommandMode.TRACK, CommandMode.RAMP
_ENABLE, _REQUEST_VERSION = ControlAction.ENABLE, ControlAction.REQUEST_VERSION


def chassis_fault_text(status: StatusSample | None, was_enabled: bool) -> str:
    """A one-line description of a chassis condition that must stop the host, or ''."""
    if status is None or status.mode == _ENABLED:  # the usual tick: enabled is no fault, whatever the bits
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


@dataclass(slots=True)  # not frozen: a frozen __init__ costs ~8x in the tick
class _Tracked:
    """The reference and the controller's output of one tick (both None before tracking starts)."""

    ref: ReferenceSample | None
    out: ControlOutput | None
    done: bool  # the trajectory has ended
    prediction: Prediction | None = None  # the pose the controller was given, when predicted
    horizon: float = 0.0  # [s] the dead time it was predicted over


AUTH_NOTE = (
    "the chassis latched AUTH: it dropped host frames that failed authentication "
    "(check [link] key_file and key_id against the chassis' key)"
)


#: said once in the log when a round trip is measured without the chassis' command age
ECHO_ONLY_TEXT = (
    "the chassis reports no command age (protocol 1.1, SPEC.md 8.4): the round trip is the middle of "
    "the counter echo's bracket (docs/CONTROL_LAW.md Eq. D14), up to half a command period off"
)
REJECTIONS_LOGGED = 10  # round-trip samples the bracket check dropped that are each logged
#: [s] a timed Version request (Eq. D12a) unanswered this long is sent again (twice the default
#: ``[supervisor] max_round_trip``: a longer round trip runs DEGRADED anyway)
VERSION_REQUEST_TIMEOUT = 0.5
VERSION_REQUEST_ATTEMPTS = 3  # ... this many times, then the anchor falls back to Eq. (D12)
#: said in the log when the round trip was anchored by the timed Version request
PRIOR_TEXT = (
    "more than one ENABLE went out before the chassis reported ENABLED: the round trip is anchored "
    "by a timed Version request, {:.1f} ms (docs/CONTROL_LAW.md Eq. D12a)"
)
NO_PRIOR_TEXT = (
    f"more than one ENABLE went out before the chassis reported ENABLED and {VERSION_REQUEST_ATTEMPTS} "
    "timed Version requests went unanswered: the round trip is anchored at the first ENABLE (Eq. D12) "
    "and may be a multiple of the retry period too long"
)


def _rejected_text(meter: RoundTripMeter) -> str:
    s = meter.last_rejected
    assert s is not None and s.age is not None  # set with every rejection
    more = "; further ones are only counted" if meter.rejected == REJECTIONS_LOGGED else ""
    return (
        f"round-trip sample dropped: {s.seconds * 1e3:.1f} ms from a command age of {s.age * 1e3:.0f} ms "
        f"lies outside the echo's bracket ({s.lower * 1e3:.1f}, {s.upper * 1e3:.1f}] ms (Eq. D19){more}"
    )


def chassis_auth_text(status: StatusSample | None) -> str:
    """:data:`AUTH_NOTE` while the chassis reports fault bit 6 (AUTH), else ''. Not a fault by itself
    (the chassis keeps its mode: SPEC.md 4.3), but the reason a host with a wrong key never enables."""
    return AUTH_NOTE if status is not None and status.faults & _AUTH else ""


class Tick:
    """The deterministic tick. Construct with the pure parts; call :meth:`step` once per loop tick.

    One step: :meth:`_ingest` the measurements, :meth:`_track` (reference and controller),
    :meth:`_supervise`, :meth:`_command` (limits), :meth:`_control_action` (enable / disable), then
    :func:`tick_output` builds the records. Only the last part knows about the log.
    """

    def __init__(
        self,
        *,
        estimator: Estimator,
        gnss_input: GnssSource,
        controller: Controller,
        trajectory: Trajectory,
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
        self._auth_reported = False  # the chassis' AUTH bit was seen and logged as an event
        self._echo_only_reported = False  # a round trip without command age was logged as an event
        self._events: list[EventRecord] = []  # this tick's events for the operator
        # Delay compensation (docs/CONTROL_LAW.md section 18): the round trip is always measured, the
        # prediction runs only with [controller.delay] mode fixed or measured.
        self.delay = delay if delay is not None else DelayConfig()
        self._delay_active = self.delay.active  # mode off: no horizon (horizon() is 0), asked once
        self.round_trip = RoundTripMeter(self.delay.window)
        self._max_horizon = max(self.delay.seconds, supervisor.config.max_round_trip)  # [s]
        self.commands = CommandBuffer(self._max_horizon + 0.05)
        self._round_trips: list[RoundTripSample] = []
        # wheel speeds commanded (t, left, right) and measured, for the actuator response (Eq. D15)
        self._wheel_commands: deque[tuple[float, float, float]] = deque()
        self._wheel_speeds: deque[tuple[float, float, float]] = deque()
        self._gnss_held: deque[GnssChunk] = deque()  # GNSS data waiting for its time base (Eq. D17)
        self._gnss_last = -math.inf  # [s] the newest time GNSS data was applied at
        self._version_request: float | None = None  # [s] the timed Version request out (Eq. D12a)
        self._version_requests = 0  # requests sent for the anchor waiting now

    @property
    def version_requested(self) -> bool:
        """Whether a timed Version request (Eq. D12a) awaits its answer."""
        return self._version_request is not None

    @property
    def gnss_held(self) -> bool:
        """Whether GNSS data is held back for its time base (Eq. D17), to be fed on a later tick."""
        return bool(self._gnss_held)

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

    def delay_summary(self) -> dict[str, float]:
        """The round trip and the actuator response for the run summary (Eq. D14-D16)."""
        rt = self.round_trip.stats()
        out = {
            "command round trip p50 [ms]": rt.median * 1e3,
            "command round trip p95 [ms]": rt.p95 * 1e3,
            "round-trip samples": float(rt.samples),
            "unmatched echoes": float(rt.unmatched),
        }
        if rt.rejected:
            out["round trips dropped by the bracket check"] = float(rt.rejected)
        if rt.echo_only:
            out["round trips from the echo alone"] = float(rt.echo_only)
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

    def step(self, inputs: TickInputs) -> TickOutput:
        fixes = self._ingest(inputs)
        if inputs.versions and self._version_request is not None:
            self._take_prior(inputs.versions)
        t = inputs.t
        est = self.estimator.estimate(t)
        sup = self.supervisor
        if inputs.resume_requested and sup.state is _FAULT:
            self._resume(t)
        enabled = self.status is not None and self.status.mode == _ENABLED
        if enabled:
            self._was_enabled = True
        tracked = self._track(t, est, inputs.dt)
        out = tracked.out
        finite = out is None or (math.isfinite(out.v) and math.isfinite(out.w))
        mode, transition = self._supervise(inputs, est, enabled, finite, tracked.done)
        v, w = self._command(mode, tracked, finite, inputs.dt)
        control = self._control_action(t, inputs.handshake_ok, est.ready, enabled)
        if control is None and self.round_trip.awaiting_prior:
            control = self._request_version(t)
        self.v, self.w = v, w
        counter = self._sent(t, v, w, control)
        events: tuple[EventRecord, ...] = ()
        if self._events:
            events = tuple(self._events)
            self._events.clear()
        round_trips = self._round_trip_records() if self._round_trips else ()
        delay = _delay_record(tracked, counter) if tracked.prediction is not None else None
        return tick_output(
            v, w, control, sup.state, transition, est, tracked, tuple(fixes), events, round_trips, delay
        )

    # -- the parts of one step -----------------------------------------------------------------

    def _sent(self, t: float, v: float, w: float, control: ControlAction | None) -> int:
        """The loop sends exactly one drive command per tick, after this tick's control message:
        keep it for the prediction and the round trip; returns its rolling counter."""
        counter = self.round_trip.sent(t, enable=control is _ENABLE)
        if self._delay_active:  # the buffer's one reader is the prediction (Eq. D2-D5)
            self.commands.push(t, v, w)
        half = 0.5 * w * self.limits.track_width  # Eq. (1): the wheel speeds asked for
        commands, speeds = self._wheel_commands, self._wheel_speeds
        commands.append((t, v - half, v + half))
        oldest = t - self.delay.response_window  # keep the window of the actuator fit (Eq. D15)
        while commands[0][0] < oldest:  # (never empties: the newest is at t)
            commands.popleft()
        while speeds and speeds[0][0] < oldest:
            speeds.popleft()
        return counter

    def _round_trip_records(self) -> tuple[RoundTripRecord, ...]:
        rt = self.round_trip.stats()
        out = tuple(
            RoundTripRecord(s.seconds, s.t, s.t_sent, s.index, rt.median, rt.p95, rt.window, rt.unmatched)
            for s in self._round_trips
        )
        self._round_trips.clear()
        return out

    def _gnss_on_telemetry_time(self, inputs: TickInputs) -> tuple[GnssChunk, ...]:
        """Eq. (D17): with the compensation on, GNSS data (its own port, no chassis link delay) is
        applied ``telemetry_share`` of the dead time after it arrived, so the estimate fuses it with
        the chassis telemetry of the same moment; data due later waits for a later tick."""
        if not inputs.gnss and not self._gnss_held:  # the usual tick: no GNSS data at all
            return ()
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

    def _ingest(self, inputs: TickInputs) -> list[GnssFix]:
        """Feed the measurements to the estimator in arrival order (ties: odometry, imu, gnss);
        return the GNSS fixes parsed."""
        fixes: list[GnssFix] = []
        gnss = self._gnss_on_telemetry_time(inputs)
        odometry, imu = inputs.odometry, inputs.imu
        if not gnss and len(odometry) == 1 and len(imu) == 1:  # the usual tick: one telemetry cycle
            odo, gyro = odometry[0], imu[0]
            # two events of the two kinds are always paired below, at the later time (not with a NaN)
            if odo.t <= gyro.t or gyro.t < odo.t:
                t = gyro.t if odo.t <= gyro.t else odo.t
                self.estimator.update_chassis(t, odo.v_left, odo.v_right, gyro.yaw_rate)
                self._wheel_speeds.append((odo.t, odo.v_left, odo.v_right))
                self.last_telemetry = max(self.last_telemetry, t)
                self._ingest_status(inputs.status)
                return fixes
        events: list[tuple[float, int, Any]] = []
        events += [(s.t, 0, s) for s in inputs.odometry]
        events += [(s.t, 1, s) for s in inputs.imu]
        events += [(s.t, 2, s) for s in gnss]
        events.sort(key=lambda e: (e[0], e[1]))
        est = self.estimator
        k = 0
        while k < len(events):
            t, kind, s = events[k]
            k += 1
            if kind < 2 and k < len(events) and events[k][1] == 1 - kind:
                # odometry and IMU of one telemetry cycle, back to back: one stacked EKF update at the later
                t, _, other = events[k]
                k += 1
                odo, imu = (s, other) if kind == 0 else (other, s)
                est.update_chassis(t, odo.v_left, odo.v_right, imu.yaw_rate)
                self._wheel_speeds.append((odo.t, odo.v_left, odo.v_right))
                self.last_telemetry = max(self.last_telemetry, t)
            elif kind == 0:
                est.update_odometry(t, s.v_left, s.v_right)
                self._wheel_speeds.append((t, s.v_left, s.v_right))
                self.last_telemetry = max(self.last_telemetry, t)
            elif kind == 1:
                est.update_gyro(t, s.yaw_rate)
                self.last_telemetry = max(self.last_telemetry, t)
            else:
                observations = list(self.gnss_input.feed(s.data, t))
                est.update_gnss_epoch(t, observations)  # an epoch's fix, heading, course: one update
                fixes += [obs for obs in observations if isinstance(obs, GnssFix)]
        self._ingest_status(inputs.status)
        return fixes

    def _ingest_status(self, status: tuple[StatusSample, ...]) -> None:
        meter = self.round_trip
        for st in status:
            self.status = st
            self.last_telemetry = max(self.last_telemetry, st.t)
            rejected = meter.rejected
            age = known_command_age(st.command_age)
            sample = meter.status(st.t, st.mode == _ENABLED, st.last_command_counter, age)
            if sample is not None:
                self._round_trips.append(sample)
                if sample.age is None and not self._echo_only_reported:
                    self._echo_only_reported = True
                    self._events.append(EventRecord("warning", ECHO_ONLY_TEXT))
            elif meter.rejected != rejected and meter.rejected <= REJECTIONS_LOGGED:
                self._events.append(EventRecord("warning", _rejected_text(meter)))

    def _take_prior(self, versions: tuple[float, ...]) -> None:
        """Eq. (D12a): the first Version to arrive after the timed request gives the prior."""
        assert self._version_request is not None
        for t_v in versions:
            if t_v > self._version_request:
                prior = t_v - self._version_request
                self._version_request, self._version_requests = None, 0
                self._round_trips += self.round_trip.prior(prior)
                self._events.append(EventRecord("info", PRIOR_TEXT.format(prior * 1e3)))
                return

    def _request_version(self, t: float) -> ControlAction | None:
        """While the round trip's anchor waits for a prior (Eq. D12a): REQUEST_VERSION, timed, again
        after :data:`VERSION_REQUEST_TIMEOUT` without an answer; after
        :data:`VERSION_REQUEST_ATTEMPTS` the anchor falls back to Eq. (D12)."""
        if self._version_request is not None and t - self._version_request < VERSION_REQUEST_TIMEOUT:
            return None
        if self._version_requests >= VERSION_REQUEST_ATTEMPTS:
            self._version_request, self._version_requests = None, 0
            self._round_trips += self.round_trip.without_prior()
            self._events.append(EventRecord("warning", NO_PRIOR_TEXT))
            return None
        self._version_request = t
        self._version_requests += 1
        return _REQUEST_VERSION

    def _resume(self, t: float) -> None:
        """The operator's resume from FAULT: start over (handshake state kept)."""
        self.supervisor.resume(t)
        self._was_enabled = False
        self._disabled_sent = False
        self.t_track_start = None

    def _track(self, t: float, est: PoseEstimate, dt: float) -> _Tracked:
        """The reference at ``t`` and the controller's output (only once tracking has started)."""
        if self.t_track_start is None:
            return _Tracked(None, None, False)
        traj = self.trajectory
        duration = traj.duration
        t_act = t - self.t_track_start  # the trajectory's time when this tick's command acts (Eq. D6)
        horizon = self.horizon() if self._delay_active else 0.0
        if horizon:
            t_act += horizon
        ref = traj.sample(min(t_act, duration))
        if not est.ready:
            return _Tracked(ref, None, t_act >= duration)
        pose, prediction = Pose(est.x, est.y, est.theta), None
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
        out = self.controller.step(pose, ref, dt)
        return _Tracked(ref, out, t_act >= duration, prediction, horizon)

    def _supervise(
        self, inputs: TickInputs, est: PoseEstimate, enabled: bool, finite: bool, done: bool
    ) -> tuple[CommandMode, Transition | None]:
        """The supervisor's step; entering TRACKING from STARTING starts the trajectory clock."""
        t = inputs.t
        sup = self.supervisor
        fault_text = chassis_fault_text(self.status, self._was_enabled and sup.state is not _STARTING)
        auth_text = chassis_auth_text(self.status)
        if auth_text and not self._auth_reported:  # once per latch: an event the operator sees
            self._events.append(EventRecord("error", auth_text))
        self._auth_reported = bool(auth_text)
        mode, transition = sup.step(
            SupervisorInputs(
                t,
                inputs.handshake_ok,
                enabled,
                fault_text,
                t - self.last_telemetry,  # telemetry age
                est.ready,
                est.sigma_xy,
                est.sigma_theta,
                "gnss" in est.stale,
                finite,  # the command is finite
                done,  # the trajectory has ended
                inputs.stop_requested,
                max(abs(self.v), abs(self.w)),  # the last command's speed
                auth_text,  # the chassis' note
                self.round_trip.stats().median,
            )
        )
        if (
            transition is not None
            and transition.state is State.TRACKING
            and transition.previous is State.STARTING
        ):
            self.t_track_start = t
            self.controller.reset()
        return mode, transition

    def _command(self, mode: CommandMode, tracked: _Tracked, finite: bool, dt: float) -> tuple[float, float]:
        """(v, w) to send: the limited controller output, a limited ramp to rest, or zero."""
        out = tracked.out
        if mode is _TRACK and out is not None and finite:
            scale = self.supervisor.speed_scale
            lim = limit_command(out.v * scale, out.w * scale, self.v, self.w, dt, self.limits)
            self.controller.applied(lim.v, lim.w)  # the limiter's verdict: limited loops hold (anti-windup)
            return lim.v, lim.w
        if mode is _RAMP:
            lim = limit_command(0.0, 0.0, self.v, self.w, dt, self.limits)
            return lim.v, lim.w
        return 0.0, 0.0

    def _control_action(
        self, t: float, handshake_ok: bool, estimate_ready: bool, enabled: bool
    ) -> ControlAction | None:
        """ENABLE (or CLEAR_FAULTS first) while starting, retried every ``enable_retry`` [s];
        DISABLE once when the supervisor has finished."""
        sup = self.supervisor
        if sup.state is _STARTING and handshake_ok and estimate_ready and not enabled:
            if t - self._last_enable >= self.enable_retry:
                self._last_enable = t
                if self.status is not None and self.status.faults:
                    return ControlAction.CLEAR_FAULTS
                return ControlAction.ENABLE
        elif sup.finished and not self._disabled_sent:
            self._disabled_sent = True
            return ControlAction.DISABLE
        return None


def tick_output(
    v: float,
    w: float,
    control: ControlAction | None,
    state: State,
    transition: Transition | None,
    est: PoseEstimate,
    tracked: _Tracked,
    fixes: tuple[GnssFix, ...],
    events: tuple[EventRecord, ...] = (),
    round_trips: tuple[RoundTripRecord, ...] = (),
    delay: DelayRecord | None = None,
) -> TickOutput:
    """The tick's output with its log records (built here, serialised only when written)."""
    ref, out = tracked.ref, tracked.out
    tracking = sliding = None
    if out is not None and ref is not None:  # (a command is only computed against a reference)
        d = out.diagnostics
        cross, along = path_errors(d.x_e, d.y_e, ref.theta)
        tracking = TrackingRecord(ref.x, ref.y, ref.theta, d.x_e, d.y_e, d.theta_e, cross, along)
        sliding = SlidingRecord(d.s1, d.s2, d.s3, d.p1, d.p2, d.p3, d.theta_d, d.dtheta_d)
    return TickOutput(
        v,
        w,
        control,
        state,
        transition,
        est,
        CommandRecord(v, w, out.v, out.w) if out is not None else CommandRecord(v, w, 0.0, 0.0),
        EstimateQualityRecord(est.sigma_xy, est.sigma_theta, est.ready, est.stale, est.rejections),
        EstimateStateRecord(est.x, est.y, est.theta, est.v, est.w, est.gyro_bias),
        SupervisorStateRecord(transition.state.value, transition.reason) if transition is not None else None,
        ReferenceRecord(ref.x, ref.y, ref.theta, ref.vx, ref.vy) if ref is not None else None,
        tracking,
        sliding,
        fixes,
        events,
        round_trips,
        delay,
    )


def _delay_record(tracked: _Tracked, counter: int) -> DelayRecord | None:
    p = tracked.prediction
    if p is None:
        return None
    return DelayRecord(tracked.horizon, p.x, p.y, p.theta, p.v, p.w, counter)


def path_errors(x_e: float, y_e: float, theta_ref: float) -> tuple[float, float]:
    """The position error in the reference point's own frame: (cross-track, along-track) [m].

    Cross-track is the signed lateral offset, left of the reference heading positive; along-track is
    the offset ahead of the reference point. docs/CONTROL_LAW.md section 10 asks for both on the robot.
    """
    c, s = math.cos(theta_ref), math.sin(theta_ref)
    return -s * x_e + c * y_e, c * x_e + s * y_e
