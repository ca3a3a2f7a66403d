"""PoseEstimator behaviour: start-up, gating, outages, staleness, bad input, angle wrapping."""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from typing import cast

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.estimation import EstimatorConfig, PoseEstimator
from orchard_hil.estimation.config import DatumConfig, GnssConfig, InitConfig
from orchard_hil.estimation.geodesy import Datum, LocalFrame
from orchard_hil.estimation.observations import (
    FixQuality,
    GnssCourse,
    GnssFix,
    GnssHeading,
    GnssObservation,
    RtkTransition,
)
from protocols.configfile import ConfigError

DATUM = Datum(44.30612, 86.05489, 450.0)
FRAME = LocalFrame(DATUM)


def config(**gnss) -> EstimatorConfig:
    return EstimatorConfig(
        datum=DatumConfig(lat=DATUM.lat, lon=DATUM.lon, alt=DATUM.alt), gnss=GnssConfig(**gnss)
    )


def fix_at(t: float, x: float, y: float, quality=FixQuality.RTK_FIXED, sigma: float | None = 0.02) -> GnssFix:
    lat, lon, alt = FRAME.to_geodetic(x, y, 0.0)
    return GnssFix(
        t=t,
        utc=None,
        lat=lat,
        lon=lon,
        alt=alt,
        quality=quality,
        num_sv=18,
        hdop=0.7,
        sigma_east=sigma,
        sigma_north=sigma,
    )


def heading_at(t: float, yaw: float) -> GnssHeading:
    return GnssHeading(t=t, yaw=yaw, heading_deg=(90.0 - math.degrees(yaw)) % 360.0)


class Drive:
    """A robot driving straight east at v along y = 0 with seeded sensor noise (the test's own truth)."""

    def __init__(
        self,
        est: PoseEstimator,
        v: float = 1.0,
        theta: float = 0.0,
        seed: int = 1,
        sigma_gnss: float = 0.02,
        gyro_bias: float = 0.002,
    ):
        self.est, self.v, self.theta = est, v, theta
        self.rng = np.random.default_rng(seed)
        self.sigma_gnss, self.bias = sigma_gnss, gyro_bias
        self.t = 0.0

    def truth(self, t: float) -> tuple[float, float]:
        return self.v * t * math.cos(self.theta), self.v * t * math.sin(self.theta)

    def run(self, duration: float, gnss: bool = True, heading: bool = True) -> None:
        n = round(duration / 0.01)
        for _ in range(n):
            self.t = round(self.t + 0.01, 9)
            t = self.t
            self.est.update_odometry(
                t, self.v + 0.01 * self.rng.standard_normal(), self.v + 0.01 * self.rng.standard_normal()
            )
            self.est.update_gyro(t, self.bias + 0.003 * self.rng.standard_normal())
            if round(t * 100) % 10 == 0:
                if gnss:
                    x, y = self.truth(t)
                    nx, ny = self.sigma_gnss * self.rng.standard_normal(2)
                    self.est.update_gnss(t, fix_at(t, x + nx, y + ny, sigma=self.sigma_gnss))
                if heading:
                    self.est.update_gnss(t, heading_at(t, self.theta + 0.004 * self.rng.standard_normal()))


def ready_estimator(**gnss) -> tuple[PoseEstimator, Drive]:
    est = PoseEstimator(config(**gnss))
    drive = Drive(est)
    drive.run(3.0)
    assert est.estimate(drive.t).ready
    return est, drive


def test_not_ready_until_fix_and_heading():
    est = PoseEstimator(config())
    assert not est.estimate(0.0).ready and est.estimate(0.0).sigma_xy == math.inf
    est.update_gnss(0.1, fix_at(0.1, 5.0, 3.0))
    assert not est.estimate(0.1).ready  # a fix but no heading yet (auto: HDT or motion)
    est.update_gnss(0.2, heading_at(0.2, 1.0))
    assert not est.estimate(0.2).ready
    est.update_gnss(0.3, fix_at(0.3, 5.0, 3.0))
    e = est.estimate(0.3)
    assert e.ready and (e.x, e.y, e.theta) == pytest.approx((5.0, 3.0, 1.0), abs=1e-6)
    assert e.sigma_xy == pytest.approx(0.02, rel=1e-6) and e.sigma_theta == pytest.approx(0.01, rel=1e-6)


def test_configured_initial_heading_and_lever_arm():
    cfg = dataclasses.replace(
        config(lever_arm=(0.5, 0.0)), init=InitConfig(heading="config", heading_value=math.pi / 2)
    )
    est = PoseEstimator(cfg)
    est.update_gnss(1.0, fix_at(1.0, 10.0, 10.0))
    e = est.estimate(1.0)
    assert e.ready and (e.x, e.y, e.theta) == pytest.approx((10.0, 9.5, math.pi / 2), abs=1e-6)


def test_heading_from_motion_without_hdt():
    est = PoseEstimator(config())
    drive = Drive(est, theta=0.7)
    drive.run(0.5, heading=False)
    assert not est.estimate(drive.t).ready  # still within motion_distance of the first fix
    drive.run(2.0, heading=False)
    e = est.estimate(drive.t)
    assert e.ready and e.theta == pytest.approx(0.7, abs=0.05)


def test_datum_from_first_rtk_fixed_fix():
    cfg = dataclasses.replace(
        config(), datum=DatumConfig(mode="first_rtk_fixed"), init=InitConfig(heading="config")
    )
    est = PoseEstimator(cfg)
    assert est.frame is None
    assert not est.update_gnss(0.1, fix_at(0.1, 3.0, 4.0, quality=FixQuality.SINGLE, sigma=None))
    assert est.dropped["gnss_no_datum"] == 1
    assert est.update_gnss(0.2, fix_at(0.2, 3.0, 4.0))
    e = est.estimate(0.2)
    assert (e.x, e.y) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert est.frame is not None
    assert est.frame.to_enu(*FRAME.to_geodetic(3.0, 4.0, 0.0)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_gate_rejects_a_1m_jump_and_accepts_normal_noise():
    est, drive = ready_estimator()
    base_rejections = est.rejections["gnss"]
    assert base_rejections == 0  # 30 fixes of normal noise all accepted
    t = drive.t + 0.1
    e = est.estimate(t)
    assert not est.update_gnss(t, fix_at(t, e.x + 1.0, e.y))
    assert est.rejections["gnss"] == 1
    after = est.estimate(t)
    assert (after.x, after.y) == pytest.approx((e.x, e.y), abs=1e-9)  # the jump did not move the estimate
    drive.run(2.0)
    assert est.rejections["gnss"] == 1


def test_a_rejected_measurement_leaves_the_filter_as_it_was():
    """The gate reads the y and S of filterpy's update and undoes a rejected one: every attribute of
    the filter (x, P, and filterpy's records S, K, y, z, x_post, ...) is the very object it was, and
    holds the same values; an accepted one changes them."""
    est, drive = ready_estimator()
    t = drive.t + 0.1
    e = est.estimate(t)
    ekf = est._ekf
    before = dict(ekf.__dict__)
    values = {k: np.copy(v) for k, v in before.items() if isinstance(v, np.ndarray)}
    assert not est.update_gnss(t, fix_at(t, e.x + 1.0, e.y))  # a 1 m jump: rejected
    assert ekf.last_d2 > est._gates["gnss"]
    for k, v in ekf.__dict__.items():
        if k != "last_d2":
            assert v is before[k], k
    for k, v in values.items():
        assert np.array_equal(ekf.__dict__[k], v), k
    assert est.update_gnss(t, fix_at(t, e.x + 0.01, e.y))  # 1 cm: accepted
    assert ekf.x is not before["x"] and ekf.P is not before["P"]


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # inf * 0 in the products
def test_a_non_finite_covariance_is_rejected_not_raised():
    """filterpy's inverse refuses a non-finite S; the gate counts that as a rejection."""
    est, drive = ready_estimator()
    t = drive.t + 0.1
    est.estimate(t)
    est._ekf.P[0, 0] = math.inf
    x = est._ekf.x
    assert est.update_gnss(t, fix_at(t, 0.0, 0.0)) is False
    assert est._ekf.x is x and math.isinf(est._ekf.last_d2)


def test_a_persistent_offset_re_anchors_the_position():
    est, drive = ready_estimator(reanchor_after=5)
    for k in range(5):
        t = drive.t + 0.1 * (k + 1)
        est.estimate(t)
        x, y = drive.truth(t)
        est.update_gnss(t, fix_at(t, x + 2.0, y))
    assert est.reanchored == 1
    assert est.estimate(t).x == pytest.approx(x + 2.0, abs=0.05)


def test_outage_grows_the_covariance_and_recovery_shrinks_it():
    est, drive = ready_estimator()
    before = est.estimate(drive.t)
    drive.run(10.0, gnss=False, heading=False)
    during = est.estimate(drive.t)
    assert during.sigma_xy > 5 * before.sigma_xy and during.sigma_theta > before.sigma_theta
    assert during.gnss_stale and "gnss_heading" in during.stale
    x, y = drive.truth(drive.t)
    assert math.hypot(during.x - x, during.y - y) < 0.3  # dead reckoning kept the pose
    drive.run(2.0)
    after = est.estimate(drive.t)
    assert after.sigma_xy < 0.5 * during.sigma_xy and not after.gnss_stale and after.stale == ()


def test_staleness_per_sensor():
    est, drive = ready_estimator()
    assert est.estimate(drive.t).stale == ()
    assert est.estimate(drive.t + 0.3).stale == ("odometry", "gyro")
    assert est.estimate(drive.t + 1.2).stale == ("odometry", "gyro", "gnss", "gnss_heading")


def test_never_seen_sensors_are_stale():
    assert PoseEstimator(config()).estimate(0.0).stale == ("odometry", "gyro", "gnss")
    assert PoseEstimator(config(expect_heading=True)).estimate(0.0).stale[-1] == "gnss_heading"


def test_heading_update_wraps_through_pi():
    est = PoseEstimator(
        dataclasses.replace(config(), init=InitConfig(heading="config", heading_value=math.pi - 0.01))
    )
    est.update_gnss(0.0, fix_at(0.0, 0.0, 0.0))
    assert est.update_gnss(0.1, heading_at(0.1, -math.pi + 0.01))  # 0.02 rad away, not 2 pi - 0.02
    theta = est.estimate(0.1).theta
    assert -math.pi < theta <= math.pi
    assert abs(math.remainder(theta - math.pi, 2 * math.pi)) < 0.01


def test_gyro_bias_converges_while_standing():
    est = PoseEstimator(config())
    drive = Drive(est, v=0.0, gyro_bias=0.01)
    drive.run(20.0)
    assert est.estimate(drive.t).gyro_bias == pytest.approx(0.01, abs=0.002)


def test_bad_measurements_are_counted_not_raised():
    est, drive = ready_estimator()
    t = drive.t
    assert not est.update_odometry(t, math.nan, 1.0)
    assert not est.update_gyro(t, math.inf)
    assert not est.update_gnss(t, heading_at(t, math.nan))
    assert not est.update_gnss(t, GnssCourse(t=t, utc=None, speed=math.nan, yaw=0.0, lat=0.0, lon=0.0))
    assert not est.update_odometry(t - 5.0, 1.0, 1.0)  # far older than the filter: dropped
    assert not est.update_gnss(t, fix_at(t, 0.0, 0.0, quality=FixQuality.ESTIMATED))
    assert not est.update_gnss(
        t, RtkTransition(t, *[__import__("orchard_hil.estimation").estimation.RtkState.FIXED] * 2)
    )
    e = est.estimate(t)
    assert e.dropped == {
        "odometry_non_finite": 1,
        "gyro_non_finite": 1,
        "gnss_heading_non_finite": 1,
        "gnss_course_non_finite": 1,
        "late": 1,
        "gnss_quality": 1,
    }
    assert all(math.isfinite(v) for v in (e.x, e.y, e.theta, e.v, e.w, e.sigma_xy))
    with pytest.raises(TypeError):
        est.update_gnss(t, cast(GnssObservation, "not an observation"))  # the runtime check under test


def test_course_over_ground_corrects_heading():
    cfg = dataclasses.replace(
        config(), init=InitConfig(heading="config", heading_value=0.3, heading_sigma=0.5)
    )
    est = PoseEstimator(cfg)
    drive = Drive(est, theta=0.0)
    drive.run(0.1, heading=False)
    for _k in range(20):
        t = drive.t + 0.1
        est.update_gnss(t, GnssCourse(t=t, utc=None, speed=1.0, yaw=0.0, lat=0.0, lon=0.0))
        drive.run(0.1, heading=False)
    assert abs(est.estimate(drive.t).theta) < 0.05


def test_late_measurement_within_tolerance_is_applied():
    est, drive = ready_estimator()
    t = drive.t
    est.estimate(t + 0.05)
    assert est.update_odometry(t, 1.0, 1.0)
    assert est.t == pytest.approx(t + 0.05)


def test_deterministic():
    a, da = ready_estimator()
    b, db = ready_estimator()
    assert a.estimate(da.t) == b.estimate(db.t)


def test_config_from_table_and_errors():
    cfg = EstimatorConfig.from_table({"datum": {"lat": 44.3, "lon": 86.0}, "gnss": {"lever_arm": [0.3, 0.0]}})
    assert cfg.gnss.lever_arm == (0.3, 0.0) and cfg.datum.mode == "config"
    with pytest.raises(ConfigError, match=r"estimator.datum.mode: 'config' needs lat and lon"):
        EstimatorConfig.from_table({"datum": {"alt": 3.0}})
    with pytest.raises(ConfigError, match=r"estimator.gyro.gate: must be in \(0, 1\)"):
        EstimatorConfig.from_table({"gyro": {"gate": 13.8}})
    with pytest.raises(ConfigError, match=r"estimator\.gnss\.sigma_flor: unknown key"):
        EstimatorConfig.from_table({"gnss": {"sigma_flor": 0.01}})


@pytest.mark.parametrize("steps", [[0.01] * 10, [0.001, 0.02, 0.003, 0.076], [0.1]])
def test_prediction_adds_the_process_noise(steps):
    """Whatever the step pattern, dead reckoning adds q^2 T of variance to v, w and the bias."""
    est = PoseEstimator(config())
    est.predict(0.0)
    P0 = est.covariance
    t = 0.0
    for dt in steps:
        t += dt
        est.predict(t)
    q = est.config.process
    grown = np.diag(est.covariance - P0)
    assert grown[3:] == pytest.approx([q.accel**2 * t, q.angular_accel**2 * t, q.gyro_bias**2 * t], rel=1e-9)


def test_lever_arm_turning_in_place():
    """Antenna 0.5 m ahead of the reference point, robot spinning on the spot: the antenna circles,
    the estimated reference point stays put and the heading follows."""
    cfg = dataclasses.replace(
        config(lever_arm=(0.5, 0.0)), init=InitConfig(heading="config", heading_value=0.0)
    )
    est = PoseEstimator(cfg)
    rng = np.random.default_rng(3)
    w, L = 0.5, est.config.odometry.track_width
    t = 0.0
    est.update_gnss(t, fix_at(t, 3.5, 4.0))
    worst = 0.0
    for k in range(1, 2001):
        t = k * 0.01
        est.update_odometry(t, -w * L / 2, w * L / 2)
        est.update_gyro(t, w + 0.002 + 0.003 * rng.standard_normal())
        theta = w * t
        if k % 10 == 0:
            nx, ny = 0.02 * rng.standard_normal(2)
            est.update_gnss(t, fix_at(t, 3.0 + 0.5 * math.cos(theta) + nx, 4.0 + 0.5 * math.sin(theta) + ny))
        e = est.estimate(t)
        heading_error = abs(math.remainder(e.theta - theta, 2 * math.pi))
        assert heading_error < 4 * e.sigma_theta  # consistent: the error is within what the filter reports
        if k > 100:
            worst = max(worst, math.hypot(e.x - 3.0, e.y - 4.0))
        if k > 1000:  # the lever arm makes the heading observable: it converges without HDT
            assert heading_error < 0.03
    assert worst < 0.03
    assert est.rejections["gnss"] <= 3  # of 200 fixes at a 0.999 gate: 0.2 expected


@functools.cache
def _ready_once() -> tuple[PoseEstimator, Drive]:
    return ready_estimator()  # one run-in, copied for each example


@settings(max_examples=60)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["odo", "gyro", "chassis", "fix", "hdt", "cog", "est"]),
            st.floats(-0.05, 0.3),
            st.one_of(st.floats(-5, 5), st.sampled_from([math.nan, math.inf, -math.inf, 1e9])),
        ),
        min_size=1,
        max_size=60,
    )
)
def test_any_input_sequence_keeps_the_filter_sane(events):
    """Whatever arrives, in whatever order and with whatever values: no exception, a finite state,
    a symmetric positive semi-definite covariance and the heading in (-pi, pi]."""
    est, drive = copy.deepcopy(_ready_once())
    t = drive.t
    for kind, dt, value in events:
        t += dt
        if kind == "odo":
            est.update_odometry(t, value, value * 0.9)
        elif kind == "gyro":
            est.update_gyro(t, value)
        elif kind == "chassis":
            est.update_chassis(t, value, value * 0.9, -value)
        elif kind == "fix":
            if math.isfinite(value) and abs(value) < 1e3:
                est.update_gnss(t, fix_at(t, drive.truth(t)[0] + value, value))
        elif kind == "hdt":
            est.update_gnss(t, heading_at(t, value))
        elif kind == "cog":
            est.update_gnss(t, GnssCourse(t=t, utc=None, speed=abs(value), yaw=value, lat=0.0, lon=0.0))
        else:
            est.estimate(t)
    e = est.estimate(t)
    P = est.covariance
    assert np.all(np.isfinite(est.state)) and np.all(np.isfinite(P))
    np.testing.assert_allclose(P, P.T, atol=1e-9)
    assert np.linalg.eigvalsh(0.5 * (P + P.T)).min() > -1e-9
    assert -math.pi < e.theta <= math.pi


@pytest.mark.parametrize("sigma, expected", [(0.001, 0.015), (math.nan, 0.02), (None, 0.02), (0.05, 0.05)])
def test_position_sigma_from_gst_with_a_floor(sigma, expected):
    """GST sigma when usable, never below the floor (0.015 m); else the fix quality's (RTK fixed: 0.02 m)."""
    est = PoseEstimator(dataclasses.replace(config(), init=InitConfig(heading="config")))
    est.update_gnss(0.0, fix_at(0.0, 1.0, 1.0, sigma=sigma))
    assert est.estimate(0.0).sigma_xy == pytest.approx(expected, rel=1e-9)


def test_a_long_gap_restarts_instead_of_dead_reckoning_forever():
    est, drive = ready_estimator()
    frame = est.frame
    e = est.estimate(drive.t + 1e9)  # a clock jump: returns at once, not after 2e10 prediction steps
    assert not e.ready and e.dropped["gap"] == 1 and e.sigma_xy == math.inf
    assert est.frame is frame
    t = drive.t + 1e9 + 0.1
    est.update_gnss(t, heading_at(t, 0.0))
    est.update_gnss(t + 0.1, fix_at(t + 0.1, 1.0, 2.0))
    assert est.estimate(t + 0.1).ready


@settings(max_examples=150)
@given(
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
    st.floats(-3.0, 3.0),
    st.sampled_from([0.0, 0.5, 5.0, 50.0]),
    st.floats(0.0, 0.02),
)
def test_stacked_chassis_update_is_the_one_by_one_pair(v_left, v_right, yaw_rate, outlier, dt):
    """update_chassis (one stacked update, one joint gate) gives the verdicts of update_odometry then
    update_gyro at the same time, and their state and covariance up to rounding: in the gates, across
    them (an outlier of the gyro, of the wheels, or of both) and standing still."""
    base, drive = copy.deepcopy(_ready_once())
    t = drive.t + dt
    sequential, stacked = copy.deepcopy(base), copy.deepcopy(base)
    expected = (
        sequential.update_odometry(t, v_left, v_right + outlier),
        sequential.update_gyro(t, yaw_rate - outlier),
    )
    assert stacked.update_chassis(t, v_left, v_right + outlier, yaw_rate - outlier) == expected
    np.testing.assert_allclose(stacked.state, sequential.state, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(stacked.covariance, sequential.covariance, rtol=1e-7, atol=1e-15)
    assert stacked.rejections == sequential.rejections


def test_stacked_chassis_update_counts_bad_input_per_sensor():
    est = PoseEstimator(config())
    t = 1.0
    est.update_chassis(t, 0.0, 0.0, 0.0)
    assert est.update_chassis(t, math.nan, 1.0, 0.0) == (False, True)
    assert est.update_chassis(t - 5.0, 0.0, 0.0, 0.0) == (False, False)  # far older than the filter
    assert est.dropped["odometry_non_finite"] == 1 and est.dropped["late"] == 2


@functools.cache
def _ready_with_lever_arm() -> tuple[PoseEstimator, Drive]:
    return ready_estimator(lever_arm=(0.4, 0.1))


@settings(max_examples=150)
@given(
    st.floats(-3.0, 3.0),
    st.floats(-3.0, 3.0),
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 2.0),
    st.booleans(),
    st.floats(0.0, 0.05),
)
def test_stacked_gnss_epoch_is_the_one_by_one_sequence(de, dn, dyaw, dcourse, speed, lever, dt):
    """update_gnss_epoch (RMC course, GGA fix, HDT heading of one chunk as one update behind one joint
    gate) gives the verdicts of update_gnss one by one, and their state and covariance (up to rounding
    without a lever arm; with one, up to the linearisation of the position at the prior heading): in
    the gates and across them (a position, heading or course outlier), moving and too slow for RMC."""
    base, drive = copy.deepcopy(_ready_with_lever_arm() if lever else _ready_once())
    t = drive.t + dt
    x, y = drive.truth(t)
    scale = [0.0, 0.01, 1.0][int(abs(de * 10)) % 3]  # most examples in the gates, some across them
    epoch: list[GnssObservation] = [
        GnssCourse(t=t, utc=None, speed=speed, yaw=drive.theta + scale * dcourse, lat=0.0, lon=0.0),
        fix_at(t, x + scale * de, y + scale * dn),
        heading_at(t, drive.theta + scale * dyaw),
    ]
    sequential, stacked = copy.deepcopy(base), copy.deepcopy(base)
    expected = [sequential.update_gnss(t, o) for o in epoch]
    assert stacked.update_gnss_epoch(t, epoch) == expected
    # with the lever arm, H at the prior heading, not at the one after the course update: covariance
    # entries differ by up to ~1e-3 of themselves, ~1e-11 m^2 against position variances of ~5e-5 m^2
    state_tol, cov_rtol, cov_atol = (1e-6, 1e-3, 1e-9) if lever else (1e-12, 1e-7, 1e-14)
    np.testing.assert_allclose(stacked.state, sequential.state, rtol=1e-9, atol=state_tol)
    np.testing.assert_allclose(stacked.covariance, sequential.covariance, rtol=cov_rtol, atol=cov_atol)
    assert stacked.rejections == sequential.rejections and stacked.dropped == sequential.dropped


def test_a_gnss_epoch_before_the_pose_is_ready_goes_one_by_one():
    est = PoseEstimator(config())
    epoch: list[GnssObservation] = [heading_at(0.1, 0.3), fix_at(0.1, 1.0, 2.0)]
    assert est.update_gnss_epoch(0.1, epoch) == [False, True]  # the HDT gives the heading, the fix the pose
    assert est.ready and est.estimate(0.1).theta == pytest.approx(0.3)
