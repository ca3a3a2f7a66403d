"""Pose estimation: NMEA GNSS input, geodesy, and a filterpy EKF fusing GNSS, gyro and wheel odometry.

Pure code: every time and measurement is passed in, so it runs identically live and in replay.
"""

from orchard_hil.control.angles import wrap as wrap_angle
from orchard_hil.estimation.config import EstimatorConfig
from orchard_hil.estimation.estimator import PoseEstimator
from orchard_hil.estimation.geodesy import Datum, LocalFrame
from orchard_hil.estimation.gnss_input import GnssInput
from orchard_hil.estimation.observations import (
    FixQuality,
    GnssCourse,
    GnssFix,
    GnssHeading,
    GnssObservation,
    RtkState,
    RtkTransition,
)
from orchard_hil.estimation.quality import PoseEstimate

__all__ = [
    "Datum",
    "EstimatorConfig",
    "FixQuality",
    "GnssCourse",
    "GnssFix",
    "GnssHeading",
    "GnssInput",
    "GnssObservation",
    "LocalFrame",
    "PoseEstimate",
    "PoseEstimator",
    "RtkState",
    "RtkTransition",
    "wrap_angle",
]
