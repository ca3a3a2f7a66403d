"""Geodetic <-> local ENU (x east, y north, z up) about a datum, and the GNSS antenna lever arm.

The conversion is pymap3d's (WGS-84 ellipsoid, heights above the ellipsoid). The lever arm is the
antenna's offset from the robot's reference point in the body frame (forward, left); the antenna
sits at p + Rot(theta) l, so the reference point is recovered with the current heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymap3d

from orchard_hil.control.angles import wrap as wrap_angle
from protocols.configfile import ConfigError


@dataclass(frozen=True, slots=True)
class Datum:
    """Origin of a local frame: lat, lon [deg], alt [m] above the WGS-84 ellipsoid."""

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat) and -90.0 <= self.lat <= 90.0):
            raise ConfigError(f"datum.lat: must be in [-90, 90] [deg], got {self.lat}")
        if not (math.isfinite(self.lon) and -180.0 <= self.lon <= 180.0):
            raise ConfigError(f"datum.lon: must be in [-180, 180] [deg], got {self.lon}")
        if not math.isfinite(self.alt):
            raise ConfigError(f"datum.alt: must be finite [m], got {self.alt}")


class LocalFrame:
    """A local east-north-up frame tangent to the WGS-84 ellipsoid at ``datum``."""

    __slots__ = ("_ell", "_origin", "datum")

    def __init__(self, datum: Datum) -> None:
        self.datum = datum
        self._ell = pymap3d.Ellipsoid.from_name("wgs84")
        # the datum's ECEF position, computed once (pymap3d.geodetic2enu would redo it per call)
        self._origin = tuple(
            float(c) for c in pymap3d.geodetic2ecef(datum.lat, datum.lon, datum.alt, self._ell)
        )

    def to_enu(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """lat, lon [deg], alt [m] -> (x east, y north, z up) [m] (pymap3d geodetic2enu, the datum's ECEF
        cached)."""
        x, y, z = pymap3d.geodetic2ecef(lat, lon, alt, self._ell)
        x0, y0, z0 = self._origin
        e, n, u = pymap3d.uvw2enu(x - x0, y - y0, z - z0, self.datum.lat, self.datum.lon)
        return float(e), float(n), float(u)

    def to_geodetic(self, x: float, y: float, z: float = 0.0) -> tuple[float, float, float]:
        """(x east, y north, z up) [m] -> lat, lon [deg], alt [m]."""
        d = self.datum
        lat, lon, alt = pymap3d.enu2geodetic(x, y, z, d.lat, d.lon, d.alt, self._ell)
        return float(lat), float(lon), float(alt)

    def __repr__(self) -> str:
        return f"LocalFrame({self.datum!r})"


def lever_arm_offset(theta: float, forward: float, left: float) -> tuple[float, float]:
    """ENU offset (de, dn) [m] of an antenna at (forward, left) [m] in the body frame at heading theta
    [rad]."""
    c, s = math.cos(theta), math.sin(theta)
    return c * forward - s * left, s * forward + c * left


def reference_from_antenna(
    east: float, north: float, theta: float, forward: float, left: float
) -> tuple[float, float]:
    """The reference point's (x, y) [m] given the antenna's ENU position and the heading theta [rad]."""
    de, dn = lever_arm_offset(theta, forward, left)
    return east - de, north - dn


def yaw_from_true_heading(heading_deg: float) -> float:
    """ENU yaw [rad] (counter-clockwise from east, in (-pi, pi]) of a true heading [deg] (clockwise from
    north)."""
    return wrap_angle(math.pi / 2.0 - math.radians(heading_deg))
