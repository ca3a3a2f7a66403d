"""What the GNSS input produces: typed, validated observations with their arrival time.

``t`` is always the host time [s] at which the bytes arrived (the caller's clock, passed in);
``utc`` is the receiver's time of day [s since 00:00 UTC] when the sentence carries one.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class FixQuality(enum.IntEnum):
    """GGA field 6."""

    INVALID = 0
    SINGLE = 1
    DGPS = 2
    PPS = 3
    RTK_FIXED = 4
    RTK_FLOAT = 5
    ESTIMATED = 6  # dead reckoning inside the receiver: not a measurement
    MANUAL = 7
    SIMULATION = 8


class RtkState(enum.Enum):
    """The RTK state the robot cares about, derived from the fix quality."""

    NONE = "none"
    SINGLE = "single"
    FLOAT = "float"
    FIXED = "fixed"

    @classmethod
    def of(cls, quality: FixQuality) -> RtkState:
        if quality is FixQuality.RTK_FIXED:
            return cls.FIXED
        if quality is FixQuality.RTK_FLOAT:
            return cls.FLOAT
        if quality in (FixQuality.SINGLE, FixQuality.DGPS, FixQuality.PPS):
            return cls.SINGLE
        return cls.NONE


@dataclass(frozen=True, slots=True)
class GnssFix:
    """A position fix (GGA), with the std of the horizontal position from a recent GST if any."""

    t: float  # [s] arrival
    utc: float | None  # [s of day]
    lat: float  # [deg]
    lon: float  # [deg]
    alt: float  # [m] above the ellipsoid (GGA altitude + geoid separation); nan if absent
    quality: FixQuality
    num_sv: int
    hdop: float | None
    sigma_east: float | None = None  # [m] from GST (std of longitude error)
    sigma_north: float | None = None  # [m] from GST (std of latitude error)

    @property
    def rtk(self) -> RtkState:
        return RtkState.of(self.quality)


@dataclass(frozen=True, slots=True)
class GnssHeading:
    """A true heading (HDT) of the antenna baseline."""

    t: float  # [s] arrival
    yaw: float  # [rad] ENU yaw of the baseline, counter-clockwise from east, (-pi, pi]
    heading_deg: float  # [deg] as sent: clockwise from true north


@dataclass(frozen=True, slots=True)
class GnssCourse:
    """Course and speed over ground (RMC with status A and a course field)."""

    t: float  # [s] arrival
    utc: float | None  # [s of day]
    speed: float  # [m/s] over ground
    yaw: float  # [rad] ENU yaw of the velocity, (-pi, pi]
    lat: float  # [deg]
    lon: float  # [deg]


@dataclass(frozen=True, slots=True)
class RtkTransition:
    """The RTK state changed (from one GGA to the next usable or unusable one)."""

    t: float  # [s] arrival
    previous: RtkState
    current: RtkState

    @property
    def lost(self) -> bool:
        return self.previous is RtkState.FIXED and self.current is not RtkState.FIXED

    @property
    def regained(self) -> bool:
        return self.current is RtkState.FIXED and self.previous is not RtkState.FIXED


GnssObservation = GnssFix | GnssHeading | GnssCourse | RtkTransition
