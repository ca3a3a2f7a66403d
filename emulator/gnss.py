"""The RTK GNSS receiver: the true ENU pose -> noisy geodetic fixes -> NMEA bytes at a fixed rate.

Positions are converted about the configured datum with pymap3d (WGS84). Noise is white, per axis,
with the RTK-fixed sigma (or the float sigma inside an ``rtk_float`` window); GST reports the sigma
in use. Inside a ``gnss_outage`` window the receiver sends nothing (``silent``) or no-fix sentences
(``no_fix``). The antenna is at the robot's reference point. Seeded.
"""

from __future__ import annotations

import datetime as _dt
import math

import numpy as np
import pymap3d

from emulator.config import DatumConfig, FaultConfig, GnssConfig, in_window
from emulator.firmware import Schedule
from emulator.nmea import Fix, epoch

_STANDSTILL = 0.05  # [m/s] below this RMC leaves the course empty, as receivers do


def enu_to_geodetic(x: float, y: float, z: float, datum: DatumConfig) -> tuple[float, float, float]:
    """ENU (x east, y north, z up) [m] about ``datum`` -> (lat [deg], lon [deg], ellipsoidal h [m])."""
    lat, lon, h = pymap3d.enu2geodetic(x, y, z, datum.lat, datum.lon, datum.alt)
    return float(lat), float(lon), float(h)


def compass_degrees(theta: float) -> float:
    """ENU yaw ``theta`` [rad, from east, counter-clockwise] -> true heading [deg from north, clockwise]."""
    return (90.0 - math.degrees(theta)) % 360.0


class GnssReceiver:
    """Emits one epoch of NMEA sentences every 1 / ``rate`` seconds of the clock it is given."""

    def __init__(
        self, config: GnssConfig, datum: DatumConfig, faults: FaultConfig, rng: np.random.Generator
    ) -> None:
        self.config = config
        self.datum = datum
        self.faults = faults
        self._rng = rng
        self._schedule = Schedule(config.rate)
        self._epoch0 = config.utc_epoch
        self.epochs = 0  # epochs sent
        self.silent_epochs = 0  # epochs suppressed by an outage

    def fix(self, t: float, x: float, y: float, theta: float, v: float, noise: bool = True) -> Fix:
        """The receiver's fix for the true pose at ``t`` [s]; ``noise=False`` reports the truth."""
        c = self.config
        outage = in_window(t, self.faults.gnss_outage)
        floating = in_window(t, self.faults.rtk_float)
        quality = 0 if outage else (5 if floating and c.fix_quality == 4 else c.fix_quality)
        sigma = c.sigma_float if quality == 5 else c.sigma_horizontal
        sigma_z = max(c.sigma_vertical, sigma * 1.5) if quality == 5 else c.sigma_vertical
        dx, dy, dz, dh = (self._rng.standard_normal(4) if noise else np.zeros(4)).tolist()
        lat, lon, h = enu_to_geodetic(x + sigma * dx, y + sigma * dy, sigma_z * dz, self.datum)
        vx, vy = v * math.cos(theta), v * math.sin(theta)
        speed = math.hypot(vx, vy)
        course = compass_degrees(math.atan2(vy, vx)) if speed >= _STANDSTILL else None
        heading = compass_degrees(theta + c.sigma_heading * dh) if c.heading else None
        return Fix(
            utc=self._epoch0 + _dt.timedelta(seconds=t),
            lat=lat,
            lon=lon,
            alt_msl=h - c.geoid_separation,
            geoid_separation=c.geoid_separation,
            quality=quality,
            satellites=0 if outage else c.satellites,
            hdop=c.hdop,
            speed=speed,
            course=course,
            sigma_lat=sigma,
            sigma_lon=sigma,
            sigma_alt=sigma_z,
            heading=heading,
        )

    def poll(self, t: float, x: float, y: float, theta: float, v: float) -> list[bytes]:
        """The epochs that became due by ``t`` [s] for the true pose now, each stamped with its
        epoch time (receivers report on whole multiples of the period)."""
        out: list[bytes] = []
        for t_epoch in self._schedule.due(t):
            if in_window(t_epoch, self.faults.gnss_outage) and self.faults.gnss_outage_mode == "silent":
                self.silent_epochs += 1
                continue
            out.append(epoch(self.config.talker, self.fix(t_epoch, x, y, theta, v), self.config.heading))
            self.epochs += 1
        return out
