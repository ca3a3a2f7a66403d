"""NMEA 0183 byte stream -> GNSS observations, with pynmeagps. Never raises on any input.

Bytes arrive in arbitrary chunks (a serial read returns what is there); complete lines are cut at
LF, CR is stripped, anything before the last ``$`` of a line is discarded as garbage, so is a
sentence with a byte beyond printable ASCII (NMEA's checksum covers every byte; pynmeagps XORs the
decoded characters and strips CR next to the ``$``), and each sentence is parsed by
``pynmeagps.NMEAReader.parse`` with checksum validation. Used sentences:

GGA  position fix, fix quality -> :class:`GnssFix`; RTK state changes -> :class:`RtkTransition`
GST  position error std (latitude, longitude), attached to the next fix within ``gst_max_age``
     of receiver UTC (receivers send GST after GGA in an epoch, so a fix carries the previous
     epoch's figures)
HDT  true heading -> :class:`GnssHeading`
RMC  course and speed over ground, status A -> :class:`GnssCourse`

Every line is counted once: ``sentences`` (used, by type), ``ignored`` (valid, of a type not used
here, e.g. GSV; keyed by the sentence ids pynmeagps knows, others as ``proprietary`` or ``unknown``,
so garbage with a right checksum cannot grow the counters without bound), ``unusable`` (valid but
empty: no fix, no heading, no course) or ``rejected`` (corrupt: checksum, parse, garbage, overlong,
range).
"""

from __future__ import annotations

import datetime
import math
from collections import Counter
from dataclasses import dataclass

from pynmeagps import VALCKSUM, NMEAMessageError, NMEAParseError, NMEAReader, NMEATypeError
from pynmeagps.nmeatypes_core import NMEA_MSGIDS, NMEA_MSGIDS_PROP

from orchard_hil.estimation.config import GnssConfig
from orchard_hil.estimation.geodesy import yaw_from_true_heading
from orchard_hil.estimation.observations import (
    FixQuality,
    GnssCourse,
    GnssFix,
    GnssHeading,
    GnssObservation,
    RtkState,
    RtkTransition,
)

KNOT = 1852.0 / 3600.0  # [m/s]
SECONDS_PER_DAY = 86400.0
# [m] a GST position std beyond this is no measurement: squared into the filter's covariance it
# overflows (1e155 does); such a GST is rejected ("range") and forgotten
MAX_SIGMA = 1e5
_PRINTABLE = bytes(range(0x20, 0x7F))  # what an NMEA 0183 sentence is made of

# pynmeagps raises its own errors for malformed sentences; the others come from field conversions
# of hostile input. Each is counted under "parse", never propagated.
_PARSE_ERRORS = (
    NMEAParseError,
    NMEAMessageError,
    NMEATypeError,
    ValueError,
    TypeError,
    IndexError,
    KeyError,
    AttributeError,
    UnicodeDecodeError,
    OverflowError,
)


@dataclass(frozen=True, slots=True)
class GnssInputCounters:
    """A snapshot of :class:`GnssInput`'s counts."""

    bytes_in: int
    sentences: dict[str, int]
    ignored: dict[str, int]
    unusable: dict[str, int]
    rejected: dict[str, int]
    rtk_lost: int
    rtk_regained: int


def _seconds_of_day(value: object) -> float | None:
    if isinstance(value, datetime.time):
        return value.hour * 3600.0 + value.minute * 60.0 + value.second + value.microsecond * 1e-6
    return None


def _number(value: object) -> float | None:
    """A finite float, or None for an empty or non-numeric field."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    f = float(value)
    return f if math.isfinite(f) else None


class GnssInput:
    """Stateful NMEA decoder for one receiver's byte stream."""

    def __init__(self, config: GnssConfig | None = None) -> None:
        self.config = config or GnssConfig()
        self._buffer = bytearray()
        self._gst: tuple[float, float, float] | None = None  # (utc [s], sigma_east [m], sigma_north [m])
        self._rtk = RtkState.NONE
        self.bytes_in = 0
        self.sentences: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        self.unusable: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.rtk_lost = 0
        self.rtk_regained = 0

    @property
    def rtk(self) -> RtkState:
        """The RTK state of the last GGA."""
        return self._rtk

    def counters(self) -> GnssInputCounters:
        return GnssInputCounters(
            self.bytes_in,
            dict(self.sentences),
            dict(self.ignored),
            dict(self.unusable),
            dict(self.rejected),
            self.rtk_lost,
            self.rtk_regained,
        )

    def feed(self, chunk: bytes, t_arrival: float) -> list[GnssObservation]:
        """Consume ``chunk`` (any bytes, any split) that arrived at ``t_arrival`` [s]; return the
        observations of the lines it completed, in order."""
        self.bytes_in += len(chunk)
        self._buffer += chunk
        out: list[GnssObservation] = []
        while True:
            end = self._buffer.find(b"\n")
            if end < 0:
                break
            line = bytes(self._buffer[:end])
            del self._buffer[: end + 1]
            self._line(line, t_arrival, out)
        if len(self._buffer) > self.config.max_line:
            start = self._buffer.rfind(b"$")
            self.rejected["overlong"] += 1
            # keep a sentence that may just have started; drop the rest
            del self._buffer[
                : start
                if start > 0 and len(self._buffer) - start <= self.config.max_line
                else len(self._buffer)
            ]
        return out

    def _line(self, line: bytes, t: float, out: list[GnssObservation]) -> None:
        line = line.rstrip(b"\r")
        if not line.strip():
            return
        if len(line) > self.config.max_line:
            self.rejected["overlong"] += 1
            return
        start = line.rfind(b"$")
        if start < 0:
            self.rejected["garbage"] += 1
            return
        if start > 0:
            self.rejected["garbage"] += 1  # the prefix; the sentence after it is still tried
            line = line[start:]
        if line.translate(None, _PRINTABLE):  # a byte beyond printable ASCII (module docstring)
            self.rejected["garbage"] += 1
            return
        if b"*" not in line:
            self.rejected["no_checksum"] += 1
            return
        try:
            msg = NMEAReader.parse(line + b"\r\n", validate=VALCKSUM)
        except NMEAParseError as err:
            self.rejected["checksum" if "checksum" in str(err) else "parse"] += 1
            return
        except _PARSE_ERRORS:
            self.rejected["parse"] += 1
            return
        if msg is None:
            self.rejected["parse"] += 1
            return
        kind = getattr(msg, "msgID", "")
        try:
            handler = _HANDLERS.get(kind)
            if handler is None:
                self.ignored[_ignored_key(kind, getattr(msg, "talker", ""))] += 1
                return
            handler(self, msg, t, out)
        except _PARSE_ERRORS:
            self.rejected["parse"] += 1

    def _gga(self, msg, t: float, out: list[GnssObservation]) -> None:
        try:
            quality = FixQuality(int(msg.quality))
        except (ValueError, TypeError):
            self.rejected["range"] += 1
            return
        lat, lon = _number(msg.lat), _number(msg.lon)
        num_sv = _number(msg.numSV)
        claims_fix = quality not in (FixQuality.INVALID, FixQuality.ESTIMATED, FixQuality.MANUAL)
        if claims_fix and None in (lat, lon):
            self.rejected["parse"] += 1  # a fix quality with a malformed position: corrupt, not "no fix"
            return
        usable = claims_fix and (num_sv is None or num_sv >= self.config.min_satellites)
        rtk = RtkState.of(quality) if usable else RtkState.NONE
        if rtk is not self._rtk:
            event = RtkTransition(t, self._rtk, rtk)
            self.rtk_lost += event.lost
            self.rtk_regained += event.regained
            self._rtk = rtk
            out.append(event)
        if not usable:
            self.sentences["GGA"] += 1
            self.unusable["no_fix"] += 1
            return
        assert lat is not None and lon is not None  # usable implies claims_fix, and that both are numbers
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            self.rejected["range"] += 1
            return
        self.sentences["GGA"] += 1
        alt, sep = _number(msg.alt), _number(msg.sep)
        utc = _seconds_of_day(msg.time)
        sigma_e = sigma_n = None
        if self.config.use_gst and self._gst is not None and utc is not None:
            gst_utc, se, sn = self._gst
            if (utc - gst_utc) % SECONDS_PER_DAY <= self.config.gst_max_age:
                sigma_e, sigma_n = se, sn
        out.append(
            GnssFix(
                t=t,
                utc=utc,
                lat=lat,
                lon=lon,
                alt=(alt + (sep or 0.0)) if alt is not None else math.nan,
                quality=quality,
                num_sv=int(num_sv) if num_sv is not None else 0,
                hdop=_number(msg.HDOP),
                sigma_east=sigma_e,
                sigma_north=sigma_n,
            )
        )

    def _gst_sentence(self, msg, t: float, out: list[GnssObservation]) -> None:
        utc = _seconds_of_day(msg.time)
        s_lat, s_lon = _number(msg.stdLat), _number(msg.stdLong)
        if utc is None or s_lat is None or s_lon is None or s_lat < 0.0 or s_lon < 0.0:
            self.sentences["GST"] += 1
            self.unusable["no_sigma"] += 1
            return
        if s_lat > MAX_SIGMA or s_lon > MAX_SIGMA:
            self.rejected["range"] += 1
            self._gst = None
            return
        self.sentences["GST"] += 1
        self._gst = (utc, s_lon, s_lat)

    def _hdt(self, msg, t: float, out: list[GnssObservation]) -> None:
        heading = _number(msg.headingT)
        self.sentences["HDT"] += 1
        if heading is None:
            self.unusable["no_heading"] += 1
            return
        out.append(GnssHeading(t=t, yaw=yaw_from_true_heading(heading), heading_deg=heading))

    def _rmc(self, msg, t: float, out: list[GnssObservation]) -> None:
        self.sentences["RMC"] += 1
        speed, cog = _number(msg.spd), _number(msg.cog)
        lat, lon = _number(msg.lat), _number(msg.lon)
        if msg.status != "A" or speed is None or cog is None or lat is None or lon is None:
            self.unusable["no_course"] += 1
            return
        out.append(
            GnssCourse(
                t=t,
                utc=_seconds_of_day(msg.time),
                speed=speed * KNOT,
                yaw=yaw_from_true_heading(cog),
                lat=lat,
                lon=lon,
            )
        )


def _ignored_key(kind: str, talker: str) -> str:
    """The counter key of a valid sentence of a type not used here: one of a bounded set."""
    if kind in NMEA_MSGIDS or kind in NMEA_MSGIDS_PROP:
        return kind
    return "proprietary" if talker == "P" else "unknown"


_HANDLERS = {
    "GGA": GnssInput._gga,
    "GST": GnssInput._gst_sentence,
    "HDT": GnssInput._hdt,
    "RMC": GnssInput._rmc,
}
