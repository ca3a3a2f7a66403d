"""NMEA 0183 byte stream -> GNSS observations, with pynmeagps. Never raises on any input.

Bytes arrive in arbitrary chunks (a serial read returns what is there), and **how they are chunked
never changes what is parsed**: a line is what lies between two LFs; its sentence starts at the
line's last ``$`` (anything before it is garbage, e.g. RTCM3 binary interleaved on the same port),
and only then is the line-length limit (``max_line``, the sentence without its CR LF) applied. The
buffer never holds more than ``max_line + 1`` bytes: a longer candidate is dropped at once and what
it was is remembered until the LF. A sentence with a byte beyond printable ASCII is garbage
(NMEA's checksum covers every byte; pynmeagps XORs the decoded characters and strips CR next to
the ``$``); each sentence is split and its checksum checked with pynmeagps' helpers (as
``NMEAReader.parse`` does), one of a type used below decoded as ``pynmeagps.NMEAMessage`` decodes
it (:func:`decode`: pynmeagps' payload definition, field by field through its own converter; its
time and date fields left empty: pynmeagps converts them with strptime, and never
rejects, :data:`_NOT_DECODED`), one of another type only counted; the fields pynmeagps converts
leniently are checked on the raw text: the time of day (hh < 24,
mm < 60, ss < 61), latitude/longitude (minutes < 60, degrees in range) and their hemisphere letters
(exactly N/S, E/W). A sentence that fails is rejected as ``range``. Used sentences:

GGA  position fix, fix quality -> :class:`GnssFix`; RTK state changes -> :class:`RtkTransition`
GNS  the same from the multi-constellation fix sentence (the best of its per-constellation mode
     letters gives the fix quality: R fixed, F float, D DGPS, P precise, A single, E estimated,
     M manual, S simulator, N none)
GST  position error std (latitude, longitude), attached to the next fix within ``gst_max_age``
     of receiver UTC (receivers send GST after GGA in an epoch, so a fix carries the previous
     epoch's figures); a GST with empty sigma fields (the receiver has none) is valid and forgets
     the previous figures
HDT  true heading -> :class:`GnssHeading`; only with the ``T`` flag and in [0, 360)
RMC  course and speed over ground, status A and a mode indicator other than N (no fix) or E
     (dead reckoning) -> :class:`GnssCourse`

Heights: a fix's ``alt`` is ellipsoidal (GGA/GNS altitude above mean sea level plus the geoid
separation). A receiver that leaves the separation empty gives no ellipsoidal height: ``alt`` is
nan (unknown), never the mean-sea-level height passed as ellipsoidal (30-34 m off in places). The
estimator then converts the fix at the datum's height (a ``first_fix`` datum takes
``estimator.datum.alt``); horizontal positions depend on that height only through the scale
1 + h/R (1.6e-4 for 1000 m of error, 16 mm at 100 m from the datum).

One fix per receiver epoch: a receiver that sends a fix sentence per constellation (``$GPGGA``,
``$GLGGA``, ... and maybe ``$GNGGA``, or GGA and GNS, all with the same UTC) gives one fix, not one
per sentence, so the filter never fuses one position twice. The first fix sentence of an epoch
(same UTC) is used and the rest of that epoch counted ``unusable["same_epoch"]``; once the
receiver has sent a combined (GN) solution, single-constellation ones are not used while the last
GN one is at most ``talker_hold`` old (receiver UTC; ``unusable["not_gn"]``), so GN is preferred
whatever the order within the epoch. RMC courses are filtered the same way.

Fix quality 8 (simulator mode) is no fix unless ``allow_simulation`` says otherwise (a receiver
left in demo mode must not steer the robot): ``unusable["simulation"]``.

Every line is counted once: ``sentences`` (used, by type), ``ignored`` (valid, of a type not used
here, e.g. GSV; keyed by the sentence ids pynmeagps knows, others as ``proprietary`` or ``unknown``,
so garbage with a right checksum cannot grow the counters without bound), ``unusable`` (valid but
empty: no fix, no heading, no course; counted beside ``sentences``) or ``rejected`` (corrupt:
checksum, parse, garbage, overlong, range). A garbage prefix before a line's sentence is counted
``garbage`` besides the sentence's own count.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from pynmeagps import NMEAMessage, NMEAMessageError, NMEAParseError, NMEATypeError
from pynmeagps.nmeahelpers import calc_checksum, get_parts
from pynmeagps.nmeatypes_core import GROUP, LAD, LND, NMEA_MSGIDS, NMEA_MSGIDS_PROP
from pynmeagps.nmeatypes_get import NMEA_PAYLOADS_GET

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
_WHITESPACE = b" \t\r\n\x0b\x0c"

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

_TIME = re.compile(r"(\d\d)(\d\d)(\d\d(?:\.\d+)?)")  # hhmmss[.s...]
_ANGLE = re.compile(r"(\d+)(\d\d(?:\.\d*)?)")  # (d)ddmm[.m...]
#: GNS mode letters -> fix quality, best first (a combined solution is as good as its best system)
_GNS_MODES = {
    "R": FixQuality.RTK_FIXED,
    "F": FixQuality.RTK_FLOAT,
    "D": FixQuality.DGPS,
    "P": FixQuality.PPS,
    "A": FixQuality.SINGLE,
    "E": FixQuality.ESTIMATED,
    "M": FixQuality.MANUAL,
    "N": FixQuality.INVALID,
}
#: payload fields (0: the first after the sentence id) not given to pynmeagps: the UTC time and
#: date, which it converts with datetime.strptime (the epoch 183 us instead of 201: bench_gnss_tick.py)
#: and never rejects (an invalid one becomes ""); the time is read from the raw text here
#: (time_of_day, with its range check) and the date is not used. They are passed as None, not "":
#: pynmeagps' time2utc and date2utc turn both into "" (its attribute as before), None at once by
#: the TypeError they catch, "" only after strptime has tried and failed (~10 us a sentence)
_NOT_DECODED = {"GGA": (0,), "GNS": (0,), "GST": (0,), "RMC": (0, 8)}
_NO_COURSE_MODES = ("N", "E")  # RMC mode indicator: no fix, dead reckoning
_NOT_A_FIX = (FixQuality.INVALID, FixQuality.ESTIMATED, FixQuality.MANUAL)


class _Range(ValueError):
    """A field of a well-formed sentence holds an impossible value (counted ``range``)."""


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


def _number(value: object) -> float | None:
    """A finite float, or None for an empty or non-numeric field."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    f = float(value)
    return f if math.isfinite(f) else None


@dataclass(frozen=True, slots=True)
class Sentence:
    """A decoded sentence: its talker (e.g. "GN") and its fields by pynmeagps' attribute names."""

    talker: str
    fields: dict[str, object]


def decode(talker: str, kind: str, payload: list[str | None]) -> Sentence:
    """The attributes ``pynmeagps.NMEAMessage(talker, kind, GET, payload=payload)`` sets, without the
    message object: pynmeagps' payload definition of ``kind`` (``NMEA_PAYLOADS_GET``), field by field
    through its own converter (``NMEAMessage.str2val``), lat and lon signed by N/S and E/W as it signs
    them, the fields after a short payload's end left out as it leaves them unset; a field it cannot
    convert raises what its converter raises. NMEAMessage's own machinery costs more than the
    conversions of a short sentence (an immutable object checked on every attribute set, a logger
    looked up, an exception caught per field missing): an epoch's four sentences ~3x faster
    (``tests/estimation/test_gnss_input.py`` compares the two on the sentences it feeds)."""
    fields: dict[str, object] = {}
    definition = _DEFINITIONS[kind]
    for (name, type_), value in zip(definition, payload):
        decoded = _str2val(value, type_)
        fields[name] = decoded
        if type_ == LND:  # as NMEAMessage: the sign of lon from E/W, of lat from N/S
            lon = fields.get("lon")
            if isinstance(lon, (int, float)):
                fields["lon"] = -abs(lon) if decoded == "W" else abs(lon)
        elif type_ == LAD:
            lat = fields.get("lat")
            if isinstance(lat, (int, float)):
                fields["lat"] = -abs(lat) if decoded == "S" else abs(lat)
    return Sentence(talker, fields)


def _field(msg: Sentence, name: str) -> object:
    """A decoded field, or None when the sentence is shorter (receivers drop trailing empty fields)."""
    return msg.fields.get(name)


def time_of_day(text: str) -> float | None:
    """``hhmmss[.ss]`` -> seconds since 00:00 UTC; None for an empty field. Raises :class:`_Range`
    for an impossible time (hh >= 24, mm >= 60, ss >= 61: 60 is a leap second)."""
    if not text:
        return None
    m = _TIME.fullmatch(text)
    if m is None:
        raise _Range(text)
    hours, minutes, seconds = int(m[1]), int(m[2]), float(m[3])
    if hours >= 24 or minutes >= 60 or seconds >= 61.0:
        raise _Range(text)
    return hours * 3600.0 + minutes * 60.0 + seconds


def check_coordinate(text: str, hemisphere: str, letters: str, max_degrees: float) -> None:
    """Raise :class:`_Range` unless ``text`` is empty or (d)ddmm.mmm with minutes < 60 and at most
    ``max_degrees``, with its hemisphere exactly one of ``letters`` (e.g. "NS")."""
    if not text:
        return
    m = _ANGLE.fullmatch(text)
    if m is None or hemisphere not in tuple(letters):
        raise _Range(text)
    minutes = float(m[2])
    if minutes >= 60.0 or int(m[1]) + minutes / 60.0 > max_degrees:
        raise _Range(text)


def _check_position(raw: list[str], at: int) -> None:
    """The lat, N/S, lon, E/W fields starting at ``raw[at]``."""
    check_coordinate(raw[at], raw[at + 1], "NS", 90.0)
    check_coordinate(raw[at + 2], raw[at + 3], "EW", 180.0)


def _padded(raw: list[str], count: int) -> list[str]:
    """The sentence's comma-separated fields (the address first) padded with empty ones to
    ``count`` (pynmeagps accepts a sentence cut short after its last non-empty field)."""
    return raw + [""] * (count - len(raw)) if len(raw) < count else raw


class _Epochs:
    """One used sentence per receiver epoch (UTC), combined (GN) solutions preferred.

    A sentence is refused when its UTC equals the last used one's ("same_epoch"), or when it is not
    a GN sentence and a GN one was seen at most ``hold`` seconds of UTC ago ("not_gn"). A sentence
    without a time cannot be grouped and is always used."""

    def __init__(self, hold: float) -> None:
        self.hold = hold
        self._used_utc: float | None = None
        self._gn_utc: float | None = None

    def refuse(self, utc: float | None, talker: str) -> str | None:
        if utc is None:
            return None
        if talker == "GN":
            self._gn_utc = utc
        elif self._gn_utc is not None and (utc - self._gn_utc) % SECONDS_PER_DAY <= self.hold:
            return "not_gn"
        if utc == self._used_utc:
            return "same_epoch"
        self._used_utc = utc
        return None


class GnssInput:
    """Stateful NMEA decoder for one receiver's byte stream."""

    def __init__(self, config: GnssConfig | None = None) -> None:
        self.config = config or GnssConfig()
        self._buffer = bytearray()
        # what was dropped of the current line to keep the buffer bounded (feed):
        self._lost_any = False  # some bytes
        self._lost_text = False  # some non-whitespace bytes
        self._lost_dollar = False  # the line's last '$' so far, its sentence already too long
        self._lost_prefix = False  # bytes before a '$' of the line (what a whole line counts as garbage)
        self._gst: tuple[float, float, float] | None = None  # (utc [s], sigma_east [m], sigma_north [m])
        self._rtk = RtkState.NONE
        self._fix_epochs = _Epochs(self.config.talker_hold)
        self._course_epochs = _Epochs(self.config.talker_hold)
        self.bytes_in = 0
        self.sentences: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        self.unusable: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.rtk_lost = 0
        self.rtk_regained = 0

    @property
    def rtk(self) -> RtkState:
        """The RTK state of the last fix sentence (GGA or GNS)."""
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
            self._lost_any = self._lost_text = self._lost_dollar = self._lost_prefix = False
        self._bound()
        return out

    def _too_long(self, sentence: bytes | bytearray) -> bool:
        """Whether a sentence (from its '$', without LF) is beyond ``max_line`` whatever follows: a
        single trailing CR is the terminator's and not counted."""
        n = len(sentence) - (1 if sentence.endswith(b"\r") else 0)
        return n > self.config.max_line

    def _bound(self) -> None:
        """Drop what no later byte can make part of a usable sentence, so that the buffer holds at
        most ``max_line + 1`` bytes; remember what it was (:meth:`_line` counts it at the LF)."""
        buf = self._buffer
        while self._too_long(buf):
            start = buf.rfind(b"$")
            cut = start if start > 0 else len(buf)
            if start == 0:  # the line's last '$' so far starts a sentence already too long
                self._lost_dollar = True
            elif start > 0:  # what precedes a '$': the garbage prefix a whole line would count
                self._lost_prefix = True
            self._lost_any = True
            self._lost_text = self._lost_text or bool(bytes(buf[:cut]).strip(_WHITESPACE))
            del buf[:cut]

    def _line(self, line: bytes, t: float, out: list[GnssObservation]) -> None:
        start = line.rfind(b"$")
        if start < 0:
            if self._lost_dollar:  # as the whole line: its prefix (if any) garbage, its sentence overlong
                if self._lost_prefix:
                    self.rejected["garbage"] += 1
                self.rejected["overlong"] += 1
            elif self._lost_text or line.strip(_WHITESPACE):
                self.rejected["garbage"] += 1
            return  # else a blank line
        if start > 0 or self._lost_any:
            self.rejected["garbage"] += 1  # the prefix; the sentence after it is still tried
        sentence = line[start:]
        if self._too_long(sentence):
            self.rejected["overlong"] += 1
            return
        sentence = sentence.rstrip(b"\r")
        if sentence.translate(None, _PRINTABLE):  # a byte beyond printable ASCII (module docstring)
            self.rejected["garbage"] += 1
            return
        if b"*" not in sentence:
            self.rejected["no_checksum"] += 1
            return
        try:  # pynmeagps' own split and checksum, as NMEAReader.parse does them
            content, talker, kind, payload, checksum = get_parts(sentence)
        except _PARSE_ERRORS:
            self.rejected["parse"] += 1
            return
        if checksum.upper() != calc_checksum(content):
            self.rejected["checksum"] += 1
            return
        if not talker or not kind:  # no address field: "$*00" checksums right but is no sentence
            self.rejected["parse"] += 1
            return
        handler = _HANDLERS.get(kind)
        if handler is None:  # a valid sentence of a type not fused: not decoded at all
            self.ignored[_ignored_key(kind, talker)] += 1
            return
        # the raw text of every field, the address first: the split of what lies between the '$'
        # and the '*' (one '*' only: the checksum compared equal), taken before the fields left
        # empty for pynmeagps are blanked
        raw = [kind, *payload]
        fields: list[str | None] = payload
        for i in _NOT_DECODED.get(kind, ()):
            if i < len(payload):
                fields[i] = None  # decoded to "" by pynmeagps (_NOT_DECODED)
        try:
            handler(self, decode(talker, kind, fields), raw, t, out)
        except _Range:
            self.rejected["range"] += 1
        except _PARSE_ERRORS:
            self.rejected["parse"] += 1

    def _gga(self, msg: Sentence, fields: list[str], t: float, out: list[GnssObservation]) -> None:
        raw = _padded(fields, 15)
        try:
            quality = FixQuality(int(raw[6]))
        except ValueError:
            raise _Range(raw[6]) from None
        self._fix(msg, raw, "GGA", quality, t, out)

    def _gns(self, msg: Sentence, fields: list[str], t: float, out: list[GnssObservation]) -> None:
        raw = _padded(fields, 14)
        modes = raw[6]
        if not modes or any(c not in _GNS_MODES and c != "S" for c in modes):
            raise _Range(modes)
        if "S" in modes:  # a receiver in simulator mode says so for every system
            quality = FixQuality.SIMULATION
        else:
            quality = min((_GNS_MODES[c] for c in modes), key=list(_GNS_MODES.values()).index)
        self._fix(msg, raw, "GNS", quality, t, out)

    def _fix(
        self,
        msg: Sentence,
        raw: list[str],
        kind: str,
        quality: FixQuality,
        t: float,
        out: list[GnssObservation],
    ) -> None:
        """A GGA or GNS sentence (their fields 1-5 and 7 agree: time, position, satellites)."""
        utc = time_of_day(raw[1])
        _check_position(raw, 2)
        lat, lon = _number(_field(msg, "lat")), _number(_field(msg, "lon"))
        num_sv = _number(_field(msg, "numSV"))
        refused = self._fix_epochs.refuse(utc, msg.talker)
        if refused is not None:
            self.sentences[kind] += 1
            self.unusable[refused] += 1
            return
        simulated = quality is FixQuality.SIMULATION and not self.config.allow_simulation
        claims_fix = quality not in _NOT_A_FIX
        if claims_fix and (lat is None or lon is None):
            self.rejected["parse"] += 1  # a fix quality with a malformed position: corrupt, not "no fix"
            return
        usable = (
            claims_fix
            and not simulated
            and (num_sv is None or num_sv >= self.config.min_satellites)
            and lat is not None
            and lon is not None
        )
        rtk = RtkState.of(quality) if usable else RtkState.NONE
        if rtk is not self._rtk:
            event = RtkTransition(t, self._rtk, rtk)
            self.rtk_lost += event.lost
            self.rtk_regained += event.regained
            self._rtk = rtk
            out.append(event)
        self.sentences[kind] += 1
        if not usable or lat is None or lon is None:
            self.unusable["simulation" if simulated else "no_fix"] += 1
            return
        alt, sep = _number(_field(msg, "alt")), _number(_field(msg, "sep"))
        sigma_e = sigma_n = None
        if self.config.use_gst and self._gst is not None and utc is not None:
            gst_utc, se, sn = self._gst
            if (utc - gst_utc) % SECONDS_PER_DAY <= self.config.gst_max_age:
                sigma_e, sigma_n = se, sn
        hdop = _number(_field(msg, "HDOP"))
        out.append(
            GnssFix(
                t=t,
                utc=utc,
                lat=lat,
                lon=lon,
                alt=alt + sep if alt is not None and sep is not None else math.nan,
                quality=quality,
                num_sv=int(num_sv) if num_sv is not None else 0,
                hdop=hdop,
                sigma_east=sigma_e,
                sigma_north=sigma_n,
            )
        )

    def _gst_sentence(self, msg: Sentence, fields: list[str], t: float, out: list[GnssObservation]) -> None:
        raw = _padded(fields, 9)
        utc = time_of_day(raw[1])
        s_lat, s_lon = _number(_field(msg, "stdLat")), _number(_field(msg, "stdLong"))
        if utc is None or s_lat is None or s_lon is None or s_lat < 0.0 or s_lon < 0.0:
            self.sentences["GST"] += 1
            self.unusable["no_sigma"] += 1
            self._gst = None  # the receiver has no figures for this epoch: the old ones do not apply
            return
        if s_lat > MAX_SIGMA or s_lon > MAX_SIGMA:
            self._gst = None
            raise _Range(raw[6])
        self.sentences["GST"] += 1
        self._gst = (utc, s_lon, s_lat)

    def _hdt(self, msg: Sentence, fields: list[str], t: float, out: list[GnssObservation]) -> None:
        raw = _padded(fields, 3)
        heading = _number(_field(msg, "headingT"))
        if raw[1] and heading is None:
            raise _Range(raw[1])
        if heading is not None and (raw[2] != "T" or not 0.0 <= heading < 360.0):
            raise _Range(raw[1])  # not a true heading, or not a heading at all
        self.sentences["HDT"] += 1
        if heading is None:
            self.unusable["no_heading"] += 1
            return
        out.append(GnssHeading(t=t, yaw=yaw_from_true_heading(heading), heading_deg=heading))

    def _rmc(self, msg: Sentence, fields: list[str], t: float, out: list[GnssObservation]) -> None:
        raw = _padded(fields, 14)
        utc = time_of_day(raw[1])
        _check_position(raw, 3)
        speed, cog = _number(_field(msg, "spd")), _number(_field(msg, "cog"))
        lat, lon = _number(_field(msg, "lat")), _number(_field(msg, "lon"))
        self.sentences["RMC"] += 1
        if (
            raw[2] != "A"
            or raw[12][:1] in _NO_COURSE_MODES
            or speed is None
            or cog is None
            or lat is None
            or lon is None
        ):
            self.unusable["no_course"] += 1
            return
        refused = self._course_epochs.refuse(utc, msg.talker)
        if refused is not None:
            self.unusable[refused] += 1
            return
        out.append(
            GnssCourse(
                t=t,
                utc=utc,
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


_Handler = Callable[[GnssInput, Sentence, list[str], float, list[GnssObservation]], None]
_HANDLERS: dict[str, _Handler] = {
    "GGA": GnssInput._gga,
    "GNS": GnssInput._gns,
    "GST": GnssInput._gst_sentence,
    "HDT": GnssInput._hdt,
    "RMC": GnssInput._rmc,
}

#: the payload definitions of the sentences decoded (flat: none of them has a repeated group)
_DEFINITIONS = {kind: tuple(NMEA_PAYLOADS_GET[kind].items()) for kind in _HANDLERS}
assert all(name[-4:] != GROUP for d in _DEFINITIONS.values() for name, _ in d)
_str2val = NMEAMessage.str2val
