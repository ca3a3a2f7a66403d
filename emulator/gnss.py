"""The RTK GNSS receiver: the true ENU pose -> noisy geodetic fixes -> NMEA bytes at a fixed rate.

Positions are converted about the configured datum with pymap3d (WGS84). Noise is white, per axis,
with the RTK-fixed sigma (or the float sigma inside an ``rtk_float`` window); GST reports the sigma
in use. Inside a ``gnss_outage`` window the receiver sends nothing (``silent``) or no-fix sentences
(``no_fix``). The antenna is at the robot's reference point. Seeded.

With ``baud`` > 0 an epoch's bytes leave as the receiver's UART would carry them (8N1: ten bits a
byte, ``baud / 10`` bytes/s from the epoch's time): :meth:`GnssReceiver.poll` returns the bytes
whose last bit is out by then, one chunk per call, so a host reads the epoch spread over its
transmission time (~35 ms for ~400 bytes at 115200 Bd). An epoch due while the previous one is
still on the line is dropped and counted (``dropped_epochs``), as a receiver with a full output
buffer does. ``baud`` 0: each epoch is returned whole when due (one write).
"""

from __future__ import annotations

import datetime as _dt
import logging
import math

import numpy as np
import pymap3d

from emulator.config import DatumConfig, FaultConfig, GnssConfig, in_window
from emulator.firmware import Schedule
from emulator.nmea import Fix, epoch

log = logging.getLogger(__name__)

_STANDSTILL = 0.05  # [m/s] below this RMC leaves the course empty, as receivers do


class LineChunk(bytes):
    """A piece of the paced line's byte stream (``baud`` > 0), any split of its sentences.

    Its own type because the server keeps only the newest of the whole epochs (type ``bytes``) due
    in one tick (``emulator.server.coalesce``); pieces of a stream must all go out, in order, or
    the host would read cut sentences. The world polls the receiver once per physics substep, so a
    server tick can carry several."""

    __slots__ = ()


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
        self.dropped_epochs = 0  # epochs due while the line still carried the previous one (baud > 0)
        self._rate = config.baud / 10.0  # [bytes/s] 8N1; 0: no pacing
        self._line = b""  # the epoch on the line (baud > 0)
        self._line_t = 0.0  # [s] when its first bit went out
        self._line_sent = 0  # bytes of it delivered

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
        """The NMEA bytes due by ``t`` [s] for the true pose now, each epoch stamped with its epoch
        time (receivers report on whole multiples of the period): with ``baud`` 0, the epochs that
        became due, one item each; else at most one item, the bytes out on the line by ``t``."""
        if self._rate > 0.0:
            return self._paced(t, x, y, theta, v)
        out: list[bytes] = []
        for t_epoch in self._schedule.due(t):
            data = self._epoch(t_epoch, x, y, theta, v)
            if data is not None:
                out.append(data)
        return out

    def _epoch(self, t_epoch: float, x: float, y: float, theta: float, v: float) -> bytes | None:
        if in_window(t_epoch, self.faults.gnss_outage) and self.faults.gnss_outage_mode == "silent":
            self.silent_epochs += 1
            return None
        self.epochs += 1
        return epoch(self.config.talker, self.fix(t_epoch, x, y, theta, v), self.config.heading)

    def _drain(self, t: float, out: bytearray) -> None:
        """Move the bytes of the epoch on the line whose last bit is out by ``t`` [s] to ``out``."""
        n = len(self._line)
        if self._line_sent < n:
            # +1e-9: a byte due exactly at t (to rounding) is out
            k = min(n, max(0, math.floor((t - self._line_t) * self._rate + 1e-9)))
            if k > self._line_sent:
                out += self._line[self._line_sent : k]
                self._line_sent = k

    def _paced(self, t: float, x: float, y: float, theta: float, v: float) -> list[bytes]:
        out = bytearray()
        for t_epoch in self._schedule.due(t):
            self._drain(t_epoch, out)
            busy = self._line_sent < len(self._line)
            if busy and not (
                in_window(t_epoch, self.faults.gnss_outage) and self.faults.gnss_outage_mode == "silent"
            ):
                self.dropped_epochs += 1
                if self.dropped_epochs == 1:
                    log.warning(
                        "gnss: an epoch of %d bytes takes %.3f s at %d Bd, longer than the %.3f s "
                        "between epochs: epochs due while the line is busy are dropped",
                        len(self._line),
                        len(self._line) / self._rate,
                        self.config.baud,
                        1.0 / self.config.rate,
                    )
                continue
            data = self._epoch(t_epoch, x, y, theta, v)
            if data is not None:
                self._line, self._line_t, self._line_sent = data, t_epoch, 0
        self._drain(t, out)
        return [LineChunk(out)] if out else []
