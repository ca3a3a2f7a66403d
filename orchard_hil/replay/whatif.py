"""``orchard-hil replay SESSION --what-if OTHER.toml``: what another config would have done, closed loop.

The open-loop ``--rerun`` feeds the logged measurements to a new controller: the robot's motion is
the recorded one, so it shows what would have been commanded, never how the robot would have
tracked. The what-if closes the loop instead, on a twin of the session:

- the chassis: an identified chassis table (``--chassis chassis.toml``, the table ``orchard-hil
  identify --out`` writes, or one fitted from the session itself);
- the host: the real tick (``orchard_hil.run.main.build_tick``) with the logged config, then with
  OTHER, on the closed-loop runner of :mod:`orchard_hil.twin` (simulated clock, wire codec);
- the session itself: its trajectory and start pose, its sensors' rates and noise (GNSS position
  and heading noise and gyro and accelerometer noise measured from the log, gyro bias at rest), and
  its residual disturbance: the yaw rate the chassis model does not explain (gyro against the model's
  yaw rate of the measured wheel speeds), low-passed and put back on the twin's yaw rate at the same
  session times.

Three columns: the logged run, the twin with the logged config (its difference from the logged run
is the twin's own error, printed as such) and the twin with OTHER. Each twin figure is the median
over ``[twin] seeds`` noise realisations (:func:`median_scores` says why); the range over them is
printed too, since one logged run is one realisation.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from emulator.config import EmulatorConfig, with_chassis_file
from orchard_hil.config import HostConfig, host_config_from_dict, load_host_config
from orchard_hil.errors import OrchardHilError
from orchard_hil.estimation import GnssInput
from orchard_hil.estimation.geodesy import Datum, LocalFrame
from orchard_hil.estimation.observations import GnssCourse, GnssFix, GnssHeading
from orchard_hil.log import Session, read_session
from orchard_hil.log.records import TrackingRecord
from orchard_hil.run.check import session_t0_ns
from orchard_hil.run.tick import TickInputs
from orchard_hil.trajectory import make_trajectory
from orchard_hil.trajectory.base import Trajectory
from orchard_hil.twin.config import TwinConfig
from orchard_hil.twin.runner import ClosedLoopRun, RunOptions, TwinError, closed_loop
from orchard_hil.twin.statistics import (
    HeadingPhases,
    TrackingScores,
    heading_phases,
    lowpass,
    model_yaw_rate,
    rms,
    sample_rate,
    speed_residual,
    stop_ramp_start,
    tracking_scores,
    white_noise_std,
    yaw_rate_residual,
)
from protocols.configfile import ConfigError

#: states in which the robot tracks (the scored phase runs from the first to the first stop)
_TRACKING = ("tracking", "degraded")
_ENDED = ("stopping", "stopped", "fault")


@dataclass(frozen=True)
class SessionSignals:
    """The measurements a session's ticks consumed (``/tick/inputs``), as arrays in session seconds."""

    tick_t: np.ndarray
    odo_t: np.ndarray
    v_left: np.ndarray
    v_right: np.ndarray
    imu_t: np.ndarray
    yaw_rate: np.ndarray
    accel_x: np.ndarray
    status_t: np.ndarray
    gnss_chunks: list[tuple[float, bytes]]


@dataclass(frozen=True)
class SessionStatistics:
    """What the twin takes from the session besides its config (see the module docstring)."""

    duration: float  # [s] session time of the last tick
    tracking: tuple[float, float]  # [s] first tracking tick, first stop
    start_pose: tuple[float, float, float]  # x, y [m], theta [rad] in the session's ENU frame
    datum: tuple[float, float, float]  # lat, lon [deg], alt [m] of that frame
    odometry_rate: float  # [Hz]
    imu_rate: float  # [Hz]
    status_rate: float  # [Hz]
    gnss_rate: float  # [Hz]
    gnss_sigma: float  # [m] position noise per axis, measured from the fixes
    gnss_sigma_reported: float  # [m] the receiver's own (GST) figure, mean; NaN without GST
    fix_quality: int  # GGA quality most fixes had
    heading: bool  # the receiver sent a heading (HDT)
    heading_sigma: float  # [rad] measured heading noise
    gyro_noise: float  # [rad/s] white noise per sample
    gyro_bias: float  # [rad/s] mean at rest before tracking (0 when the log has no rest)
    accel_noise: float  # [m/s^2] white noise per sample (forward axis)
    residual_t: np.ndarray = field(repr=False)  # [s] uniform grid of the residual put back
    residual: np.ndarray = field(repr=False)  # [rad/s] low-passed yaw-rate residual
    residual_rms: float = 0.0  # [rad/s] over the tracking phase
    speed_residual_t: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # [s] grid
    speed_residual: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # [m/s] low-passed
    speed_residual_rms: float = 0.0  # [m/s] over the tracking phase (0: no speed over ground logged)
    tick_periods: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # [s] per tick
    link_latency: float = 0.0  # [s] the link's delay added to the chassis table's (see measure_link)
    link_note: str = ""  # how link_latency was found

    def summary(self) -> dict[str, float | int | bool | list[float]]:
        return {
            "duration": self.duration,
            "tracking": list(self.tracking),
            "start_pose": list(self.start_pose),
            "datum": list(self.datum),
            "odometry_rate": self.odometry_rate,
            "imu_rate": self.imu_rate,
            "status_rate": self.status_rate,
            "gnss_rate": self.gnss_rate,
            "gnss_sigma": self.gnss_sigma,
            "gnss_sigma_reported": self.gnss_sigma_reported,
            "fix_quality": self.fix_quality,
            "heading": self.heading,
            "heading_sigma": self.heading_sigma,
            "gyro_noise": self.gyro_noise,
            "gyro_bias": self.gyro_bias,
            "accel_noise": self.accel_noise,
            "residual_rms": self.residual_rms,
            "speed_residual_rms": self.speed_residual_rms,
            "host_stalls": self.stalls,
            "link_latency": self.link_latency,
        }

    @property
    def stalls(self) -> int:
        """Tick intervals of the session longer than 1.5 nominal periods (its host's stalls)."""
        p = self.tick_periods
        return int(np.sum(p > 1.5 * np.median(p))) if p.size else 0


@dataclass(frozen=True)
class TwinColumn:
    """One twin column: the config it ran, the mean scores over its seeds and each seed's."""

    label: str
    config_source: str
    scores: TrackingScores
    per_seed: list[TrackingScores]
    ended: list[str]  # the supervisor's final reason per seed
    phases: list[HeadingPhases] = field(default_factory=list)  # where each seed's heading RMS comes from


@dataclass(frozen=True)
class WhatIfReport:
    session: Path
    chassis_source: str
    statistics: SessionStatistics
    logged: TrackingScores
    twin_logged: TwinColumn
    twin_other: TwinColumn
    notes: list[str]


# -- reading the session ---------------------------------------------------------------------------


def session_signals(session: Session) -> SessionSignals:
    """The measurements of every logged tick, in the order the ticks consumed them."""
    tick_t: list[float] = []
    odo: list[list[float]] = []
    imu: list[list[float]] = []
    status_t: list[float] = []
    chunks: list[tuple[float, bytes]] = []
    for m in session.iter_messages("/tick/inputs"):
        try:
            inputs = TickInputs.from_json(m.payload)  # either form of /tick/inputs
            tick_t.append(float(inputs.t))
            odo.extend([s.t, s.v_left, s.v_right] for s in inputs.odometry)
            imu.extend([s.t, s.yaw_rate, s.accel_x, s.accel_y] for s in inputs.imu)
            status_t.extend(float(s.t) for s in inputs.status)
            chunks.extend((float(s.t), s.data) for s in inputs.gnss)
        except (KeyError, TypeError, IndexError, ValueError) as err:
            raise TwinError(f"{session.path}: a /tick/inputs message is malformed ({err})") from None
    o = np.array(odo, dtype=np.float64).reshape(-1, 3)
    i = np.array(imu, dtype=np.float64).reshape(-1, 4)
    return SessionSignals(
        tick_t=np.array(tick_t),
        odo_t=o[:, 0],
        v_left=o[:, 1],
        v_right=o[:, 2],
        imu_t=i[:, 0],
        yaw_rate=i[:, 1],
        accel_x=i[:, 2],
        status_t=np.array(status_t),
        gnss_chunks=chunks,
    )


def tracking_phase(transitions: list[tuple[float, str]]) -> tuple[float, float] | None:
    """(first tracking, first stop after it) [s] of (t, state) transitions; None if it never tracked.
    Without a stop the phase runs to +inf (the caller clips it)."""
    start = None
    for t, state in transitions:
        if state in _TRACKING and start is None:
            start = t
        elif state in _ENDED and start is not None:
            return start, t
    return None if start is None else (start, math.inf)


def _transitions(session: Session) -> list[tuple[float, str]]:
    t0 = session_t0_ns(session)
    return [
        ((m.t_ns - t0) / 1e9, str(m.payload.get("state"))) for m in session.iter_messages("/supervisor/state")
    ]


def logged_scores(session: Session, window: tuple[float, float], goal: tuple[float, float]) -> TrackingScores:
    """The logged run's figures over ``window``: the host's own cross-track and heading errors."""
    t0 = session_t0_ns(session)
    t, xt, he = [], [], []
    for m in session.iter_messages("/control/tracking"):
        t.append((m.t_ns - t0) / 1e9)
        xt.append(_num(m.payload.get("cross_track")))
        he.append(_num(m.payload.get("theta_e")))
    est = [m.payload for m in session.iter_messages("/estimate/state")]
    final = (
        math.hypot(_num(est[-1].get("x")) - goal[0], _num(est[-1].get("y")) - goal[1]) if est else math.nan
    )
    return tracking_scores(t, xt, he, window, final_error=final)


def _num(value: Any) -> float:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def session_statistics(
    session: Session,
    signals: SessionSignals,
    cfg: HostConfig,
    twin: TwinConfig,
    *,
    track_width: float,
    track_width_factor: float,
    turn_slip: float,
    gyro_scale: float,
    telemetry_latency: float = 0.0,
) -> SessionStatistics:
    """Measure what the twin needs from the session (see :class:`SessionStatistics`)."""
    path = session.path
    if signals.tick_t.size == 0:
        raise TwinError(f"{path}: no /tick/inputs channel: only sessions of 'orchard-hil run' can be twinned")
    if signals.imu_t.size < 20 or signals.odo_t.size < 20:
        raise TwinError(f"{path}: too few IMU or odometry samples in the log to twin the session")
    phase = tracking_phase(_transitions(session))
    if phase is None:
        raise TwinError(f"{path}: the robot never tracked in this session; nothing to twin")
    duration = float(signals.tick_t[-1])
    start, end = phase[0], min(phase[1], duration)
    if end - start - cfg.check.transient < twin.min_tracking:
        raise TwinError(
            f"{path}: tracked {end - start:.1f} s, less than the {cfg.check.transient:g} s transient "
            f"+ {twin.min_tracking:g} s the twin needs to score"
        )
    # the frame: the estimator's configured datum, else the first fix (as the estimator takes it)
    fixes: list[GnssFix] = []
    headings: list[GnssHeading] = []
    courses: list[GnssCourse] = []
    gnss = GnssInput(cfg.estimator.gnss)
    for t, data in signals.gnss_chunks:
        for obs in gnss.feed(data, t):
            if isinstance(obs, GnssFix):
                fixes.append(obs)
            elif isinstance(obs, GnssHeading):
                headings.append(obs)
            elif isinstance(obs, GnssCourse):
                courses.append(obs)
    if len(fixes) < 10:
        raise TwinError(f"{path}: fewer than 10 GNSS fixes in the log; the twin needs the receiver's figures")
    d = cfg.estimator.datum
    if d.mode == "config" and d.lat is not None and d.lon is not None:
        datum = (d.lat, d.lon, d.alt)
    else:
        f0 = next((f for f in fixes if d.mode != "first_rtk_fixed" or f.quality == 4), fixes[0])
        datum = (f0.lat, f0.lon, f0.alt if math.isfinite(f0.alt) else 0.0)
    frame = LocalFrame(Datum(*datum))
    enu = np.array(
        [frame.to_enu(f.lat, f.lon, f.alt if math.isfinite(f.alt) else datum[2])[:2] for f in fixes]
    )
    gnss_sigma = float(np.nanmean([white_noise_std(enu[:, 0]), white_noise_std(enu[:, 1])]))
    gst = [f.sigma_east for f in fixes if f.sigma_east is not None]
    qualities = [int(f.quality) for f in fixes]
    quality = max(set(qualities), key=qualities.count)
    heading_sigma = heading_noise_std(signals, headings) if len(headings) >= 10 else 0.0
    # the start pose: the estimate at the first tracking tick
    t0 = session_t0_ns(session)
    pose = None
    for m in session.iter_messages("/estimate/state"):
        if (m.t_ns - t0) / 1e9 >= start - 1e-9:
            p = m.payload
            pose = (_num(p.get("x")), _num(p.get("y")), _num(p.get("theta")))
            break
    if pose is None or not all(math.isfinite(v) for v in pose):
        raise TwinError(f"{path}: no finite pose estimate at the start of tracking")
    # gyro: bias at rest before tracking, white noise, the residual of the chassis model
    rest = (signals.imu_t < start) & (signals.imu_t > signals.imu_t[0] + 0.05)
    bias = float(np.median(signals.yaw_rate[rest])) if rest.sum() >= 10 else 0.0
    model_w = model_yaw_rate(signals.v_left, signals.v_right, track_width, track_width_factor, turn_slip)
    residual = yaw_rate_residual(
        signals.imu_t, signals.yaw_rate, signals.odo_t, model_w, scale=gyro_scale, bias=bias
    )
    grid, smooth = lowpass(signals.imu_t, residual, twin.residual_cutoff)
    in_phase = (grid >= start) & (grid <= end)
    # speed: the receiver's speed over ground against the wheels' mean (where it gave a course)
    speed_grid, speed_smooth, speed_rms = np.zeros(0), np.zeros(0), 0.0
    if len(courses) >= 20:
        odo_rate = sample_rate(signals.odo_t)
        lag = telemetry_latency + (0.5 / odo_rate if math.isfinite(odo_rate) else 0.0)
        ct = np.array([c.t for c in courses])
        dv = speed_residual(
            ct,
            [c.speed for c in courses],
            signals.odo_t,
            0.5 * (signals.v_left + signals.v_right),
            lag=lag,
        )
        speed_grid, speed_smooth = lowpass(ct, dv, twin.speed_residual_cutoff)
        speed_rms = rms(speed_smooth[(speed_grid >= start) & (speed_grid <= end)])
    return SessionStatistics(
        duration=duration,
        tracking=(start, end),
        start_pose=pose,
        datum=datum,
        odometry_rate=sample_rate(signals.odo_t),
        imu_rate=sample_rate(signals.imu_t),
        status_rate=sample_rate(signals.status_t),
        gnss_rate=sample_rate([f.t for f in fixes]),
        gnss_sigma=gnss_sigma,
        gnss_sigma_reported=float(np.mean(gst)) if gst else math.nan,
        fix_quality=quality if quality in (1, 2, 4, 5) else 4,
        heading=len(headings) >= 10,
        heading_sigma=heading_sigma,
        gyro_noise=white_noise_std(signals.yaw_rate),
        gyro_bias=bias,
        accel_noise=white_noise_std(signals.accel_x),
        residual_t=grid,
        residual=smooth,
        residual_rms=rms(smooth[in_phase]),
        speed_residual_t=speed_grid,
        speed_residual=speed_smooth,
        speed_residual_rms=speed_rms,
        tick_periods=np.diff(signals.tick_t, prepend=0.0),
    )


def heading_noise_std(signals: SessionSignals, headings: list[GnssHeading]) -> float:
    """[rad] the white noise of the receiver's heading: of the heading less the integrated gyro (which
    follows the true turns, smoothly), so the turns' angular acceleration does not count as noise."""
    t = np.array([h.t for h in headings])
    yaw = np.unwrap([h.yaw for h in headings])
    gyro_heading = np.concatenate(([0.0], np.cumsum(np.diff(signals.imu_t) * signals.yaw_rate[1:])))
    return white_noise_std(yaw - np.interp(t, signals.imu_t, gyro_heading))


# -- the twin --------------------------------------------------------------------------------------


def _rate(value: float, default: float) -> float:
    return float(round(value)) if math.isfinite(value) and value >= 1.0 else default


def twin_emulator_config(
    stats: SessionStatistics,
    chassis: EmulatorConfig,
    *,
    residual: bool,
    seed: int,
    speed_residual: bool = False,
) -> EmulatorConfig:
    """The emulator of the twin: ``chassis`` (an emulator config with the identified chassis laid
    over it) with the session's sensor rates and noise, frame, start pose and ``seed``. With
    ``residual`` the terrain's yaw roughness and gyro vibration are off: the residual put back
    carries the session's own, and its gyro noise was measured with the vibration in it; with
    ``speed_residual`` (and a session that logged speed over ground) the speed roughness too."""
    r = dataclasses.replace
    fw = chassis.firmware
    firmware = r(
        fw,
        odometry_rate=_rate(stats.odometry_rate, fw.odometry_rate),
        imu_rate=_rate(stats.imu_rate, fw.imu_rate),
        status_rate=_rate(stats.status_rate, fw.status_rate),
    )
    imu = r(
        chassis.imu,
        yaw_rate_noise=_finite(stats.gyro_noise, chassis.imu.yaw_rate_noise),
        yaw_rate_bias=stats.gyro_bias,
        accel_noise=_finite(stats.accel_noise, chassis.imu.accel_noise),
    )
    gnss = r(
        chassis.gnss,
        rate=_rate(stats.gnss_rate, chassis.gnss.rate),
        sigma_horizontal=_finite(stats.gnss_sigma, chassis.gnss.sigma_horizontal),
        sigma_heading=_finite(stats.heading_sigma, chassis.gnss.sigma_heading),
        heading=stats.heading,
        fix_quality=stats.fix_quality,  # one of 1, 2, 4, 5 (checked above)
    )
    lat, lon, alt = stats.datum
    x, y, theta = stats.start_pose
    out = r(
        chassis,
        firmware=firmware,
        imu=imu,
        gnss=gnss,
        datum=r(chassis.datum, lat=lat, lon=lon, alt=alt),
        initial_pose=r(chassis.initial_pose, x=x, y=y, theta=theta),
        disturbance=r(chassis.disturbance, amplitude=0.0),
        seed=seed,
    )
    if stats.link_latency > 0.0:
        out = r(out, chassis=r(out.chassis, command_latency=out.chassis.command_latency + stats.link_latency))
    terrain = getattr(out, "terrain", None)
    if residual and terrain is not None:
        terrain = r(terrain, yaw_rate_rms=0.0, vibration_gyro=0.0)
    if speed_residual and stats.speed_residual.size and terrain is not None:
        terrain = r(terrain, speed_rms=0.0)
    return out if terrain is None else r(out, terrain=terrain)


def _finite(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


class ResidualDisturbance:
    """d(t) [rad/s]: the session's low-passed residual, put back on the trajectory's clock.

    The twin need not start tracking when the session did (its chassis and receiver start with its
    host, a real one had run before): the residual of the session's trajectory time tau is put back
    at the twin's trajectory time tau, so the twin meets the session's disturbances where on the
    path the robot met them. Before the twin tracks (the robot at rest) it is 0; outside the session,
    0. :meth:`tracking_started` (``RunOptions.on_tracking``) gives the twin's tracking start."""

    def __init__(self, t: np.ndarray, d: np.ndarray, session_start: float) -> None:
        self._t = t
        self._d = d
        self._session_start = session_start
        self._offset: float | None = None  # [s] session time less twin time, once tracking

    def tracking_started(self, t: float) -> None:
        self._offset = self._session_start - t

    def __call__(self, t: float) -> float:
        if self._offset is None:
            return 0.0
        return float(np.interp(t + self._offset, self._t, self._d, left=0.0, right=0.0))


def _starting(disturbances: list[ResidualDisturbance]) -> Callable[[float], None]:
    """One ``RunOptions.on_tracking`` for several disturbances."""

    def start(t: float) -> None:
        for d in disturbances:
            d.tracking_started(t)

    return start


def twin_scores(run: ClosedLoopRun, transient: float) -> TrackingScores:
    """A twin run's figures as ``emulate --check`` scores a real one (true pose against the path)."""
    transitions = [(tr.t, tr.state.value) for tr in run.tick.supervisor.transitions]
    phase = tracking_phase(transitions)
    if phase is None:
        nan = math.nan
        return TrackingScores(nan, nan, nan, nan, nan, 0.0)
    start, end = phase[0], min(phase[1], run.simulated_seconds)
    t, xt, he = [], [], []
    for inputs, out in zip(run.inputs, run.outputs):
        for record in out.records:
            if isinstance(record, TrackingRecord):
                t.append(inputs.t)
                xt.append(record.cross_track)
                he.append(record.theta_e)
    truth = np.array([(p.t, p.x, p.y) for p in run.truth])
    goal = run.trajectory.sample(run.trajectory.duration)
    final = math.hypot(truth[-1, 1] - goal.x, truth[-1, 2] - goal.y)
    return tracking_scores(
        t,
        xt,
        he,
        (start + transient, end),
        truth_t=truth[:, 0],
        truth_xy=truth[:, 1:],
        path=run.trajectory.path_points(0.05),
        final_error=final,
    )


def trajectory_stop(trajectory: Trajectory, step: float = 0.01) -> float:
    """The trajectory time [s] its final deceleration to rest begins (:func:`stop_ramp_start`)."""
    t = np.arange(0.0, trajectory.duration + step / 2, step)
    return stop_ramp_start(t, [trajectory.sample(float(x)).v for x in t])


def twin_heading_phases(run: ClosedLoopRun, transient: float) -> HeadingPhases:
    """Where a twin run's heading error RMS comes from, over ``emulate --check``'s window."""
    phase = tracking_phase([(tr.t, tr.state.value) for tr in run.tick.supervisor.transitions])
    if phase is None:
        return HeadingPhases(math.nan, math.nan, False)
    t, he = [], []
    for inputs, out in zip(run.inputs, run.outputs):
        for record in out.records:
            if isinstance(record, TrackingRecord):
                t.append(inputs.t)
                he.append(record.theta_e)
    end = min(phase[1], run.simulated_seconds)
    return heading_phases(t, he, (phase[0] + transient, end), phase[0] + trajectory_stop(run.trajectory))


def logged_heading_phases(session: Session, trajectory: Trajectory, transient: float) -> HeadingPhases:
    """Where a logged run's heading error RMS (the host's ``theta_e``) comes from."""
    phase = tracking_phase(_transitions(session))
    if phase is None:
        return HeadingPhases(math.nan, math.nan, False)
    t0 = session_t0_ns(session)
    t, he = [], []
    for m in session.iter_messages("/control/tracking"):
        t.append((m.t_ns - t0) / 1e9)
        he.append(_num(m.payload.get("theta_e")))
    end = min(phase[1], t[-1]) if t else phase[1]
    return heading_phases(t, he, (phase[0] + transient, end), phase[0] + trajectory_stop(trajectory))


def median_scores(scores: list[TrackingScores]) -> TrackingScores:
    """Each figure's median over runs. The median, not the mean: a figure such as the heading RMS is
    heavy-tailed over noise realisations (a run that stops just past its goal turns round at the end,
    and theta_e of ~pi for a few ticks dominates its RMS), and one such run would move a mean of a
    few far more than the config does."""
    return TrackingScores(
        *(float(np.median([getattr(s, f.name) for s in scores])) for f in dataclasses.fields(TrackingScores))
    )


def score_range(scores: list[TrackingScores], name: str) -> tuple[float, float]:
    """(min, max) of one figure over runs."""
    values = [getattr(s, name) for s in scores]
    return float(np.min(values)), float(np.max(values))


def run_twin(
    host: HostConfig,
    emu: EmulatorConfig,
    stats: SessionStatistics,
    twin: TwinConfig,
    *,
    label: str,
    source: str,
    base_dir: Path | None,
) -> TwinColumn:
    """The twin of the session with ``host``, once per seed; the mean of the figures."""
    per_seed: list[TrackingScores] = []
    ended: list[str] = []
    phases: list[HeadingPhases] = []
    periods = tuple(stats.tick_periods.tolist()) if twin.host_timing else None
    tick_times = np.cumsum(stats.tick_periods)
    tracking_tick = int(np.searchsorted(tick_times, stats.tracking[0] - 1e-6))
    for seed in range(1, twin.seeds + 1):
        world = twin_emulator_config(
            stats, emu, residual=twin.residual, speed_residual=twin.speed_residual, seed=seed
        )
        yaw = ResidualDisturbance(stats.residual_t, stats.residual, stats.tracking[0])
        speed = ResidualDisturbance(stats.speed_residual_t, stats.speed_residual, stats.tracking[0])
        aligned = [d for d, on in ((yaw, twin.residual), (speed, twin.speed_residual)) if on]
        run = closed_loop(
            host,
            world,
            RunOptions(
                duration=stats.duration + twin.margin,
                command_delay=twin.command_delay,
                yaw_disturbance=yaw if twin.residual else None,
                speed_disturbance=speed if twin.speed_residual and stats.speed_residual.size else None,
                tick_periods=periods,
                tracking_tick=tracking_tick if periods is not None and tick_times.size else None,
                on_tracking=_starting(aligned),
            ),
            base_dir=base_dir,
        )
        per_seed.append(twin_scores(run, host.check.transient))
        phases.append(twin_heading_phases(run, host.check.transient))
        ended.append(f"{run.final_state.value} ({run.final_reason})")
    return TwinColumn(label, source, median_scores(per_seed), per_seed, ended, phases)


def _identification(session: Session) -> tuple[Any, float]:
    """``orchard-hil identify``'s fit of the session (``orchard_hil/cli/identify.py``'s steps) and
    the track width it used; TwinError when this build has no identify."""
    if importlib.util.find_spec("orchard_hil.identify") is None:
        raise TwinError(
            "no --chassis given, and this build cannot identify a chassis from the session: "
            "give --chassis chassis.toml"
        )
    pipeline = importlib.import_module("orchard_hil.identify.pipeline")
    data = importlib.import_module("orchard_hil.identify.session").read_session_data(session)
    return pipeline.identify(data), float(data.track_width)


def chassis_emulator(
    session: Session, chassis_path: Path | None, identification: Any = None
) -> tuple[EmulatorConfig, str]:
    """The twin's chassis: the table at ``chassis_path`` over the emulator defaults, or one
    identified from the session itself (``identification``, or fitted here)."""
    base = EmulatorConfig()
    if chassis_path is not None:
        try:
            return with_chassis_file(base, chassis_path), str(chassis_path)
        except ConfigError as err:
            raise TwinError(str(err)) from None
    if identification is None:
        identification = _identification(session)
    result, track_width = identification
    # the chassis file identify --out would write, laid over the defaults as --chassis would be
    report = importlib.import_module("orchard_hil.identify.report")
    text = report.chassis_file(result, track_width, session.path.name)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "identified.toml"
        path.write_text(text)
        try:
            return with_chassis_file(base, path), "identified from the session"
        except ConfigError as err:
            raise TwinError(f"the chassis identified from {session.path}: {err}") from None


def link_latency(emu: EmulatorConfig, result: Any) -> tuple[float, str]:
    """[s] the delay of the link between host and chassis that a chassis table does not hold: the
    host-seen delay identify measured on the session (forward + return, the link's transport and
    the host's compute before it sends included) less the table's command and telemetry latency and
    its mean dead time; 0 when the fit did not determine the delay or the table already holds more.
    (The twin itself adds none: identify on a twin's own log gives the table's delay to 0.1 ms.)"""
    estimate = next((e for e in result.estimates if e.name == "latency"), None)
    c = emu.chassis
    table = (
        c.command_latency
        + c.telemetry_latency
        + 0.5 * (c.drive("left").dead_time + c.drive("right").dead_time)
    )
    if estimate is None or not estimate.identifiable or not math.isfinite(estimate.value):
        return 0.0, "the session does not determine its delay: no link delay added"
    extra = estimate.value - table
    text = (
        f"host-seen delay {1e3 * estimate.value:.1f} ms (95 % interval +-{1e3 * estimate.half_width:.1f}), "
        f"the chassis table's {1e3 * table:.1f} ms"
    )
    if extra <= 0.0:
        return 0.0, text + ": no link delay added"
    return extra, text + f": {1e3 * extra:.1f} ms of link delay added to command_latency"


def what_if(
    session_path: Path, other_path: Path, *, chassis_path: Path | None = None, progress: bool = False
) -> WhatIfReport:
    """The closed-loop what-if of ``other_path``'s config on the session at ``session_path``."""
    session = read_session(session_path, progress=progress)
    resolved = session.config
    if not resolved:
        raise TwinError(f"{session_path}: no resolved config in the metadata; the session cannot be twinned")
    try:
        logged_cfg = host_config_from_dict(resolved, f"{session_path} (logged config)")
    except ConfigError as err:
        raise TwinError(str(err)) from None
    other_cfg, _ = load_host_config(other_path)
    twin = other_cfg.twin
    notes: list[str] = []
    if other_cfg.trajectory != logged_cfg.trajectory:
        notes.append(f"{other_path} names another trajectory: the twin runs the session's")
        other_cfg = dataclasses.replace(other_cfg, trajectory=logged_cfg.trajectory)
    if other_cfg.estimator.datum != logged_cfg.estimator.datum:
        notes.append(f"{other_path} names another datum: the twin uses the session's frame")
        other_cfg = dataclasses.replace(
            other_cfg, estimator=dataclasses.replace(other_cfg.estimator, datum=logged_cfg.estimator.datum)
        )
    identification = None
    link_failed = ""
    if chassis_path is None:
        identification = _identification(session)
    elif twin.measure_link and importlib.util.find_spec("orchard_hil.identify"):
        try:
            identification = _identification(session)
        except OrchardHilError as err:  # the twin runs on the given table; only the link is unknown
            link_failed = f"the link delay was not measured (identify: {err}): none added"
    emu, chassis_source = chassis_emulator(session, chassis_path, identification)
    chassis = emu.chassis
    signals = session_signals(session)
    stats = session_statistics(
        session,
        signals,
        logged_cfg,
        twin,
        track_width=chassis.track_width,
        track_width_factor=getattr(chassis, "track_width_factor", 1.0),
        turn_slip=chassis.turn_slip,
        gyro_scale=getattr(emu.imu, "yaw_rate_scale", 1.0),
        telemetry_latency=chassis.telemetry_latency,
    )
    if chassis_path is not None and twin.measure_link and identification is not None:
        extra, how = link_latency(emu, identification[0])
        stats = dataclasses.replace(stats, link_latency=extra, link_note=how)
    elif link_failed:
        stats = dataclasses.replace(stats, link_note=link_failed)
    trajectory = make_trajectory(logged_cfg.trajectory, None)
    goal = trajectory.sample(trajectory.duration)
    start, end = stats.tracking
    logged = logged_scores(session, (start + logged_cfg.check.transient, end), (goal.x, goal.y))
    if session.truncated:
        notes.append(f"the session log was cut short ({session.problem}): twinned up to the cut")
    twin_logged = run_twin(
        logged_cfg,
        emu,
        stats,
        twin,
        label="twin, logged config",
        source="the session's own config",
        base_dir=None,
    )
    twin_other = run_twin(
        other_cfg,
        emu,
        stats,
        twin,
        label=f"twin, {other_path.name}",
        source=str(other_path),
        base_dir=other_path.parent,
    )
    return WhatIfReport(session_path, chassis_source, stats, logged, twin_logged, twin_other, notes)


# -- output ----------------------------------------------------------------------------------------

ROWS = (
    ("cross_track_rms", "cross-track RMS, host estimate [m]"),
    ("heading_rms", "heading error RMS [rad]"),
    ("true_cross_track_rms", "true cross-track RMS [m]"),
    ("true_cross_track_max", "true cross-track max [m]"),
    ("final_position_error", "final position error [m]"),
    ("tracked", "scored tracking [s]"),
)


def _cell(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.4f}"


def _range(r: tuple[float, float]) -> str:
    return "n/a" if not all(math.isfinite(v) for v in r) else f"{r[0]:.3f}-{r[1]:.3f}"


def _pct(a: float, b: float) -> str:
    if not (math.isfinite(a) and math.isfinite(b)) or a == 0:
        return "n/a"
    return f"{100.0 * (b - a) / abs(a):+.1f} %"


def format_whatif(report: WhatIfReport) -> str:
    s = report.statistics
    a, b = report.twin_logged, report.twin_other
    lines = [
        f"what-if on {report.session}: closed loop on a twin (chassis {report.chassis_source}, "
        f"{len(a.per_seed)} noise seeds each, medians)",
        f"  session: {s.duration:.1f} s, tracking {s.tracking[0]:.2f}-{s.tracking[1]:.2f} s; start pose "
        f"({s.start_pose[0]:.3f}, {s.start_pose[1]:.3f}) m, {s.start_pose[2]:.3f} rad",
        f"  measured: GNSS {s.gnss_rate:.0f} Hz sigma {s.gnss_sigma:.4f} m (receiver says "
        f"{_cell(s.gnss_sigma_reported)}), heading "
        + (f"sigma {s.heading_sigma:.4f} rad" if s.heading else "none")
        + f"; gyro noise {s.gyro_noise:.4f} rad/s, bias {s.gyro_bias:+.4f} rad/s; "
        f"odometry {s.odometry_rate:.0f} Hz, IMU {s.imu_rate:.0f} Hz",
        (
            f"  residual disturbance put back on the trajectory's clock: yaw rate RMS {s.residual_rms:.4f} "
            f"rad/s, speed RMS {s.speed_residual_rms:.4f} m/s over tracking"
            + ("" if s.speed_residual.size else " (no speed over ground in the log)")
        )
        if len(s.residual)
        else "  no residual put back",
        f"  host timing: the session's {s.tick_periods.size} tick intervals "
        f"({s.stalls} stalls over 1.5 periods)" + (f"; link: {s.link_note}" if s.link_note else ""),
        "",
    ]
    labels = ("logged", a.label, b.label)
    width = max(len(n) for _, n in ROWS) + 2
    cw = max(14, *(len(x) + 2 for x in labels))
    lines.append(f"{'':<{width}}" + "".join(f"{x:>{cw}}" for x in labels))
    for key, name in ROWS:
        vals = (getattr(report.logged, key), getattr(a.scores, key), getattr(b.scores, key))
        lines.append(f"{name:<{width}}" + "".join(f"{_cell(v):>{cw}}" for v in vals))
    for key in ("cross_track_rms", "heading_rms", "true_cross_track_rms"):
        name = "  range over seeds, " + dict(ROWS)[key].split(",")[0].split(" [")[0]
        cells = ["", *(_range(score_range(c.per_seed, key)) for c in (a, b))]
        lines.append(f"{name:<{width}}" + "".join(f"{x:>{cw}}" for x in cells))
    lines.append("")
    lines.append("model error (twin with the logged config against the logged run, host-estimate figures):")
    for key in ("cross_track_rms", "heading_rms"):
        name = dict(ROWS)[key]
        lo, hi = score_range(a.per_seed, key)
        logged_value = getattr(report.logged, key)
        inside = "inside" if lo <= logged_value <= hi else "outside"
        lines.append(
            f"  {name:<{width}}{_pct(logged_value, getattr(a.scores, key)):>12}"
            f"   (logged value {inside} the twin's range over seeds)"
        )
    lines.append(f"predicted change with {report.twin_other.config_source} (twin against twin):")
    for key in ("cross_track_rms", "heading_rms", "true_cross_track_rms"):
        name = dict(ROWS)[key]
        lines.append(f"  {name:<{width}}{_pct(getattr(a.scores, key), getattr(b.scores, key)):>12}")
    if a.phases and b.phases:
        lines.append(
            "each figure is one draw of a distribution over noise (and, on a robot, timing): where the "
            "heading RMS comes from, per seed"
        )
        for col in (a, b):
            cruise = [p.cruise_rms for p in col.phases]
            turned = sum(p.reversed for p in col.phases)
            share = 100 * float(np.median([p.stop_share for p in col.phases]))
            lines.append(
                f"  {col.label}: the reference turned round at the end in {turned} of {len(col.phases)} "
                f"seeds; heading RMS before the final deceleration {float(np.median(cruise)):.4f} rad "
                f"[{min(cruise):.4f}-{max(cruise):.4f}]; the deceleration's share of the squared heading "
                f"error: median {share:.0f} %"
            )
    for col in (a, b):
        if any("fault" in e for e in col.ended):
            lines.append(f"note: {col.label} ended in fault on some seeds: {'; '.join(col.ended)}")
    lines += [f"note: {n}" for n in report.notes]
    return "\n".join(lines)


def _scores_json(s: TrackingScores) -> dict[str, float | None]:
    return {k: (v if math.isfinite(v) else None) for k, v in dataclasses.asdict(s).items()}


def whatif_json(report: WhatIfReport) -> dict[str, Any]:
    def column(c: TwinColumn) -> dict[str, Any]:
        return {
            "label": c.label,
            "config": c.config_source,
            "scores": _scores_json(c.scores),
            "per_seed": [_scores_json(s) for s in c.per_seed],
            "ended": c.ended,
            "heading_phases": [
                {
                    "cruise_heading_rms": p.cruise_rms if math.isfinite(p.cruise_rms) else None,
                    "stop_share": p.stop_share if math.isfinite(p.stop_share) else None,
                    "reversed": p.reversed,
                }
                for p in c.phases
            ],
        }

    stats = {
        k: (v if not isinstance(v, float) or math.isfinite(v) else None)
        for k, v in report.statistics.summary().items()
    }
    return {
        "session": str(report.session),
        "chassis": report.chassis_source,
        "closed_loop": True,
        "statistics": stats,
        "logged": _scores_json(report.logged),
        "twin_logged_config": column(report.twin_logged),
        "twin_other_config": column(report.twin_other),
        "model_error": {
            k: _pct(getattr(report.logged, k), getattr(report.twin_logged.scores, k))
            for k in ("cross_track_rms", "heading_rms")
        },
        "notes": report.notes,
    }


__all__ = [
    "ResidualDisturbance",
    "SessionSignals",
    "SessionStatistics",
    "TwinColumn",
    "WhatIfReport",
    "format_whatif",
    "logged_scores",
    "run_twin",
    "session_signals",
    "session_statistics",
    "tracking_phase",
    "twin_emulator_config",
    "twin_scores",
    "what_if",
    "whatif_json",
]
