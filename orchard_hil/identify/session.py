"""What identification needs from a session log, as arrays on the session clock [s].

Reads a :class:`orchard_hil.log.reader.Session` (already opened; a truncated one up to its cut):
``/control/command`` (what was sent), ``/chassis/odometry``, ``/chassis/imu``, ``/chassis/status``
(mode and ``last_command_counter``), the drive commands' rolling counters decoded from
``/raw/chassis/tx``, and GNSS positions and dual-antenna headings parsed from ``/raw/gnss/rx``
(pynmeagps; pymap3d to a local ENU frame about the first fix). The geometric track width is the
session's ``[limits] track_width``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d
from numpy.typing import NDArray
from pynmeagps import NMEAReader

from orchard_hil.estimation.geodesy import yaw_from_true_heading
from orchard_hil.identify.fit import IdentifyError
from orchard_hil.log.reader import Session
from protocols.framing import FrameDecoder
from protocols.messages import DriveCommand, known_command_age

Array = NDArray[np.float64]

#: the topics without which there is nothing to identify
REQUIRED = ("/control/command", "/chassis/odometry", "/chassis/imu")
#: the E2E rolling counter's modulus (protocols/SPEC.md: 4 bits)
COUNTER_MODULUS = 16
#: GGA quality of an RTK-fixed position, the only one precise enough for the lateral fit
RTK_FIXED = 4
#: [m/s] per knot (RMC's speed over ground)
KNOT = 0.514444


@dataclass
class SessionData:
    """The arrays one identification uses. Times [s] from the session log's first message."""

    track_width: float  # [m] geometric L
    cmd_t: Array
    cmd_v: Array
    cmd_w: Array
    odo_t: Array
    v_left: Array
    v_right: Array
    imu_t: Array
    yaw_rate: Array
    status_t: Array = field(default_factory=lambda: np.empty(0))
    status_counter: NDArray[np.int64] = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    status_enabled: NDArray[np.bool_] = field(default_factory=lambda: np.empty(0, dtype=bool))
    status_age: Array = field(default_factory=lambda: np.empty(0))  # [s] command_age; NaN: not known
    sent_t: Array = field(default_factory=lambda: np.empty(0))
    sent_counter: NDArray[np.int64] = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    gnss_t: Array = field(default_factory=lambda: np.empty(0))
    gnss_x: Array = field(default_factory=lambda: np.empty(0))
    gnss_y: Array = field(default_factory=lambda: np.empty(0))
    heading_t: Array = field(default_factory=lambda: np.empty(0))
    heading: Array = field(default_factory=lambda: np.empty(0))
    course_t: Array = field(default_factory=lambda: np.empty(0))  # [s] RMC arrivals with a course
    course_speed: Array = field(default_factory=lambda: np.empty(0))  # [m/s] their speed over ground
    truncated: bool = False
    notes: list[str] = field(default_factory=list)


def _known_age(value: object) -> float:
    """A logged ``command_age`` [s], NaN when absent (older logs) or not known (SPEC.md 8.4)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        return math.nan
    age = known_command_age(float(value))
    return math.nan if age is None else age


def _columns(session: Session, topic: str, names: list[str], t0: int) -> dict[str, Array]:
    rows = [m for m in session.iter_messages(topic)]
    out = {"t": np.array([(m.t_ns - t0) * 1e-9 for m in rows])}
    for name in names:
        out[name] = np.array([_number(m.payload.get(name)) for m in rows], dtype=float)
    return out


def _number(value: object) -> float:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def _finite(*arrays: Array) -> NDArray[np.bool_]:
    ok = np.ones(arrays[0].shape, dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a)
    return ok


def read_session_data(session: Session) -> SessionData:
    """The identification arrays of ``session``; :class:`IdentifyError` (one line) naming what is
    missing when the log cannot be used (e.g. a log of ``orchard-hil simulate``, with no chassis)."""
    missing = [t for t in REQUIRED if session.count(t) == 0]
    if missing:
        simulated = session.count("/truth") > 0 or session.count("/chassis/odometry") == 0
        what = (
            "a log of a simulation (`orchard-hil simulate`: no chassis, no telemetry)"
            if simulated
            else "a log"
        )
        raise IdentifyError(
            f"{session.path}: {what}: missing {', '.join(missing)}; identification needs the drive "
            "commands and the chassis's wheel odometry and gyro (a log of `orchard-hil run` or "
            "`orchard-hil emulate --check`)"
        )
    t0 = session.start_ns
    config = session.config or {}
    limits = config.get("limits", {}) if isinstance(config, dict) else {}
    track = limits.get("track_width") if isinstance(limits, dict) else None
    notes: list[str] = []
    if not isinstance(track, (int, float)) or not track > 0:
        track = 0.6
        notes.append("no [limits] track_width in the log's config: geometric L = 0.6 m assumed")
    cmd = _columns(session, "/control/command", ["v", "w"], t0)
    odo = _columns(session, "/chassis/odometry", ["v_left", "v_right"], t0)
    imu = _columns(session, "/chassis/imu", ["yaw_rate"], t0)
    ok = _finite(cmd["v"], cmd["w"])
    okd = _finite(odo["v_left"], odo["v_right"])
    oki = _finite(imu["yaw_rate"])
    data = SessionData(
        track_width=float(track),
        cmd_t=cmd["t"][ok],
        cmd_v=cmd["v"][ok],
        cmd_w=cmd["w"][ok],
        odo_t=odo["t"][okd],
        v_left=odo["v_left"][okd],
        v_right=odo["v_right"][okd],
        imu_t=imu["t"][oki],
        yaw_rate=imu["yaw_rate"][oki],
        truncated=session.truncated,
        notes=notes,
    )
    status = list(session.iter_messages("/chassis/status"))
    if status:
        data.status_t = np.array([(m.t_ns - t0) * 1e-9 for m in status])
        data.status_counter = np.array([int(m.payload.get("last_command_counter", -1)) for m in status])
        data.status_enabled = np.array([m.payload.get("mode") == "ENABLED" for m in status])
        data.status_age = np.array([_known_age(m.payload.get("command_age")) for m in status])
    else:
        notes.append("no /chassis/status: no counter round trip, the whole log is taken as driven")
    _read_sent(session, t0, data)
    _read_gnss(session, t0, data)
    return data


def _read_sent(session: Session, t0: int, data: SessionData) -> None:
    """Drive commands' times and rolling counters, decoded from the logged frames."""
    from protocols import codec

    decoder = FrameDecoder()
    times, counters = [], []
    for m in session.iter_messages("/raw/chassis/tx"):
        if not isinstance(m.payload, (bytes, bytearray)):
            continue
        for can_id, payload in decoder.feed(bytes(m.payload)):
            try:
                message, counter = codec.decode(can_id, payload)
            except Exception:  # a frame this build cannot decode: not a drive command we can match
                continue
            if isinstance(message, DriveCommand):
                times.append((m.t_ns - t0) * 1e-9)
                counters.append(counter)
    if not times:
        data.notes.append("no decodable drive frames on /raw/chassis/tx: no counter round trip")
        return
    data.sent_t = np.array(times)
    data.sent_counter = np.array(counters, dtype=np.int64)


def _read_gnss(session: Session, t0: int, data: SessionData) -> None:
    chunks = [
        ((m.t_ns - t0) * 1e-9, bytes(m.payload))
        for m in session.iter_messages("/raw/gnss/rx")
        if isinstance(m.payload, (bytes, bytearray))
    ]
    parse_gnss(chunks, data)


def parse_gnss(chunks: list[tuple[float, bytes]], data: SessionData) -> None:
    """RTK-fixed positions (GGA), dual-antenna headings (HDT) and speeds over ground (RMC, valid
    with a course) from NMEA chunks (arrival time [s], bytes) into ``data``."""
    pos_t, lat, lon, head_t, head = [], [], [], [], []
    course_t, course_speed = [], []
    for t, payload in chunks:
        for line in payload.split(b"\r\n"):
            if not line.startswith(b"$"):
                continue
            try:
                msg = NMEAReader.parse(line + b"\r\n")
            except Exception:  # a damaged sentence: the receiver's next epoch will do
                continue
            ident = getattr(msg, "msgID", "")
            if ident == "GGA" and getattr(msg, "quality", 0) == RTK_FIXED:
                if isinstance(msg.lat, float) and isinstance(msg.lon, float):
                    pos_t.append(t)
                    lat.append(msg.lat)
                    lon.append(msg.lon)
            elif ident == "HDT" and isinstance(getattr(msg, "headingT", None), float):
                head_t.append(t)
                head.append(yaw_from_true_heading(msg.headingT))
            elif (
                ident == "RMC"
                and getattr(msg, "status", "") == "A"
                and isinstance(getattr(msg, "spd", None), float)
                and isinstance(getattr(msg, "cog", None), float)
            ):
                course_t.append(t)
                course_speed.append(msg.spd * KNOT)
    if pos_t:
        e, n, _ = pymap3d.geodetic2enu(np.array(lat), np.array(lon), 0.0, lat[0], lon[0], 0.0)
        data.gnss_t, data.gnss_x, data.gnss_y = np.array(pos_t), np.asarray(e), np.asarray(n)
    else:
        data.notes.append("no RTK-fixed GNSS positions: ICR offset and skid not identified")
    if course_t:
        data.course_t, data.course_speed = np.array(course_t), np.array(course_speed)
    if head_t:
        data.heading_t, data.heading = np.array(head_t), np.unwrap(np.array(head))
    else:
        data.notes.append(
            "no GNSS heading (HDT): gyro scale and track factor not separated (gyro scale 1 assumed)"
        )
