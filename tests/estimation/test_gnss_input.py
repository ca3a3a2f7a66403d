"""NMEA byte stream -> observations, against real receivers' logs and gpsd's decoding of them."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from orchard_hil.estimation.config import GnssConfig
from orchard_hil.estimation.gnss_input import GnssInput
from orchard_hil.estimation.observations import (
    FixQuality,
    GnssCourse,
    GnssFix,
    GnssHeading,
    RtkState,
    RtkTransition,
)

NMEA_DIR = Path(__file__).resolve().parents[1] / "data" / "nmea"
LOGS = ["ublox-zed-f9p-nmea.log", "hemi.log", "skytraq-dgps.log"]


def nmea(body: str) -> bytes:
    cs = 0
    for ch in body.encode():
        cs ^= ch
    return f"${body}*{cs:02X}\r\n".encode()


def gga(
    time="120000.00", quality=4, lat="4418.3672000", ns="N", lon="08603.2934000", ew="E", sats="18"
) -> bytes:
    return nmea(f"GNGGA,{time},{lat},{ns},{lon},{ew},{quality},{sats},0.70,450.0000,M,0.0000,M,1.0,0000")


def gst(time="120000.00", s_lat=0.03, s_lon=0.02) -> bytes:
    return nmea(f"GNGST,{time},0.036,0.030,0.020,0.0,{s_lat:.3f},{s_lon:.3f},0.040")


def gpsd_fixes(path: Path) -> set[tuple[float, float]]:
    out = set()
    for line in path.read_text().splitlines():
        if line.startswith('{"class":"TPV"'):
            tpv = json.loads(line)
            if "lat" in tpv:
                out.add((tpv["lat"], tpv["lon"]))
    return out


@pytest.mark.parametrize("name", LOGS)
def test_real_logs_agree_with_gpsd(name):
    data = (NMEA_DIR / name).read_bytes()
    g = GnssInput()
    obs = g.feed(data, 0.0)
    mine = [(o.lat, o.lon) for o in obs if isinstance(o, GnssFix)]
    theirs = gpsd_fixes(NMEA_DIR / f"{name}.chk")
    assert theirs, "gpsd reports fixes for every log"
    # gpsd prints 9 decimals; pynmeagps rounds to 10: the same position within half a unit of the
    # 9th + rounding
    tol = 0.5e-9 + 1e-10

    def near(p, pool):
        return any(abs(p[0] - a) <= tol and abs(p[1] - b) <= tol for a, b in pool)

    assert all(near(p, mine) for p in theirs), "every gpsd fix is one of ours"
    assert all(near(p, theirs) for p in mine), "every fix of ours is one of gpsd's"
    counts = g.counters()
    comment_lines = sum(1 for line in data.splitlines() if line.startswith(b"#"))
    assert counts.rejected == {"garbage": comment_lines}  # the logs' '#' comment lines, nothing else
    lines = sum(1 for line in data.splitlines() if line.strip())
    accounted = sum(counts.sentences.values()) + sum(counts.ignored.values()) + sum(counts.rejected.values())
    assert accounted == lines


@functools.cache
def _skytraq_whole() -> tuple[bytes, list]:
    """A real receiver's log and what one feed of it yields (the same for every example)."""
    data = (NMEA_DIR / "skytraq-dgps.log").read_bytes()
    return data, GnssInput().feed(data, 0.0)


@settings(max_examples=8)
@given(st.lists(st.integers(1, 400), min_size=1, max_size=60))
def test_chunking_does_not_change_the_result(sizes):
    data, whole = _skytraq_whole()
    g = GnssInput()
    pieces, i, k = [], 0, 0
    while i < len(data):
        n = sizes[k % len(sizes)]
        pieces.extend(g.feed(data[i : i + n], 0.0))
        i, k = i + n, k + 1
    assert pieces == whole


def test_hemisphere_heading_and_empty_fields():
    g = GnssInput()
    obs = g.feed((NMEA_DIR / "hemi.log").read_bytes(), 0.0)
    headings = [o for o in obs if isinstance(o, GnssHeading)]
    assert [round(h.heading_deg, 2) for h in headings][:3] == [274.07, 274.04, 274.12]
    assert headings[0].yaw == pytest.approx(math.radians(90.0 - 274.07 + 360.0))
    assert g.unusable["no_heading"] == 211 and g.unusable["no_fix"] > 0


def test_gst_is_attached_to_the_next_fix_within_its_age():
    g = GnssInput(GnssConfig(gst_max_age=0.15))
    first = g.feed(gga("120000.00"), 1.0)
    g.feed(gst("120000.00", 0.03, 0.02), 1.0)
    (fix,) = [o for o in g.feed(gga("120000.10"), 1.1) if isinstance(o, GnssFix)]
    assert (fix.sigma_east, fix.sigma_north) == (0.02, 0.03)
    assert next(o for o in first if isinstance(o, GnssFix)).sigma_east is None
    (late,) = g.feed(gga("120000.50"), 1.5)
    assert isinstance(late, GnssFix) and late.sigma_east is None  # GST of 0.5 s ago is too old


def test_fix_fields_and_rtk_transitions():
    g = GnssInput()
    obs = g.feed(gga(quality=4), 1.0)
    assert isinstance(obs[0], RtkTransition) and obs[0].regained and obs[0].current is RtkState.FIXED
    fix = obs[1]
    assert isinstance(fix, GnssFix)
    assert fix.quality is FixQuality.RTK_FIXED and fix.rtk is RtkState.FIXED and fix.t == 1.0
    assert fix.lat == pytest.approx(44.30612) and fix.lon == pytest.approx(86.05489) and fix.alt == 450.0
    assert fix.utc == 12 * 3600.0 and fix.num_sv == 18
    assert g.feed(gga(quality=4, time="120000.10"), 1.1)[0] == fix.__class__(
        **{**_fields(fix), "t": 1.1, "utc": 43200.1}
    )
    lost = g.feed(gga(quality=5, time="120000.20"), 1.2)
    assert isinstance(lost[0], RtkTransition) and lost[0].lost and lost[0].current is RtkState.FLOAT
    none = g.feed(gga(time="120000.30", quality=0, lat="", ns="", lon="", ew="", sats="00"), 1.3)
    assert none == [RtkTransition(1.3, RtkState.FLOAT, RtkState.NONE)]
    g.feed(gga(time="120000.40", quality=4), 1.4)
    assert (g.rtk_lost, g.rtk_regained) == (1, 2)
    assert g.rtk is RtkState.FIXED


def _fields(obj):
    return {name: getattr(obj, name) for name in obj.__slots__}


def test_zero_satellites_is_no_fix():
    g = GnssInput()
    assert not [o for o in g.feed(gga(quality=1, sats="00"), 0.0) if isinstance(o, GnssFix)]
    assert g.unusable["no_fix"] == 1


def test_rmc_course_and_speed():
    g = GnssInput()
    (c,) = g.feed(nmea("GNRMC,120000.00,A,4418.3672000,N,08603.2934000,E,1.944,45.00,010625,,,R,V"), 2.0)
    assert isinstance(c, GnssCourse)
    assert c.speed == pytest.approx(1.0, abs=1e-3) and c.yaw == pytest.approx(math.pi / 4)
    assert g.feed(nmea("GNRMC,120000.00,A,4418.3672000,N,08603.2934000,E,0.010,,010625,,,R,V"), 2.1) == []
    assert g.unusable["no_course"] == 1


def test_corrupt_input_is_counted_and_dropped():
    g = GnssInput()
    good = gga()
    bad_checksum = good[:-4] + b"00\r\n"
    stream = (
        b"\x00\xff garbage\r\n"
        + bad_checksum
        + b"xx"
        + good
        + b"$GNGGA,no,star\r\n"
        + nmea("GNGGA,1200x0.00,44x8.3,N,,E,4,18,,,M,,M,,")
        + b"$"
        + b"A" * 400
        + b"\r\n"
    )
    obs = g.feed(stream, 0.0)
    assert [type(o) for o in obs] == [RtkTransition, GnssFix]
    assert g.rejected["checksum"] == 1
    assert g.rejected["garbage"] >= 2  # the binary line and the "xx" before a good sentence
    assert g.rejected["no_checksum"] == 1
    assert g.rejected["overlong"] >= 1
    assert g.sentences["GGA"] >= 1


@settings(max_examples=300)
@given(
    st.lists(
        st.one_of(
            st.binary(max_size=120),
            st.sampled_from([gga(), gst(), gga(quality=5), b"$GNHDT,,T*", b"\r\n", b"$", b"*"]),
        ),
        max_size=20,
    )
)
def test_never_raises_on_any_bytes(chunks):
    g = GnssInput()
    for i, chunk in enumerate(chunks):
        for o in g.feed(chunk, float(i)):
            assert isinstance(o, (GnssFix, GnssHeading, GnssCourse, RtkTransition))
            if isinstance(o, GnssFix):
                assert math.isfinite(o.lat) and math.isfinite(o.lon)
    assert len(g._buffer) <= g.config.max_line + 1  # a sentence of max_line bytes and its CR


@pytest.mark.parametrize("name", LOGS)
def test_real_logs_through_the_estimator(name):
    """A receiver's whole log, GNSS only, into the estimator (datum at the first fix, heading from
    HDT or motion): nothing raises and whatever it reports is finite."""
    from orchard_hil.estimation import EstimatorConfig, PoseEstimator

    est = PoseEstimator(EstimatorConfig())
    g = GnssInput(est.config.gnss)
    data = (NMEA_DIR / name).read_bytes()
    t = 0.0
    for line in data.splitlines(keepends=True):
        t += 0.01
        for obs in g.feed(line, t):
            est.update_gnss(t, obs)
    e = est.estimate(t)
    assert est.frame is not None
    assert all(math.isfinite(v) for v in (e.x, e.y, e.theta))
    if name == "hemi.log":
        assert e.ready  # its HDT gives the heading at the first usable fix


# ---- the decoder is pynmeagps' NMEAMessage, without the message object --------------------------

_FIELD_TEXT = st.one_of(
    st.sampled_from(
        ["", "N", "S", "E", "W", "T", "A", "V", "M", "R", "x", "-", "1.2.3", "nan", "inf", "1e400"]
        + ["120000.00", "235960", "4418.3672000", "08603.2934000", "12.5", "-3", "007", "010625", "991399"]
    ),
    st.text(alphabet="0123456789.-+eNSEW", max_size=12),
)


def _message_fields(talker: str, kind: str, payload: list[str | None]) -> dict[str, str] | type:
    """``NMEAMessage``'s public attributes (repr'd: nan equals nan) or the type of what it raised."""
    from pynmeagps import GET, VALCKSUM, NMEAMessage

    try:
        msg = NMEAMessage(talker, kind, GET, payload=list(payload), checksum="00", validate=VALCKSUM)
    except Exception as err:  # any failure, compared below
        return type(err)
    return {k: repr(v) for k, v in vars(msg).items() if not k.startswith("_")}


@settings(max_examples=300, deadline=None)
@given(
    kind=st.sampled_from(["GGA", "GNS", "GST", "RMC", "HDT"]),
    talker=st.sampled_from(["GN", "GP", "GL"]),
    payload=st.lists(_FIELD_TEXT, max_size=16),
    blank_time=st.booleans(),
)
def test_decode_gives_the_attributes_nmeamessage_sets(kind, talker, payload, blank_time):
    """:func:`gnss_input.decode` against pynmeagps' NMEAMessage on any fields, short and long
    payloads, malformed values and the time field passed as None (as _line does): the same
    attributes with the same values, or both refuse the sentence (ours with an error _line counts
    as "parse")."""
    from orchard_hil.estimation.gnss_input import _PARSE_ERRORS, decode

    fields: list[str | None] = list(payload)
    if blank_time and fields and kind != "HDT":
        fields[0] = None
    expected = _message_fields(talker, kind, fields)
    try:
        got = decode(talker, kind, fields)
    except Exception as err:
        assert isinstance(expected, type), (expected, err)
        assert isinstance(err, _PARSE_ERRORS)
        return
    assert not isinstance(expected, type), expected
    assert {k: repr(v) for k, v in got.fields.items()} == expected
    assert got.talker == talker
