"""NMEA 0183 sentences as a u-blox ZED-F9P class receiver writes them (NMEA 4.1, high precision).

Pure formatting: a :class:`Fix` in, bytes out. Positions carry 7 decimals of arc minutes
(0.19 mm of latitude), as the F9P's high-precision NMEA mode does, so a receiver's position can be
reproduced to well under a millimetre. Each sentence ends with its checksum and CR LF.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass

KNOTS_PER_MPS = 3600.0 / 1852.0  # [kn/(m/s)]

#: GGA fix quality -> RMC/GNS mode indicator
_MODE = {0: "N", 1: "A", 2: "D", 4: "R", 5: "F"}


@dataclass(frozen=True, slots=True)
class Fix:
    """One receiver epoch: what GGA, RMC, GST and HDT report.

    ``quality`` is the GGA fix quality (0 none, 1 single, 2 DGPS, 4 RTK fixed, 5 RTK float); with 0
    the position fields are sent empty. ``heading`` is the dual-antenna true heading [deg from north,
    clockwise] or None for no HDT.
    """

    utc: _dt.datetime
    lat: float  # [deg] WGS84
    lon: float  # [deg]
    alt_msl: float  # [m] above mean sea level
    geoid_separation: float  # [m]
    quality: int
    satellites: int
    hdop: float
    speed: float  # [m/s] over ground
    course: float | None  # [deg] true course over ground, None when not moving
    sigma_lat: float  # [m] 1-sigma, as reported in GST
    sigma_lon: float  # [m]
    sigma_alt: float  # [m]
    heading: float | None = None  # [deg]


def checksum(body: str) -> str:
    """The two hex digits of the XOR of every character between '$' and '*'."""
    value = 0
    for ch in body.encode("ascii"):
        value ^= ch
    return f"{value:02X}"


def sentence(body: str) -> bytes:
    """``$body*CS\\r\\n``."""
    return f"${body}*{checksum(body)}\r\n".encode("ascii")


def format_angle(value: float, degree_digits: int) -> tuple[str, bool]:
    """``value`` [deg] as NMEA (d)ddmm.mmmmmmm and whether it is negative (S or W).

    Rounded once in integer units of 1e-7 minute so 59.99999999' carries into the degrees.
    """
    units = round(abs(value) * 60.0 * 1e7)
    degrees, minute_units = divmod(units, 60 * 10**7)
    whole_minutes, fraction = divmod(minute_units, 10**7)
    return f"{degrees:0{degree_digits}d}{whole_minutes:02d}.{fraction:07d}", value < 0


def format_time(utc: _dt.datetime) -> tuple[str, str]:
    """(hhmmss.ss, ddmmyy) of ``utc``, rounded to the centisecond."""
    centis = round(utc.microsecond / 10_000)
    stamp = utc.replace(microsecond=0) + _dt.timedelta(milliseconds=10 * centis)
    return f"{stamp:%H%M%S}.{stamp.microsecond // 10_000:02d}", f"{stamp:%d%m%y}"


def _position(fix: Fix) -> str:
    """``lat,N|S,lon,E|W`` of a fix."""
    lat, south = format_angle(fix.lat, 2)
    lon, west = format_angle(fix.lon, 3)
    return f"{lat},{'S' if south else 'N'},{lon},{'W' if west else 'E'}"


def gga(talker: str, fix: Fix) -> bytes:
    """GGA: time, position, fix quality, satellites, HDOP, altitude, geoid separation, DGPS age."""
    time, _ = format_time(fix.utc)
    if fix.quality == 0:
        return sentence(f"{talker}GGA,{time},,,,,0,{fix.satellites:02d},99.99,,,,,,")
    age, station = ("1.0", "0000") if fix.quality in (2, 4, 5) else ("", "")
    return sentence(
        f"{talker}GGA,{time},{_position(fix)},{fix.quality},{fix.satellites:02d},"
        f"{fix.hdop:.2f},{fix.alt_msl:.4f},M,"
        f"{fix.geoid_separation:.4f},M,{age},{station}"
    )


def rmc(talker: str, fix: Fix) -> bytes:
    """RMC (NMEA 4.1): time, status, position, speed [kn], course [deg], date, mode, nav status."""
    time, date = format_time(fix.utc)
    if fix.quality == 0:
        return sentence(f"{talker}RMC,{time},V,,,,,,,{date},,,N,V")
    course = "" if fix.course is None else f"{fix.course % 360.0:.2f}"
    return sentence(
        f"{talker}RMC,{time},A,{_position(fix)},{fix.speed * KNOTS_PER_MPS:.3f},{course},"
        f"{date},,,{_MODE[fix.quality]},V"
    )


def gst(talker: str, fix: Fix) -> bytes:
    """GST: pseudorange RMS and the 1-sigma error ellipse and per-axis sigmas [m]."""
    time, _ = format_time(fix.utc)
    if fix.quality == 0:
        return sentence(f"{talker}GST,{time},,,,,,,")
    major = max(fix.sigma_lat, fix.sigma_lon)
    minor = min(fix.sigma_lat, fix.sigma_lon)
    orient = 0.0 if fix.sigma_lat >= fix.sigma_lon else 90.0
    rms = math.hypot(fix.sigma_lat, fix.sigma_lon)
    return sentence(
        f"{talker}GST,{time},{rms:.3f},{major:.3f},{minor:.3f},{orient:.1f},"
        f"{fix.sigma_lat:.3f},{fix.sigma_lon:.3f},{fix.sigma_alt:.3f}"
    )


def hdt(talker: str, fix: Fix) -> bytes:
    """HDT: true heading [deg]; empty when the receiver has no heading solution."""
    heading = "" if fix.heading is None or fix.quality == 0 else f"{round(fix.heading, 3) % 360.0:.3f}"
    return sentence(f"{talker}HDT,{heading},T")


def epoch(talker: str, fix: Fix, with_heading: bool = True) -> bytes:
    """One epoch's sentences in the order a receiver sends them: RMC, GGA, GST, HDT."""
    out = rmc(talker, fix) + gga(talker, fix) + gst(talker, fix)
    return out + hdt(talker, fix) if with_heading else out
