"""The ``[estimator]`` table of a scenario or robot file: every tunable number of the pose estimator.

Noise figures are one-sigma values; densities are per square root of a second so that the
variance they add over a step ``dt`` is ``q**2 * dt``. Gate levels are confidences of a chi-square
test on the *squared* Mahalanobis distance (see :mod:`orchard_hil.estimation.gating`).

A minimal table::

    [estimator.datum]
    lat = -45.8775
    lon = 170.5001
    alt = 10.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from protocols.configfile import ConfigError, from_dict, non_negative, open_interval, positive, spec


def _confidence(default: float, doc: str) -> float:
    return open_interval(0.0, 1.0, default=default, doc=doc)


@dataclass(frozen=True)
class DatumConfig:
    """Origin of the local ENU frame (x east, y north, z up)."""

    mode: Literal["config", "first_fix", "first_rtk_fixed"] = spec(
        "config", doc="config: lat/lon/alt below; first_fix / first_rtk_fixed: the first such GNSS fix"
    )
    lat: float | None = spec(
        None, unit="deg", check=lambda v: v is None or -90.0 <= v <= 90.0, rule="in [-90, 90]"
    )
    lon: float | None = spec(
        None, unit="deg", check=lambda v: v is None or -180.0 <= v <= 180.0, rule="in [-180, 180]"
    )
    alt: float = spec(
        0.0,
        unit="m",
        doc="ellipsoidal height of the origin; first_fix / first_rtk_fixed: used when the receiver "
        "gives no ellipsoidal height (an empty geoid separation)",
    )

    def __post_init__(self) -> None:
        if self.mode == "config" and (self.lat is None or self.lon is None):
            raise ConfigError("mode: 'config' needs lat and lon [deg]")


@dataclass(frozen=True)
class ProcessNoiseConfig:
    """Random-walk densities of the constant-velocity unicycle model (models.process_noise)."""

    position: float = non_negative("m/sqrt(s)", 0.01, "x, y wander beyond the unicycle model (wheel slip)")
    heading: float = non_negative("rad/sqrt(s)", 0.002, "heading wander beyond the model")
    accel: float = positive("m/s^2/sqrt(Hz)", 2.0, "forward acceleration noise driving v")
    angular_accel: float = positive("rad/s^2/sqrt(Hz)", 4.0, "angular acceleration noise driving w")
    gyro_bias: float = non_negative("rad/s/sqrt(s)", 1e-4, "gyro bias random walk")


@dataclass(frozen=True)
class OdometryConfig:
    """Wheel odometry: wheel surface speeds turned into (v, w) with Eq. (1) of docs/CONTROL_LAW.md."""

    track_width: float = positive(
        "m", 0.6, "effective track width L of Eq. (1) (skid-steer: wider than the geometric one)"
    )
    sigma_v: float = positive("m/s", 0.03, "noise of v from the wheels")
    sigma_w: float = positive(
        "rad/s",
        0.3,
        "noise of w from the wheels while moving (skid-steer slip makes it poor: the gyro leads)",
    )
    standstill_speed: float = non_negative(
        "m/s", 0.005, "both wheels slower than this: standing, w = 0 is trusted"
    )
    sigma_w_standstill: float = positive(
        "rad/s", 0.005, "noise of w = 0 while standing (calibrates the gyro bias)"
    )
    timeout: float = positive("s", 0.2, "no odometry applied for this long: stale")
    gate: float = _confidence(0.9999, "chi-square confidence of the odometry gate, 2 dof")


@dataclass(frozen=True)
class GyroConfig:
    """Yaw-rate gyro, measuring w + bias."""

    sigma: float = positive("rad/s", 0.005, "yaw-rate noise")
    initial_bias_sigma: float = positive("rad/s", 0.02, "prior std of the gyro bias")
    timeout: float = positive("s", 0.2, "no gyro applied for this long: stale")
    gate: float = _confidence(0.9999, "chi-square confidence of the gyro gate, 1 dof")


@dataclass(frozen=True)
class GnssConfig:
    """GNSS receiver: position (GGA + GST), dual-antenna heading (HDT), course over ground (RMC)."""

    lever_arm: tuple[float, float] = spec(
        (0.0, 0.0), unit="m", doc="antenna from the reference point: forward, left"
    )
    min_quality: Literal["single", "dgps", "rtk_float", "rtk_fixed"] = spec(
        "single", doc="fixes of a lower quality are not used"
    )
    min_satellites: int = spec(
        1,
        check=lambda n: n >= 0,
        rule=">= 0",
        doc=(
            "a GGA reporting fewer satellites in use is no fix (receivers report 0 with a held, stale "
            "position)"
        ),
    )
    allow_simulation: bool = spec(
        False,
        doc="use fixes of quality 8 (receiver simulator mode) as single-point fixes; "
        "false: a receiver left in demo mode gives no fix",
    )
    talker_hold: float = positive(
        "s",
        1.5,
        "after a combined (GN) fix, single-constellation fixes (GP, GL, ...) are not used for this "
        "long of receiver UTC: one fix per epoch, GN preferred",
    )
    use_gst: bool = spec(True, doc="take the position sigma from GST when a recent one is present")
    gst_max_age: float = positive("s", 1.5, "a GST older than this (receiver UTC) is not applied to a fix")
    sigma_rtk_fixed: float = positive("m", 0.02, "position std without GST, RTK fixed")
    sigma_rtk_float: float = positive("m", 0.3, "position std without GST, RTK float")
    sigma_dgps: float = positive("m", 0.7, "position std without GST, DGPS")
    sigma_single: float = positive("m", 2.5, "position std without GST, single point")
    sigma_floor: float = positive(
        "m", 0.015, "no position std below this, so an optimistic receiver cannot freeze the filter"
    )
    position_timeout: float = positive("s", 1.0, "no fix applied for this long: GNSS stale")
    position_gate: float = _confidence(0.999, "chi-square confidence of the position gate, 2 dof")
    reanchor_after: int = spec(
        10,
        check=lambda n: n >= 0,
        rule=">= 0",
        doc="this many position rejections in a row re-anchor the position on the fix (0: never)",
    )
    heading_sigma: float = positive("rad", 0.01, "HDT heading std")
    heading_offset: float = spec(
        0.0,
        unit="rad",
        check=lambda a: -math.pi < a <= math.pi,
        rule="in (-pi, pi]",
        doc="yaw of the antenna baseline relative to the forward axis, counter-clockwise",
    )
    heading_timeout: float = positive("s", 1.0, "no HDT applied for this long: heading stale")
    heading_gate: float = _confidence(0.999, "chi-square confidence of the heading gate, 1 dof")
    expect_heading: bool = spec(
        False, doc="report HDT stale even before the first one (dual-antenna receiver fitted)"
    )
    use_course: bool = spec(True, doc="use RMC course over ground as a heading measurement when moving")
    course_min_speed: float = positive("m/s", 0.5, "RMC course used only above this ground speed")
    course_sigma: float = positive("rad", 0.05, "course-over-ground std")
    course_gate: float = _confidence(0.999, "chi-square confidence of the course gate, 1 dof")
    max_line: int = spec(
        256, check=lambda n: n >= 82, rule=">= 82", unit="bytes", doc="longer NMEA lines are dropped"
    )


@dataclass(frozen=True)
class InitConfig:
    """How the filter starts: position from the first usable fix, heading from ``heading``."""

    heading: Literal["auto", "gnss_heading", "config", "motion"] = spec(
        "auto", doc="auto: HDT when one is recent, else from motion between fixes"
    )
    heading_value: float = spec(
        0.0,
        unit="rad",
        check=lambda a: -math.pi < a <= math.pi,
        rule="in (-pi, pi]",
        doc="initial heading for heading = 'config'",
    )
    heading_sigma: float = positive("rad", 0.1, "std of a configured initial heading")
    motion_distance: float = positive("m", 1.0, "initial heading from motion once the antenna moved this far")
    sigma_v: float = positive("m/s", 0.5, "prior std of v")
    sigma_w: float = positive("rad/s", 0.5, "prior std of w")


@dataclass(frozen=True)
class EstimatorConfig:
    """The ``[estimator]`` table."""

    datum: DatumConfig = field(default_factory=lambda: DatumConfig(mode="first_fix"))
    process: ProcessNoiseConfig = field(default_factory=ProcessNoiseConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    gyro: GyroConfig = field(default_factory=GyroConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    init: InitConfig = field(default_factory=InitConfig)
    max_step: float = positive("s", 0.05, "longer predictions are split into steps of at most this")
    max_lateness: float = positive(
        "s", 0.5, "a measurement older than the filter by more than this is dropped"
    )
    max_gap: float = positive(
        "s",
        30.0,
        "no input at all for longer than this (a stalled host, a clock jump): "
        "the pose is lost and the filter starts again",
    )

    @classmethod
    def from_table(cls, table: dict) -> EstimatorConfig:
        """Build from the ``[estimator]`` table (errors name ``estimator.<key>``)."""
        return from_dict(cls, table, "estimator")
