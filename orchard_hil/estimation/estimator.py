"""The pose estimator: sensors in, a pose with its quality out. Pure: every time is passed in.

Each ``update_*`` first predicts the filter to the measurement's time (dead reckoning through
any gap, in steps of at most ``max_step``), then applies the measurement through its gate. A
measurement older than the filter by less than ``max_lateness`` is applied at the filter's time
(the error is its lateness times the rates, a tick at most in the live loop); an older one is
dropped and counted.

Start-up: odometry and gyro run from the first message (v, w and the gyro bias converge while the
robot stands); the pose becomes *ready* at the first usable fix for which a heading is known
(``init.heading``: a recent HDT, the configured value, or the direction of travel between fixes).

Staleness: a sensor none of whose measurements was applied within its timeout is stale. The pose
keeps being predicted and its covariance grows; ``sigma_xy`` and ``sigma_theta`` say by how much.
Only a gap with no input at all longer than ``max_gap`` (a stalled host, a clock jump) ends dead
reckoning: the filter starts again and is not ready until the next fix with a heading.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import TypeGuard

import numpy as np

from orchard_hil.control.angles import wrap as wrap_angle
from orchard_hil.estimation import models
from orchard_hil.estimation.config import EstimatorConfig
from orchard_hil.estimation.ekf import UnicycleEKF
from orchard_hil.estimation.gating import chi2_quantile
from orchard_hil.estimation.geodesy import Datum, LocalFrame, reference_from_antenna
from orchard_hil.estimation.models import THETA, V, X, Y
from orchard_hil.estimation.observations import (
    FixQuality,
    GnssCourse,
    GnssFix,
    GnssHeading,
    GnssObservation,
    RtkTransition,
)
from orchard_hil.estimation.quality import PoseEstimate, horizontal_sigma, stale_sensors

_QUALITY_RANK = {
    FixQuality.SINGLE: 0,
    FixQuality.PPS: 0,
    FixQuality.SIMULATION: 0,
    FixQuality.DGPS: 1,
    FixQuality.RTK_FLOAT: 2,
    FixQuality.RTK_FIXED: 3,
}
_MIN_RANK = {"single": 0, "dgps": 1, "rtk_float": 2, "rtk_fixed": 3}
_SAME_STEP = 1e-9  # [s] steps closer than this share one Q (floating-point jitter of tick times)
_UNKNOWN_POSITION = 1e3  # [m] prior std of x, y before the first fix (replaced at initialisation)


#: one measurement of a stacked GNSS epoch: (sensor, its z values, their variances: R is diagonal)
_Row = tuple[str, tuple[float, ...], tuple[float, ...]]
_THETA_ROW = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # H of a heading or course row (models.HEADING_H)


def _usable_sigma(sigma: float | None) -> TypeGuard[float]:
    return sigma is not None and math.isfinite(sigma) and sigma >= 0.0


class PoseEstimator:
    """EKF over [x, y, theta, v, w, gyro bias] (layout in :mod:`models`) fed by odometry, gyro and GNSS."""

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = c = config or EstimatorConfig()
        self.frame: LocalFrame | None = None
        if c.datum.mode == "config":
            assert (
                c.datum.lat is not None and c.datum.lon is not None
            )  # DatumConfig requires them in this mode
            self.frame = LocalFrame(Datum(c.datum.lat, c.datum.lon, c.datum.alt))
        self._gates = {
            "odometry": chi2_quantile(c.odometry.gate, 2),
            "gyro": chi2_quantile(c.gyro.gate, 1),
            "gnss": chi2_quantile(c.gnss.position_gate, 2),
            "gnss_heading": chi2_quantile(c.gnss.heading_gate, 1),
            "gnss_course": chi2_quantile(c.gnss.course_gate, 1),
        }
        self._timeouts = {
            "odometry": c.odometry.timeout,
            "gyro": c.gyro.timeout,
            "gnss": c.gnss.position_timeout,
            "gnss_heading": c.gnss.heading_timeout,
        }
        self._R_odometry = np.diag([c.odometry.sigma_v**2, c.odometry.sigma_w**2])
        self._R_standstill = np.diag([c.odometry.sigma_v**2, c.odometry.sigma_w_standstill**2])
        self._R_gyro = np.array([[c.gyro.sigma**2]])
        # the stacked chassis measurement (odometry rows, gyro row): its noise is block diagonal
        self._R_chassis = np.diag([c.odometry.sigma_v**2, c.odometry.sigma_w**2, c.gyro.sigma**2])
        self._R_chassis_standstill = np.diag(
            [c.odometry.sigma_v**2, c.odometry.sigma_w_standstill**2, c.gyro.sigma**2]
        )
        # The joint gate of the stacked rows (update_chassis): a joint d^2 within the tighter of the two
        # sensors' own quantiles passes both of them as the one-by-one updates would gate them.
        self._chassis_gate = min(self._gates["odometry"], self._gates["gyro"])
        # its z and h(x), written in place each cycle (filterpy copies z and reads h(x) only in update)
        self._z_chassis = np.zeros((3, 1))
        self._hx_chassis = np.zeros((3, 1))
        self._R_heading = np.array([[c.gnss.heading_sigma**2]])
        self._R_course = np.array([[c.gnss.course_sigma**2]])
        self._sigma_by_rank = (
            c.gnss.sigma_single,
            c.gnss.sigma_dgps,
            c.gnss.sigma_rtk_float,
            c.gnss.sigma_rtk_fixed,
        )
        self._lever = c.gnss.lever_arm
        self._q_rate = models.process_noise_rate(c.process)  # Q = rate * dt (models.process_noise)
        self._R_position: tuple[tuple[float, float], np.ndarray] = ((math.nan, math.nan), np.zeros((2, 2)))
        self.reset()

    def reset(self) -> None:
        """Forget everything but the configuration (and a configured datum)."""
        c = self.config
        self._ekf = UnicycleEKF()
        self._ekf.P = np.diag(
            [
                _UNKNOWN_POSITION**2,
                _UNKNOWN_POSITION**2,
                math.pi**2,
                c.init.sigma_v**2,
                c.init.sigma_w**2,
                c.gyro.initial_bias_sigma**2,
            ]
        )
        if c.datum.mode != "config":
            self.frame = None
        self._t: float | None = None
        self._ready = False
        self._q_cache: tuple[float, np.ndarray] = (
            math.inf,
            np.zeros((models.DIM, models.DIM)),
        )  # (step [s], Q)
        self._last_applied: dict[str, float] = {}
        self._last_heading: tuple[float, float] | None = None  # (t [s], robot yaw [rad]) of the last HDT
        self._anchor: tuple[float, float] | None = None  # antenna ENU [m] for the heading from motion
        self._position_rejections_in_a_row = 0
        self.rejections: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.reanchored = 0

    # ---- state -------------------------------------------------------------------------------

    @property
    def ready(self) -> bool:
        return self._ready

    @property
    def t(self) -> float | None:
        """[s] the time the filter state refers to (None before the first input)."""
        return self._t

    @property
    def state(self) -> np.ndarray:
        """A copy of the state vector (6 x 1, layout in :mod:`models`)."""
        return self._ekf.x.copy()

    @property
    def covariance(self) -> np.ndarray:
        return self._ekf.P.copy()

    def predict(self, t: float) -> None:
        """Dead-reckon the state to ``t`` [s] (no-op if ``t`` is not after the filter's time)."""
        if not math.isfinite(t):
            self.dropped["non_finite_time"] += 1
            return
        if self._t is None:
            self._t = t
            return
        dt = t - self._t
        if dt <= 0.0:
            return
        if dt > self.config.max_gap:
            self._restart(t)
            return
        cached_h, Q = self._q_cache
        if abs(dt - cached_h) <= _SAME_STEP:  # the usual case: the step of last time, Q reused
            self._ekf.predict_step(dt, Q)
        else:
            steps = max(1, math.ceil(dt / self.config.max_step - 1e-9))
            h = dt / steps
            if abs(h - cached_h) > _SAME_STEP:  # models.process_noise(h, q), its rate kept
                Q = self._q_rate * h
                self._q_cache = (h, Q)
            for _ in range(steps):
                self._ekf.predict_step(h, Q)
        self._t = t

    def _restart(self, t: float) -> None:
        """After a gap longer than ``max_gap``: dead reckoning that long means nothing; start again
        (counters and a datum taken from a fix are kept, so the frame does not move)."""
        rejections, dropped, reanchored, frame = self.rejections, self.dropped, self.reanchored, self.frame
        self.reset()
        self.rejections, self.dropped, self.reanchored, self.frame = rejections, dropped, reanchored, frame
        self.dropped["gap"] += 1
        self._t = t

    def estimate(self, t: float) -> PoseEstimate:
        """Predict to ``t`` [s] and report the pose with its quality."""
        if t != self._t:  # (the usual tick: the filter is at t after the telemetry's update)
            self.predict(t)
        ekf = self._ekf
        x, y, theta, v, w, bias = ekf.x[:, 0].tolist()
        if self._ready:
            P = ekf.P.item
            sigma_xy = horizontal_sigma(P(X, X), P(X, Y), P(Y, Y))
            sigma_theta = math.sqrt(max(0.0, P(THETA, THETA)))
        else:
            sigma_xy = sigma_theta = math.inf
        return PoseEstimate(
            t,
            x,
            y,
            theta,
            v,
            w,
            bias,
            sigma_xy,
            sigma_theta,
            self._ready,
            self.stale(t),
            dict(self.rejections),
            dict(self.dropped),
        )

    def stale(self, t: float) -> tuple[str, ...]:
        """Sensors none of whose measurements was applied within their timeout before ``t`` [s]."""
        return stale_sensors(t, self._last_applied, self._timeouts, self.config.gnss.expect_heading)

    # ---- measurements --------------------------------------------------------------------------

    def update_odometry(self, t: float, v_left: float, v_right: float) -> bool:
        """Wheel surface speeds [m/s] -> (v, w) by Eq. (1). Returns whether the measurement was applied.

        Moving, the wheels' w is poor on a skid-steer base (slip, and a heading disturbance they do not
        see) and the gyro leads; standing (both wheels stopped), w = 0 is near exact and calibrates the
        gyro bias."""
        if not (math.isfinite(v_left) and math.isfinite(v_right)):
            self.dropped["odometry_non_finite"] += 1
            return False
        if not self._begin(t):
            return False
        o = self.config.odometry
        v, w = models.wheels_to_body(v_left, v_right, o.track_width)
        standing = abs(v_left) <= o.standstill_speed and abs(v_right) <= o.standstill_speed
        R = self._R_standstill if standing else self._R_odometry
        ekf = self._ekf
        ok = ekf.gated_update(
            np.array([[v], [w]]), models.ODOMETRY_H, models.odometry_h(ekf.x), R, self._gates["odometry"]
        )
        return self._record("odometry", ok, t)

    def update_gyro(self, t: float, yaw_rate: float) -> bool:
        """Gyro yaw rate [rad/s] about +z (reads w + bias). Returns whether it was applied."""
        if not math.isfinite(yaw_rate):
            self.dropped["gyro_non_finite"] += 1
            return False
        if not self._begin(t):
            return False
        ekf = self._ekf
        ok = ekf.gated_update(
            np.array([[yaw_rate]]), models.GYRO_H, models.gyro_h(ekf.x), self._R_gyro, self._gates["gyro"]
        )
        return self._record("gyro", ok, t)

    def update_chassis(self, t: float, v_left: float, v_right: float, yaw_rate: float) -> tuple[bool, bool]:
        """Odometry and gyro of one telemetry cycle at ``t`` [s] as one stacked measurement
        z = (v, w, yaw_rate) with H = ``models.CHASSIS_H``: one filterpy update instead of two.
        Returns (odometry applied, gyro applied).

        Same verdicts as :meth:`update_odometry` then :meth:`update_gyro` at ``t``: the joint d^2
        is never below either sensor's own (marginal, and gyro-given-odometry) d^2, so a joint d^2
        within the tighter of the two gates passes both; beyond it, the two are gated and applied
        one by one as those methods do. The linear rows make the stacked update the sequential one
        (up to rounding)."""
        if not (math.isfinite(v_left) and math.isfinite(v_right) and math.isfinite(yaw_rate)):
            return self.update_odometry(t, v_left, v_right), self.update_gyro(t, yaw_rate)
        if t != self._t and not self._begin(t):  # (_begin's usual case, t at the filter's time, first)
            self._begin(t)  # the drop counted once per sensor, as the one-by-one updates count it
            return False, False
        o = self.config.odometry
        v, w = models.wheels_to_body(v_left, v_right, o.track_width)
        standing = abs(v_left) <= o.standstill_speed and abs(v_right) <= o.standstill_speed
        ekf = self._ekf
        z, hx = self._z_chassis, self._hx_chassis
        z[0, 0], z[1, 0], z[2, 0] = v, w, yaw_rate
        models.chassis_h_into(ekf.x, hx)
        if ekf.gated_update(
            z,
            models.CHASSIS_H,
            hx,
            self._R_chassis_standstill if standing else self._R_chassis,
            self._chassis_gate,
        ):  # both applied: _record's bookkeeping of an applied measurement, for the two at once
            last = self._last_applied
            if t > last.get("odometry", -math.inf):
                last["odometry"] = t
            if t > last.get("gyro", -math.inf):
                last["gyro"] = t
            return True, True
        ok_odometry = ekf.gated_update(
            np.array([[v], [w]]),
            models.ODOMETRY_H,
            models.odometry_h(ekf.x),
            self._R_standstill if standing else self._R_odometry,
            self._gates["odometry"],
        )
        ok_gyro = ekf.gated_update(
            np.array([[yaw_rate]]), models.GYRO_H, models.gyro_h(ekf.x), self._R_gyro, self._gates["gyro"]
        )
        return self._record("odometry", ok_odometry, t), self._record("gyro", ok_gyro, t)

    def update_gnss(self, t: float, observation: GnssObservation) -> bool:
        """One observation of :class:`~orchard_hil.estimation.gnss_input.GnssInput`. Returns whether it
        changed the estimate (an RTK transition is information only and returns False)."""
        if isinstance(observation, GnssFix):
            return self._fix(t, observation)
        if isinstance(observation, GnssHeading):
            return self._heading(t, observation)
        if isinstance(observation, GnssCourse):
            return self._course(t, observation)
        if isinstance(observation, RtkTransition):
            return False
        raise TypeError(f"not a GNSS observation: {observation!r}")

    def update_gnss_epoch(self, t: float, observations: Sequence[GnssObservation]) -> list[bool]:
        """The observations of one NMEA chunk at ``t`` [s] (a receiver's epoch: RMC, GGA, GST, HDT),
        each result as :meth:`update_gnss` gives it.

        Once the pose is ready, a chunk's position fix, HDT heading and RMC course go as one stacked
        measurement (angle rows wrapped) behind one joint gate at the tightest of their quantiles:
        one filterpy update instead of three. A joint d^2 within it passes each one as the
        one-by-one gates would (each one's d^2 given those before it is a part of the joint d^2);
        beyond it, or for any chunk that is not one plain epoch (not ready, no datum yet, a bad or
        dropped value, two fixes), they are applied one by one as :meth:`update_gnss` does."""
        plan = self._epoch_plan(t, observations)
        if plan is None:
            return [self.update_gnss(t, o) for o in observations]
        rows, results = plan
        z, H, hx, R, angle_rows = self._epoch_measurement(rows)

        def residual(z_: np.ndarray, hz: np.ndarray) -> np.ndarray:
            y = z_ - hz
            for a in angle_rows:
                y[a, 0] = wrap_angle(y[a, 0])
            return y

        gate = min(self._gates[row[0]] for row in rows)
        if not self._ekf.gated_update(z, H, hx, R, gate, residual):
            return [self.update_gnss(t, o) for o in observations]
        for row in rows:
            if row[0] == "gnss":
                self._position_rejections_in_a_row = 0
            self._record(row[0], True, t)
        return results

    # ---- internals -------------------------------------------------------------------------------

    def _epoch_measurement(
        self, rows: list[_Row]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[int]]:
        """z, H, h(x), R of an epoch's stacked rows at the filter's state, and the indexes of its
        angle rows: each row's values as :meth:`update_position`, :meth:`_heading` and
        :meth:`_course` form them (``models``' measurement functions on floats), one array each."""
        x = self._ekf.x
        px, py, theta, v = x.item(X), x.item(Y), x.item(THETA), x.item(V)
        forward, left = self._lever
        z: list[float] = []
        H: list[tuple[float, ...]] = []
        hx: list[float] = []
        R: list[float] = []
        angle_rows: list[int] = []
        for sensor, values, variances in rows:
            if sensor == "gnss":
                d_east, d_north = models.gnss_position_theta_column(theta, forward, left)
                H += ((1.0, 0.0, d_east, 0.0, 0.0, 0.0), (0.0, 1.0, d_north, 0.0, 0.0, 0.0))
                hx += models.gnss_position_values(px, py, theta, forward, left)
            else:  # heading (HDT) or course (RMC): both measure theta, H = e_THETA
                angle_rows.append(len(z))
                H.append(_THETA_ROW)
                hx.append(theta if sensor == "gnss_heading" else models.course_value(theta, v))
            z += values
            R += variances
        k = len(z)
        return (
            np.array(z).reshape(k, 1),
            np.array(H),
            np.array(hx).reshape(k, 1),
            np.diag(R),
            angle_rows,
        )

    def _epoch_plan(
        self, t: float, observations: Sequence[GnssObservation]
    ) -> tuple[list[_Row], list[bool]] | None:
        """The stacked rows of a plain epoch (:meth:`update_gnss_epoch`) and the results, or None."""
        if len(observations) < 2 or not self._ready or self.frame is None or not math.isfinite(t):
            return None
        if not self._begin(t) or not self._ready:  # late, or a gap that restarted the filter
            return None
        g = self.config.gnss
        rows: list[_Row] = []
        results: list[bool] = []
        for obs in observations:
            if isinstance(obs, GnssFix):
                rank = _QUALITY_RANK.get(obs.quality, -1)
                if rank < _MIN_RANK[g.min_quality] or not (math.isfinite(obs.lat) and math.isfinite(obs.lon)):
                    return None
                alt = obs.alt if math.isfinite(obs.alt) else self.frame.datum.alt
                east, north, _ = self.frame.to_enu(obs.lat, obs.lon, alt)
                sigma = self._sigma_by_rank[rank]
                sigma_e = obs.sigma_east if g.use_gst and _usable_sigma(obs.sigma_east) else sigma
                sigma_n = obs.sigma_north if g.use_gst and _usable_sigma(obs.sigma_north) else sigma
                if not all(map(math.isfinite, (east, north, sigma_e, sigma_n))):
                    return None
                sigma_e, sigma_n = max(sigma_e, g.sigma_floor), max(sigma_n, g.sigma_floor)
                rows.append(("gnss", (east, north), (sigma_e * sigma_e, sigma_n * sigma_n)))  # as _position_R
                results.append(True)
            elif isinstance(obs, GnssHeading):
                if not math.isfinite(obs.yaw):
                    return None
                yaw = wrap_angle(obs.yaw - g.heading_offset)
                self._last_heading = (t, yaw)
                rows.append(("gnss_heading", (yaw,), (self._R_heading.item(0),)))
                results.append(True)
            elif isinstance(obs, GnssCourse):
                if not (math.isfinite(obs.yaw) and math.isfinite(obs.speed)):
                    return None
                if not g.use_course or obs.speed < g.course_min_speed:
                    results.append(False)  # not used, as update_gnss does not use it
                    continue
                rows.append(("gnss_course", (obs.yaw,), (self._R_course.item(0),)))
                results.append(True)
            elif isinstance(obs, RtkTransition):
                results.append(False)
            else:
                return None
        kinds = [r[0] for r in rows]
        if len(rows) < 2 or len(set(kinds)) < len(kinds):
            return None
        return rows, results

    def _begin(self, t: float) -> bool:
        if t == self._t:  # the usual case: several sensors at the time the filter is at
            return True
        if not math.isfinite(t):
            self.dropped["non_finite_time"] += 1
            return False
        if self._t is not None and t < self._t - self.config.max_lateness:
            self.dropped["late"] += 1
            return False
        self.predict(t)
        return True

    def _record(self, sensor: str, applied: bool, t: float) -> bool:
        if applied:
            if t > self._last_applied.get(sensor, -math.inf):
                self._last_applied[sensor] = t
        else:
            self.rejections[sensor] += 1
        return applied

    def _fix(self, t: float, fix: GnssFix) -> bool:
        g = self.config.gnss
        rank = _QUALITY_RANK.get(fix.quality, -1)
        if rank < _MIN_RANK[g.min_quality]:
            self.dropped["gnss_quality"] += 1
            return False
        if not (math.isfinite(fix.lat) and math.isfinite(fix.lon)):
            self.dropped["gnss_non_finite"] += 1
            return False
        if self.frame is None:
            mode = self.config.datum.mode
            if mode == "first_fix" or (mode == "first_rtk_fixed" and fix.quality is FixQuality.RTK_FIXED):
                self.frame = LocalFrame(
                    Datum(fix.lat, fix.lon, fix.alt if math.isfinite(fix.alt) else self.config.datum.alt)
                )
            else:
                self.dropped["gnss_no_datum"] += 1
                return False
        alt = fix.alt if math.isfinite(fix.alt) else self.frame.datum.alt
        east, north, _ = self.frame.to_enu(fix.lat, fix.lon, alt)
        sigma = self._sigma_by_rank[rank]
        sigma_e = fix.sigma_east if g.use_gst and _usable_sigma(fix.sigma_east) else sigma
        sigma_n = fix.sigma_north if g.use_gst and _usable_sigma(fix.sigma_north) else sigma
        return self.update_position(t, east, north, sigma_e, sigma_n)

    def update_position(
        self, t: float, east: float, north: float, sigma_east: float, sigma_north: float
    ) -> bool:
        """The GNSS antenna at (east, north) [m] in the local frame, with its std per axis [m] (raised to
        ``gnss.sigma_floor``). What :meth:`update_gnss` does with a fix once it is converted."""
        g = self.config.gnss
        if not all(map(math.isfinite, (east, north, sigma_east * sigma_east, sigma_north * sigma_north))):
            self.dropped["gnss_non_finite"] += 1
            return False
        R = self._position_R(max(sigma_east, g.sigma_floor), max(sigma_north, g.sigma_floor))
        if not self._begin(t):
            return False
        if not self._ready:
            return self._initialise(t, east, north, R)
        x = self._ekf.x
        z = np.array([[east], [north]])
        forward, left = self._lever
        ok = self._ekf.gated_update(
            z,
            models.gnss_position_jacobian(x, forward, left),
            models.gnss_position_h(x, forward, left),
            R,
            self._gates["gnss"],
        )
        if ok:
            self._position_rejections_in_a_row = 0
        else:
            self._position_rejections_in_a_row += 1
            if g.reanchor_after and self._position_rejections_in_a_row >= g.reanchor_after:
                self._set_pose(
                    east, north, float(self._ekf.x[THETA, 0]), R, math.sqrt(self._ekf.P[THETA, THETA])
                )
                self._position_rejections_in_a_row = 0
                self.reanchored += 1
                self.rejections["gnss"] += 1
                self._last_applied["gnss"] = t
                return True
        return self._record("gnss", ok, t)

    def _position_R(self, sigma_e: float, sigma_n: float) -> np.ndarray:
        """diag(sigma_e^2, sigma_n^2), reused while the sigmas repeat (a receiver's GST rarely changes)."""
        key, R = self._R_position
        if key != (sigma_e, sigma_n):
            R = np.array([[sigma_e * sigma_e, 0.0], [0.0, sigma_n * sigma_n]])
            R.flags.writeable = False
            self._R_position = ((sigma_e, sigma_n), R)
        return R

    def _heading(self, t: float, obs: GnssHeading) -> bool:
        if not math.isfinite(obs.yaw):
            self.dropped["gnss_heading_non_finite"] += 1
            return False
        yaw = wrap_angle(obs.yaw - self.config.gnss.heading_offset)
        if not self._begin(t):
            return False
        self._last_heading = (t, yaw)
        if not self._ready:
            return False
        ok = self._ekf.gated_update(
            np.array([[yaw]]),
            models.HEADING_H,
            models.heading_h(self._ekf.x),
            self._R_heading,
            self._gates["gnss_heading"],
            models.angle_residual,
        )
        return self._record("gnss_heading", ok, t)

    def _course(self, t: float, obs: GnssCourse) -> bool:
        g = self.config.gnss
        if not (math.isfinite(obs.yaw) and math.isfinite(obs.speed)):
            self.dropped["gnss_course_non_finite"] += 1
            return False
        if not g.use_course or not self._ready or obs.speed < g.course_min_speed:
            return False
        if not self._begin(t):
            return False
        ok = self._ekf.gated_update(
            np.array([[obs.yaw]]),
            models.HEADING_H,
            models.course_h(self._ekf.x),
            self._R_course,
            self._gates["gnss_course"],
            models.angle_residual,
        )
        return self._record("gnss_course", ok, t)

    def _initialise(self, t: float, east: float, north: float, R: np.ndarray) -> bool:
        """First usable fix(es): set the pose once a heading is known (module doc)."""
        init, g = self.config.init, self.config.gnss
        heading: tuple[float, float] | None = None
        if init.heading == "config":
            heading = (init.heading_value, init.heading_sigma)
        if heading is None and init.heading in ("auto", "gnss_heading") and self._last_heading is not None:
            t_h, yaw = self._last_heading
            if t - t_h <= g.heading_timeout:
                heading = (yaw, g.heading_sigma)
        if heading is None and init.heading in ("auto", "motion"):
            heading = self._heading_from_motion(east, north, R)
        if heading is None:
            return False
        self._set_pose(east, north, heading[0], R, heading[1])
        self._ready = True
        self._last_applied["gnss"] = t
        return True

    def _heading_from_motion(self, east: float, north: float, R: np.ndarray) -> tuple[float, float] | None:
        sigma_pos = math.sqrt(max(R[0, 0], R[1, 1]))
        if self._anchor is None or abs(self._ekf.x[V, 0]) < 0.5 * self.config.gnss.course_min_speed:
            self._anchor = (east, north)  # standing (or just started): the travel starts here
            return None
        de, dn = east - self._anchor[0], north - self._anchor[1]
        distance = math.hypot(de, dn)
        if distance < max(self.config.init.motion_distance, 5.0 * sigma_pos):
            return None
        yaw = math.atan2(dn, de)
        if self._ekf.x[V, 0] < 0.0:
            yaw = wrap_angle(yaw + math.pi)
        return yaw, max(self.config.init.heading_sigma, 2.0 * sigma_pos / distance)

    def _set_pose(self, east: float, north: float, theta: float, R: np.ndarray, sigma_theta: float) -> None:
        """Place the reference point under the antenna at heading ``theta``; reset the pose covariance."""
        forward, left = self._lever
        px, py = reference_from_antenna(east, north, theta, forward, left)
        x, P = self._ekf.x, self._ekf.P
        x[X, 0], x[Y, 0], x[THETA, 0] = px, py, wrap_angle(theta)
        arm2 = (
            (forward * forward + left * left) * sigma_theta * sigma_theta
        )  # lever arm swing with the heading
        for i in (X, Y, THETA):
            P[i, :] = 0.0
            P[:, i] = 0.0
        P[X, X] = R[0, 0] + arm2
        P[Y, Y] = R[1, 1] + arm2
        P[THETA, THETA] = sigma_theta * sigma_theta
