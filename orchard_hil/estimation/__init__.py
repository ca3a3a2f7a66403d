"""Pose estimation: NMEA GNSS input, geodesy, and a filterpy EKF fusing GNSS, gyro and wheel odometry.

Pure code: every time and measurement is passed in, so it runs identically live and in replay.

:class:`PoseEstimator` is imported on first use (PEP 562): filterpy imports scipy.stats, about 1.4 s
of every process start, and reading a config or refusing a bad one needs none of it.
"""

from typing import TYPE_CHECKING, Any

from orchard_hil.control.angles import wrap as wrap_angle
from orchard_hil.estimation.config import EstimatorConfig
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

if TYPE_CHECKING:
    from orchard_hil.estimation.estimator import PoseEstimator


def __getattr__(name: str) -> Any:
    if name == "PoseEstimator":
        from orchard_hil.estimation.estimator import PoseEstimator

        return PoseEstimator
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
